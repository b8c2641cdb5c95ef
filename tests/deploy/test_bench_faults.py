"""insetnav bench faults: the fault table's rows, its JSON, the real-time runs through
``insetnav up`` and bad input on a real session."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from deploy.bench.bad_input import bad_payloads
from deploy.bench.faults import LEVELS, fault_rows, realtime_argv, realtime_cases
from deploy.bench.suite import CONTRACT_COLUMNS
from deploy.cli import main
from schemas.codec import decode
from schemas.errors import DecodeError
from schemas.faults import faults_from_mapping, load_faults
from schemas.messages import LaserScan, Pose2D
from schemas.scenario import load_scenario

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
    assert all(r["runner"] == "lockstep" and r["incomplete"] == 0 for r in rows)
    # runs without per-kind counts (older journals): unknown, not a false 0
    assert all(loss[c] is None for c in CONTRACT_COLUMNS)


def _run(kinds: dict[str, int], **extra) -> dict:
    return {"scenario": "swap8", "success": True, "n_collisions": 1, "n_at_fault": 1,
            "contract_violations": sum(kinds.values()), "makespan_s": 60.0,
            "min_clearance_m": 0.1, "deadline_misses": 2, "rejected": {"total": 3},
            **{f"contract_{k}": n for k, n in kinds.items()}, **extra}


def test_rows_count_contract_kinds_and_keep_runners_and_incomplete_runs_apart():
    kinds_a = {"left_set": 1, "body_entered": 4, "static_overlap": 0, "moved_while_holding": 2}
    kinds_b = {"left_set": 0, "body_entered": 3, "static_overlap": 1, "moved_while_holding": 0}
    tagged = [("scan_loss", "50%", _run(kinds_a)),
              ("scan_loss", "50%", _run(kinds_a, runner="realtime")),
              ("scan_loss", "50%", _run(kinds_b, runner="realtime")),
              ("scan_loss", "50%", {"scenario": "swap8", "runner": "realtime",
                                    "complete": False})]
    lock, real = fault_rows(tagged)
    assert (lock["runner"], lock["runs"], real["runner"], real["runs"]) == (
        "lockstep", 1, "realtime", 3)
    assert real["incomplete"] == 1 and real["success"] == 2 and real["at_fault"] == 2
    assert [real[c] for c in CONTRACT_COLUMNS] == [1, 7, 1, 2]
    for row in (lock, real):
        assert sum(row[c] for c in CONTRACT_COLUMNS) == row["contract_violations"]
    assert real["deadline_misses"] == 4 and real["rejected"] == {"total": 6}


def test_realtime_cases_take_the_chosen_levels_and_write_what_up_runs(tmp_path: Path):
    cases = realtime_cases(["swap8"], ["scan_loss", "pose_delay"], [3], 1, duration_s=30.0)
    assert [(c.kind, c.level, c.label) for c in cases] == [
        ("none", 0, "-"), ("scan_loss", 3, "50%"), ("pose_delay", 3, "200+100 ms")]
    assert len(realtime_cases(["swap8"], list(LEVELS), [1, 2, 3, 3], 2)) == 2 * (1 + 33)
    for case in cases:
        argv = realtime_argv(case, tmp_path / case.slug, 7999)
        assert argv[argv.index("up") + 2:argv.index("up") + 4] == ["--headless", "--no-record"]
        assert argv[argv.index("--port") + 1] == "7999"
        written = load_scenario(tmp_path / case.slug / "scenario.toml")
        assert not written.lockstep and written.duration_s == 30.0
        assert not written.faults.active()
        assert [r.start for r in written.robots] == [r.start for r in case.scenario.robots]
        if case.kind == "none":
            assert "--faults" not in argv
        else:
            faults = load_faults(argv[argv.index("--faults") + 1])
            assert faults == faults_from_mapping(case.table) and faults.active()


def test_bad_realtime_options_exit_2(tmp_path: Path, capsys):
    out = ["--out", str(tmp_path)]
    assert main(["bench", "faults", "--realtime-levels", "4", *out]) == 2
    assert main(["bench", "faults", "--realtime-scenarios", "no_such_scene", *out]) == 2
    assert main(["bench", "faults", "--realtime-duration", "0", *out]) == 2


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
         "--realtime-scenarios", str(scenario), "--realtime-levels", "1",
         "--realtime-duration", "8",
         "--bad-input-scenario", str(scenario), "--out", str(out), "--json"],
        cwd=REPO, capture_output=True, text=True, timeout=500)
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-2000:]
    doc = json.loads(result.stdout)
    assert [(r["runner"], r["fault"], r["level"]) for r in doc["rows"]] == [
        ("lockstep", "none", "-"), ("lockstep", "scan_loss", "10%"),
        ("lockstep", "scan_loss", "30%"), ("lockstep", "scan_loss", "50%"),
        ("realtime", "none", "-"), ("realtime", "scan_loss", "10%")]
    for row in doc["rows"]:
        assert row["incomplete"] == 0, row  # every real-time run left its metrics.json
        assert sum(row[c] for c in CONTRACT_COLUMNS) == row["contract_violations"]
    # the real-time runs are real: one insetnav up each, with its own run folder and faults
    rt = out / "realtime" / "tiny-scan_loss-L1-s0"
    assert (rt / "run" / "metrics.json").exists() and (rt / "run" / "logs").is_dir()
    assert load_faults(rt / "faults.toml").scan.loss == 0.1
    assert not (out / "realtime" / "tiny-none-L0-s0" / "faults.toml").exists()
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
