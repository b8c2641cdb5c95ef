"""Closed loop in a static world; bad inputs never move the robot."""

from __future__ import annotations

import numpy as np
import pytest
from agent_test_helpers import clearance_to_world, ray_cast

from agent.errors import InvalidGoalError, InvalidPoseError, InvalidScanError
from agent.navigator import Navigator
from agent.params import NavigatorParams
from agent.scan import ScanInput

BEAMS = 180
ANGLES = -np.pi + 2 * np.pi / BEAMS * np.arange(BEAMS)
CIRCLES = [(0.0, 0.1, 0.3), (1.2, -0.6, 0.25), (-1.0, 0.9, 0.2)]
SEGMENTS = [(-2.5, -2.0, 2.5, -2.0), (2.5, -2.0, 2.5, 2.0), (2.5, 2.0, -2.5, 2.0),
            (-2.5, 2.0, -2.5, -2.0), (0.5, 0.8, 1.2, 1.5)]


def _scan_at(pose: np.ndarray) -> ScanInput:
    ranges = ray_cast(pose[:2], pose[2], ANGLES, CIRCLES, SEGMENTS, 8.0)
    return ScanInput(ranges, float(ANGLES[0]), 2 * np.pi / BEAMS)


@pytest.mark.parametrize(
    ("start", "goal"),
    [((-2.0, 0.0, 0.0), (2.0, 0.3)), ((1.8, 1.5, 3.0), (-1.8, -1.5)),
     ((-1.5, -1.5, 1.0), (1.9, 1.0))],
)
def test_reaches_goal_inside_discs_without_contact(start, goal) -> None:
    p = NavigatorParams()
    nav = Navigator(p)
    nav.set_goal(np.array(goal))
    pose = np.array(start, dtype=float)
    dt, per_scan = 0.01, 20  # 100 Hz poses, 5 Hz scans
    min_clear = np.inf
    for step in range(60_000):
        if step % per_scan == 0:
            res = nav.on_scan(_scan_at(pose), pose, step * dt)
            assert res is not None
            w, r0 = nav.waypoint_world, nav.radius
        if nav.arrived(pose):
            break
        v, om = nav.on_pose(pose)
        assert np.isfinite(v) and np.isfinite(om)
        assert abs(v) <= p.v_max + 1e-12 and abs(om) <= p.w_max + 1e-9
        # exact unicycle motion over dt for constant (v, omega)
        if abs(om) > 1e-9:
            pose = pose + np.array([
                v / om * (np.sin(pose[2] + om * dt) - np.sin(pose[2])),
                -v / om * (np.cos(pose[2] + om * dt) - np.cos(pose[2])), om * dt])
        else:
            pose = pose + np.array([v * dt * np.cos(pose[2]), v * dt * np.sin(pose[2]), 0.0])
        if w is not None:
            assert np.hypot(*(pose[:2] - w)) <= r0 + 1e-3  # never leaves the adopted disc
        min_clear = min(min_clear, clearance_to_world(pose[:2], CIRCLES, SEGMENTS) - p.r_body)
    assert nav.arrived(pose), f"did not arrive, stopped at {pose}"
    assert min_clear > 0.0


def test_invalid_scan_holds_and_never_moves() -> None:
    nav = Navigator(NavigatorParams())
    nav.set_goal(np.array([2.0, 0.0]))
    pose = np.array([0.0, 0.0, 0.0])
    nav.on_scan(ScanInput(np.full(90, 3.0), -np.pi, 2 * np.pi / 90), pose, 0.0)
    assert nav.on_pose(pose) != (0.0, 0.0)
    for bad in (np.full(90, np.nan), np.array([]), -np.ones(90)):
        with pytest.raises(InvalidScanError):
            nav.on_scan(ScanInput(bad, -np.pi, 2 * np.pi / 90), pose, 0.2)
        assert nav.on_pose(pose) == (0.0, 0.0)
        assert np.array_equal(nav.waypoint_world, pose[:2])


def test_no_goal_no_plan_no_motion() -> None:
    nav = Navigator(NavigatorParams())
    pose = np.array([0.0, 0.0, 0.0])
    assert nav.on_scan(ScanInput(np.full(8, 2.0), -np.pi, np.pi / 4), pose, 0.0) is None
    assert nav.on_pose(pose) == (0.0, 0.0)
    with pytest.raises(InvalidGoalError):
        nav.set_goal(np.array([np.nan, 1.0]))
    with pytest.raises(InvalidPoseError):
        nav.on_pose(np.array([0.0, np.nan, 0.0]))


def test_boxed_in_holds_and_hold_forgets_waypoint() -> None:
    nav = Navigator(NavigatorParams(range_min=0.05))
    nav.set_goal(np.array([2.0, 0.0]))
    pose = np.array([1.0, 1.0, 0.5])
    res = nav.on_scan(ScanInput(np.full(36, 0.08), -np.pi, np.pi / 18), pose, 0.0)
    assert res is not None and res.status == "holding"
    assert nav.on_pose(pose) == (0.0, 0.0)
    nav.on_scan(ScanInput(np.full(36, 4.0), -np.pi, np.pi / 18), pose, 0.2)
    assert nav.on_pose(pose) != (0.0, 0.0)
    nav.hold()
    assert nav.waypoint_world is None and nav.radius == 0.0
    assert nav.on_pose(pose) == (0.0, 0.0)


def test_world_frame_waypoint_and_latched_goal() -> None:
    nav = Navigator(NavigatorParams())
    goal = np.array([1.3, 2.1])
    nav.set_goal(goal)
    pose = np.array([1.0, 1.5, 2.0])
    res = nav.on_scan(ScanInput(np.full(72, 5.0), -np.pi, np.pi / 36), pose, 0.0)
    assert res.status == "latched"
    assert np.array_equal(nav.waypoint_world, goal)
    assert nav.radius == pytest.approx(np.hypot(*(goal - pose[:2])))


def test_a_waypoint_overshot_by_less_than_the_sensing_error_is_not_reversed_to() -> None:
    """W adopted 1 m ahead (an open room, goal beyond reach). A robot that overshot W (W
    behind it, as after braking past it) by less than the sensing error gets no command:
    no creeping back on noise; farther past it reverses to W. Short of W it drives on,
    however close (squeezing through a door takes such steps)."""
    p = NavigatorParams()
    band = p.margin_budget.sensing
    assert 0.01 < band < 0.05
    for offset, moves in ((0.9 * band, False), (1.5 * band, True), (-0.9 * band, True),
                          (-0.2 * band, True)):
        nav = Navigator(p)
        nav.set_goal(np.array([8.0, 0.0]))
        res = nav.on_scan(ScanInput(np.full(72, 5.0), -np.pi, np.pi / 36), np.zeros(3), 0.0)
        assert res is not None and res.radius > 0.1
        w = nav.waypoint_world
        v, _ = nav.on_pose(np.array([w[0] + offset, w[1], 0.0]))  # facing +x, as W's ray
        assert (v != 0.0) == moves, (offset, v)
        if moves:
            assert (v < 0.0) == (offset > 0.0)  # past W: back to it; short of it: on


def test_the_approach_gain_drives_the_final_approach_only() -> None:
    """Heading at W 0.2 m ahead: the goal itself (latched) is driven at v_max (K_a R with
    the derived K_a = a_max / (2 v_max) is above v_max there), a way point short of a goal
    beyond reach at the K0 law's K1 tanh(K0 R), and so is the goal with approach_gain 0."""
    for gain, goal, want in ((None, 0.2, 0.22), (None, 8.0, None), (0.0, 0.2, None)):
        p = NavigatorParams(approach_gain=gain)
        assert p.approach == (p.a_max / (2 * p.v_max) if gain is None else 0.0)
        nav = Navigator(p)
        nav.set_goal(np.array([goal, 0.0]))
        res = nav.on_scan(ScanInput(np.full(72, 5.0), -np.pi, np.pi / 36), np.zeros(3), 0.0)
        assert res.status == ("latched" if goal < 1.0 else "ok")
        w = nav.waypoint_world
        pose = np.array([w[0] - 0.2, w[1], 0.0])  # 0.2 m short of W, heading at it
        v, _ = nav.on_pose(pose)
        k1, _ = p.gains()
        expect = want if want is not None else k1 * np.tanh(p.k0 * 0.2)
        assert v == pytest.approx(expect, rel=1e-9), (gain, goal, v)
