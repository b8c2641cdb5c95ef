"""Faults at the edges in a real lockstep run: the run survives, and reproduces exactly.

The same scenario and faults run through real processes over zenoh and through the
in-process lockstep (deploy/run/offline.py, which uses the same fault layer and answer rules)
must give the same trajectories to the last digit written: the fault layer draws only from
its own seeded stream, and sim_world waits for exactly the answers the faulty wire makes
certain (sim_world/ledger.py), whatever order the processes run in.
"""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys

import pytest

from deploy.run.offline import run_offline
from schemas.connect import free_port
from schemas.faults import faults_from_mapping
from schemas.scenario import load_scenario

from .conftest import REPO
from .test_runtime import THREE_ROBOTS

pytestmark = pytest.mark.integration

# the three robots of test_runtime, with time to spare for the faults: a plan is executed
# only while certified, so lost and late scans cost motion (in-process: 17.5 s without
# faults, 53.6 s with all of them)
SCENARIO = THREE_ROBOTS.replace('name = "three"', 'name = "three_faulty"').replace(
    "duration_s = 40", "duration_s = 120")

FAULTS = """
[scan]
loss = 0.2
burst_hz = 0.2
burst_s = 0.5
delay_s = 0.05
jitter_s = 0.05
duplicate = 0.1
reorder = 0.1
noise_std = 0.01
spurious = 0.01
[pose]
delay_s = 0.02
jitter_s = 0.02
duplicate = 0.1
reorder = 0.1
dropout_hz = 0.2
dropout_s = 0.3
swap = 0.02
teleport = 0.02
clock_skew_s = -0.02
"""


def test_every_fault_at_once_in_lockstep_completes_and_matches_the_in_process_run(tmp_path):
    scenario_file = tmp_path / "three.toml"
    scenario_file.write_text(SCENARIO)
    faults_file = tmp_path / "faults.toml"
    faults_file.write_text(FAULTS)
    out = tmp_path / "run"
    result = subprocess.run(
        [sys.executable, "-m", "deploy.cli", "up", str(scenario_file), "--headless",
         "--no-record", "--faults", str(faults_file), "--out", str(out),
         "--port", str(free_port())],
        cwd=REPO, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["success"] and metrics["n_collisions"] == 0
    assert metrics["uncertified_motion_s"] == 0.0  # late and lost poses included
    sim_log = (out / "logs" / "sim_world.log").read_text()
    assert "lockstep: no" not in sim_log  # never waited for an answer that could not come
    assert "starting without agents" not in sim_log  # every agent was there from step one
    # the faults were really on: the agents counted what the wire did to their input
    rejected = json.loads((out / "metrics.json").read_text())["messages"]["rejected"]
    assert rejected > 0

    with (out / "trajectories.csv").open() as f:
        rows = [tuple(r) for r in csv.reader(f)][1:]
    scenario = load_scenario(out / "scenario.toml")
    assert scenario.faults.scan.loss == 0.2  # --faults reached the run's scenario
    offline = run_offline(scenario, keep_trajectory=True)
    assert offline.faults["scan/lost"] > 0 and offline.faults["pose/teleported"] > 0
    assert len(offline.trajectory) > 2000
    # sim_world may write rows past the in-process run's end (it stops on its own clock)
    pairs = zip(rows[: len(offline.trajectory)], offline.trajectory, strict=False)
    first = next((i for i, (a, b) in enumerate(pairs) if a != b), None)
    assert first is None and len(rows) >= len(offline.trajectory), (
        f"{len(rows)} rows against {len(offline.trajectory)}; first difference at row {first}: "
        f"{rows[first] if first is not None else None} against "
        f"{offline.trajectory[first] if first is not None else None}\n{sim_log[-1500:]}")


@pytest.mark.parametrize("pose_faults", [{"delay_s": 0.2, "jitter_s": 0.1},
                                         {"dropout_hz": 0.5, "dropout_s": 1.0}],
                         ids=["poses_200ms_late", "pose_dropouts"])
def test_late_or_missing_poses_never_move_a_robot_past_its_certificate(pose_faults, tmp_path):
    """The agent's own clock is its poses' stamps, so with late poses (or none) its braking
    ramp comes too late; the command's stop_by, enforced by sim_world, still stops the robot
    at the end of the certificate (without it: 8-14 s of uncertified motion per robot)."""
    scenario_file = tmp_path / "three.toml"
    scenario_file.write_text(THREE_ROBOTS.replace("duration_s = 40", "duration_s = 12"))
    scenario = load_scenario(scenario_file)
    scenario = scenario.model_copy(update={"faults": faults_from_mapping({"pose": pose_faults})})
    result = run_offline(scenario, keep_trajectory=True)
    assert result.metrics["uncertified_motion_s"] == 0.0
    start = {r.id: r.start for r in scenario.robots}
    last = {row[1]: (float(row[2]), float(row[3])) for row in result.trajectory}
    assert max(math.dist(start[rid][:2], last[rid]) for rid in start) > 0.1  # it did drive
