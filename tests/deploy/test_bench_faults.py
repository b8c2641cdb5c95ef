"""insetnav bench faults: the fault table's rows, its JSON, and bad input on a real session."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from deploy.bench_bad_input import bad_payloads
from deploy.bench_faults import LEVELS, fault_rows
from schemas.codec import decode
from schemas.errors import DecodeError
from schemas.faults import faults_from_mapping
from schemas.messages import LaserScan, Pose2D

REPO = Path(__file__).resolve().parents[2]

TINY = """
name = "tiny"
seed = 1
duration_s = 30
[world]
bounds = [-1.2, -1.2, 1.2, 1.2]
[[robots]]
id = "r1"
start = [-0.6, 0.0, 0.0]
goal = [0.6, 0.0]
[[robots]]
id = "r2"
start = [0.6, 0.5, 3.14159]
goal = [-0.6, 0.5]
"""


def test_every_level_is_a_valid_fault_table_and_every_kind_has_three():
    for kind, levels in LEVELS.items():
        assert len(levels) == 3, kind
        for label, table in levels:
            assert faults_from_mapping(table).active(), (kind, label)


def test_rows_sum_runs_per_scenario_kind_and_level():
    def run(success, coll, viol, makespan, clear, rejected):
        return {"scenario": "s", "success": success, "n_collisions": coll, "n_at_fault": 0,
                "contract_violations": viol, "makespan_s": makespan, "min_clearance_m": clear,
                "rejected": rejected}
    tagged = [("none", "-", run(True, 0, 0, 10.0, 0.3, {})),
              ("scan_loss", "10%", run(True, 0, 1, 12.0, 0.2, {"scan/x": 2})),
              ("scan_loss", "10%", run(False, 2, 3, None, -0.1, {"scan/x": 1, "pose/y": 4}))]
    rows = fault_rows(tagged)
    assert [(r["fault"], r["runs"]) for r in rows] == [("none", 1), ("scan_loss", 2)]
    loss = rows[1]
    assert (loss["success"], loss["collisions"], loss["contract_violations"]) == (1, 2, 4)
    assert loss["makespan_s_median"] == 12.0 and loss["min_clearance_m"] == -0.1
    assert loss["rejected"] == {"scan/x": 3, "pose/y": 4}


def test_bad_payloads_are_refused_by_the_decoder_except_the_semantic_ones():
    scan = LaserScan(stamp=1.0, angle_min=-3.0, angle_max=3.0, angle_increment=6.0 / 9,
                     time_increment=0.0, scan_time=0.2, range_min=0.1, range_max=5.0,
                     ranges=np.ones(10, dtype=np.float32))
    payloads = bad_payloads(scan, Pose2D(stamp=1.0, x=0, y=0, yaw=0), np.random.default_rng(0))
    assert "length_mismatch" in payloads
    for kind, data in payloads.items():
        if kind == "absurd":
            continue  # a finite value no world holds: for the receiver to refuse
        with pytest.raises(DecodeError):
            decode(data, LaserScan)


def test_bench_faults_table_and_bad_input_on_a_real_session(tmp_path: Path):
    scenario = tmp_path / "tiny.toml"
    scenario.write_text(TINY)
    out = tmp_path / "out"
    result = subprocess.run(
        [sys.executable, "-m", "deploy.cli", "bench", "faults", "--scenarios", str(scenario),
         "--kinds", "scan_loss", "--seeds", "1", "--repeats", "2",
         "--bad-input-scenario", str(scenario), "--out", str(out), "--json"],
        cwd=REPO, capture_output=True, text=True, timeout=400)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    doc = json.loads(result.stdout)
    assert [(r["fault"], r["level"]) for r in doc["rows"]] == [
        ("none", "-"), ("scan_loss", "10%"), ("scan_loss", "30%"), ("scan_loss", "50%")]
    bad = doc["bad_input"]
    assert bad["alive_throughout"] and bad["collisions"] == 0
    by_input = {(r["process"], r["input"]): r for r in bad["rows"]}
    assert set(by_input) == {("agent", "scan"), ("agent", "pose"), ("agent", "goal"),
                             ("agent", "estop"), ("sim", "cmd_vel"), ("mocap", "frame")}
    for row in bad["rows"]:
        assert 0 < row["counted"] <= row["sent"], row
    # the bridge keeps a backlog of frames: every bad one is read and counted
    assert by_input[("mocap", "frame")]["counted"] == by_input[("mocap", "frame")]["sent"]
    # keys nobody else writes in this session, but the agent's inbox is newest-only: a bad
    # message overwritten by the next one (4 ms later) while the agent plans is never read
    for name in (("agent", "goal"), ("agent", "estop")):
        assert by_input[name]["counted"] >= 0.8 * by_input[name]["sent"], by_input[name]
    assert (out / "faults.md").read_text().count("| agent |") == 4
