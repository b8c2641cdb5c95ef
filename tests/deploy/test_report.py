"""``insetnav report``: metrics recomputed from a recording against closed forms, figures."""

from __future__ import annotations

import json
import math
import struct
from pathlib import Path

import foxglove
import numpy as np
import pytest

from deploy.errors import ReportError
from deploy.record.figures import FIGURES, snapshot_times
from deploy.record.recorder import SCENARIO_ATTACHMENT, SceneLogger
from deploy.record.report import report_run
from schemas.keys import KeySpace
from schemas.messages import AgentStatus, BodyState, PlanInfo, WorldState

KEYS = KeySpace("insetnav")
DT = 0.05  # s between recorded states (the sim's 20 Hz state rate)
R_ARC = 0.5  # m, radius of r2's half circle
SCENARIO = f"""
name = "closed_form"
seed = 4
[world]
bounds = [-4.0, -4.0, 4.0, 4.0]
walls = true
[robot_defaults]
goal_tolerance = 0.051
[[robots]]
id = "r1"
start = [-1.0, 0.0, 0.0]
goal = [1.0, 0.0]
[[robots]]
id = "r2"
start = [{R_ARC}, 3.0, 1.5707963267948966]
goal = [-{R_ARC}, 3.0]
"""


def _r1(k: int) -> tuple[float, float, float]:
    """Straight line at 0.2 m/s along y = 0 from x = -1 (stops at x = 1)."""
    return min(-1.0 + 0.01 * k, 1.0), 0.0, 0.0


def _r2(k: int) -> tuple[float, float, float]:
    """Half circle of radius R_ARC about (0, 3) at 0.4 m/s, from angle 0 to pi."""
    a = min(0.02 * k / R_ARC, math.pi)
    return R_ARC * math.cos(a), 3.0 + R_ARC * math.sin(a), a + 0.5 * math.pi


def _body(bid: str, kind: str, pose: tuple[float, float, float], r: float) -> BodyState:
    return BodyState(id=bid, kind=kind, x=pose[0], y=pose[1], yaw=pose[2], v=0.0, omega=0.0,
                     vx=0.0, vy=0.0, radius=r)


def _plan(t: float, compute_ms: float, status: str = "ok") -> PlanInfo:
    return PlanInfo(stamp=t, seq=0, pose_x=-1.0, pose_y=0.0, pose_yaw=0.0, waypoint_x=-0.8,
                    waypoint_y=0.0, radius=0.3, mode="forward", status=status,
                    directions=np.zeros(4), D=np.ones(4), compute_ms=compute_ms)


N_STATES = 240


def _write_run(folder: Path, attach: bool = True) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "run.mcap"
    context = foxglove.Context()
    with foxglove.open_mcap(path, context=context) as writer:
        if attach:
            writer.attach(log_time=0, create_time=0, name=SCENARIO_ATTACHMENT,
                          media_type="application/toml", data=SCENARIO.encode())
        logger = SceneLogger(context, KEYS)
        for k in range(N_STATES):
            bodies = [_body("r1", "robot", _r1(k), 0.105), _body("r2", "robot", _r2(k), 0.105),
                      _body("h1", "human", (0.0, -1.0, 0.0), 0.25)]
            logger.log(KEYS.sim_state(), WorldState(stamp=k * DT, step=5 * k, bodies=bodies))
        for i, ms in enumerate([1.0, 2.0, 3.0, 4.0, 100.0]):
            logger.log(KEYS.robot_plan("r1"), _plan(0.2 * i, ms))
        logger.log(KEYS.robot_plan("r2"), _plan(1.0, 0.0, status="holding"))  # no planner work
        logger.log(KEYS.robot_status("r1"), AgentStatus(
            stamp=5.0, robot_id="r1", state="navigating", goal_x=1.0, goal_y=0.0,
            distance_to_goal=1.0, speed=0.2, plans=5, compute_ms_median=3.0,
            compute_ms_p99=96.0, latency_ms_median=0.0, latency_ms_p99=0.0,
            deadline_misses=2, rejected={"scan/invalid": 3}))
    return path


def _arrival(pose, goal: tuple[float, float], tol: float) -> int:
    """First sample index within ``tol`` of ``goal``, by scanning the samples."""
    for k in range(N_STATES):
        x, y, _ = pose(k)
        if math.hypot(x - goal[0], y - goal[1]) <= tol:
            return k
    raise AssertionError("never arrives")


def test_metrics_of_a_line_and_a_half_circle_match_closed_forms(tmp_path: Path):
    _write_run(tmp_path / "run")
    written = report_run(tmp_path / "run")
    assert [p.name for p in written] == ["metrics.json", *FIGURES]
    m = json.loads(written[0].read_text())
    assert m["scenario"] == "closed_form" and m["seed"] == 4
    r1, r2 = m["robots"]["r1"], m["robots"]["r2"]
    # r1: 0.01 m per sample along a line; arrives at the first x >= 1 - 0.051, i.e. k = 195
    k1 = _arrival(_r1, (1.0, 0.0), 0.051)
    assert k1 == 195
    assert r1["reached"] and math.isclose(r1["time_to_goal_s"], k1 * DT)
    assert math.isclose(r1["path_length_m"], 0.01 * k1, rel_tol=1e-9)
    assert abs(r1["mean_curvature"]) < 1e-9
    # least clearance of r1: to the human at (0, -1), passed at x = 0 (sample k = 100)
    assert math.isclose(r1["min_clearance_m"], 1.0 - 0.105 - 0.25, abs_tol=1e-12)
    # r2: chords of 2 R sin(step/2) on a circle: Menger curvature exactly 1/R
    k2 = _arrival(_r2, (-R_ARC, 3.0), 0.051)
    step = 0.02 / R_ARC
    assert r2["reached"] and math.isclose(r2["time_to_goal_s"], k2 * DT)
    assert math.isclose(r2["path_length_m"], k2 * 2 * R_ARC * math.sin(step / 2), rel_tol=1e-9)
    assert math.isclose(r2["mean_curvature"], 1.0 / R_ARC, rel_tol=1e-6)
    # r2's least clearance is to the top wall y = 4, at its highest sample
    top = max(_r2(k)[1] for k in range(N_STATES))
    assert math.isclose(r2["min_clearance_m"], 4.0 - top - 0.105, abs_tol=1e-12)
    assert m["success"] is True and m["n_collisions"] == 0
    assert math.isclose(m["makespan_s"], max(k1, k2) * DT)
    assert math.isclose(m["min_clearance_m"], min(r1["min_clearance_m"], r2["min_clearance_m"]))
    # planner: the holding plan without work is not counted; p99 by linear interpolation
    planner = m["planner"]
    assert planner["plans"] == 5 and planner["compute_ms_median"] == 3.0
    assert math.isclose(planner["compute_ms_p99"], 4.0 + 0.96 * 96.0)
    assert planner["deadline_misses"] == 2 and m["messages"] == {"rejected": 3}


def _png_size(path: Path) -> tuple[int, int]:
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


def test_figures_are_pngs_and_an_existing_metrics_json_is_kept(tmp_path: Path):
    run = tmp_path / "run"
    _write_run(run)
    (run / "metrics.json").write_text('{"from": "runtime"}')
    written = report_run(run)
    assert written[0].name == "metrics_recorded.json"
    assert json.loads((run / "metrics.json").read_text()) == {"from": "runtime"}
    for path in written[1:]:
        w, h = _png_size(path)
        assert w >= 600 and h >= 400
        assert path.stat().st_size > 20_000  # drawn, not blank


def test_an_mcap_file_alone_is_reported_with_goals_from_its_scenario(tmp_path: Path):
    path = _write_run(tmp_path / "elsewhere")
    out = tmp_path / "out"
    written = report_run(path, out)
    assert all(p.parent == out for p in written)
    assert json.loads(written[0].read_text())["robots"]["r2"]["reached"] is True


def test_without_scenario_robots_have_no_goal_and_no_static_map(tmp_path: Path):
    path = _write_run(tmp_path / "bare", attach=False)
    m = json.loads(report_run(path, tmp_path / "out")[0].read_text())
    assert m["scenario"] == "recorded"
    assert not m["robots"]["r1"]["reached"] and m["success"] is False
    # no walls: r2's least clearance is to the other bodies now
    assert m["robots"]["r2"]["min_clearance_m"] > 4.0 - 3.5 - 0.105


def test_a_folder_without_recording_is_refused(tmp_path: Path):
    with pytest.raises(ReportError, match=r"no run\.mcap"):
        report_run(tmp_path)
    with pytest.raises(ReportError, match="no such"):
        report_run(tmp_path / "missing")


def test_snapshot_instants_are_the_middles_of_equal_parts():
    np.testing.assert_allclose(snapshot_times(10.0, 70.0, 3), [20.0, 40.0, 60.0])
    assert snapshot_times(5.0, 1.0).size == 0
