"""The decoupled baseline: geometry against brute force, limits, closed loop, safety rules."""

from __future__ import annotations

import math

import numpy as np
import pytest
from agent_test_helpers import clearance_to_world, ray_cast
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

from agent.baselines.params import DecoupledParams
from agent.decoupled import (
    DecoupledNavigator,
    avoid,
    free_travel,
    lookahead_point,
    make_decoupled_controller,
    pure_pursuit,
)
from agent.errors import InvalidParamsError, InvalidScanError
from agent.params import NavigatorParams, load_params, params_from_mapping
from agent.runtime import AgentRuntime
from agent.scan import ScanInput
from schemas.messages import EStop, LaserScan, Pose2D

GAINS = DecoupledParams()
P = NavigatorParams(policy="decoupled")
BEAMS = 360
ANGLES = -np.pi + 2 * np.pi / BEAMS * np.arange(BEAMS)

coord = st.floats(-3.0, 3.0, allow_nan=False)
point = st.tuples(coord, coord).map(np.array)
cloud = st.lists(st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5)), min_size=1,
                 max_size=12).map(lambda xs: np.array(xs, dtype=float))


def _brute_travel(points: np.ndarray, heading: float, half_width: float,
                  step: float = 1e-4, reach: float = 4.0) -> float:
    """First distance along heading at which a disc marched in fine steps overlaps a point."""
    u = np.array([math.cos(heading), math.sin(heading)])
    t = np.arange(0.0, reach, step)
    centres = t[:, None] * u
    d = np.min(np.hypot(centres[:, None, 0] - points[None, :, 0],
                        centres[:, None, 1] - points[None, :, 1]), axis=1)
    hit = np.flatnonzero(d < half_width)  # grazing contact (d == half_width) is not a hit
    return math.inf if hit.size == 0 else float(t[hit[0]])


@settings(max_examples=60, deadline=None)
@given(cloud, st.floats(-math.pi, math.pi), st.floats(0.05, 0.3))
def test_free_travel_matches_a_marched_disc(points, heading, half_width) -> None:
    got = float(free_travel(points, np.array([heading]), half_width)[0])
    if got == 0.0 and np.any(np.abs(np.hypot(*points.T) - half_width) < 1e-9):
        return  # a point on the disc's rim already touches it: 0 is the safe answer
    lateral = -math.sin(heading) * points[:, 0] + math.cos(heading) * points[:, 1]
    if np.any(np.abs(np.abs(lateral) - half_width) < 1e-9):
        # the disc's side grazes a point: whether that is contact is down to the last bit
        # of the rotation (heading 2e-16 put a point at 0.09375 m just inside a 0.09375 disc)
        return
    want = _brute_travel(points, heading, half_width)
    if math.isinf(want):
        # no contact within the marched reach: either none at all or beyond it
        assert got >= 4.0 - 1e-4
    else:
        assert got == pytest.approx(want, abs=2e-4)


@settings(max_examples=100, deadline=None)
@given(point, point, point, st.floats(0.0, 1.0))
# a segment 6e-8 m long seen from 1 m: every sample is at the same float64 distance
@example(pos=np.array([0.0, 1.0]), start=np.array([5.960464477539063e-08, 0.0]),
         goal=np.array([0.0, 0.0]), ahead=0.0)
def test_lookahead_is_beyond_the_closest_point_of_the_segment(pos, start, goal, ahead) -> None:
    target = lookahead_point(pos, start, goal, ahead)
    length = float(np.hypot(*(goal - start)))
    if length == 0.0:
        assert np.array_equal(target, goal)
        return
    along = float(np.hypot(*(target - start)))
    assert along <= length + 1e-12
    if length >= 1e-6:
        # below a micrometre the samples' distances to pos differ by less than float64
        # resolves, and the brute force's argmin says nothing
        s = np.linspace(0.0, length, 20001)
        samples = start + s[:, None] * (goal - start) / length
        closest = s[np.argmin(np.hypot(*(samples - pos).T))]
        # the target lies on the segment, at the closest point's arc length plus the lookahead
        want = min(closest + ahead, length)
        assert along == pytest.approx(want, abs=length / 20000 + 1e-9)
    cross = (goal - start)[0] * (target - start)[1] - (goal - start)[1] * (target - start)[0]
    assert abs(cross) <= 1e-9 * max(1.0, length) ** 2


@settings(max_examples=100, deadline=None)
@given(st.floats(-3, 3), st.floats(-3, 3), st.floats(-math.pi, math.pi), point,
       st.floats(0.0, 5.0))
# targets a subnormal distance away: the curvature overflowed and omega was NaN (the second
# found by CI, 2026-12-21; the first by 30 000 examples drawn after it)
@example(-5e-324, 5e-324, 0.0, np.array([0.0, 0.0]), 0.0)
@example(0.0, 0.0, 1.0, np.array([0.0, 2.225073858507e-311]), 0.0)
def test_pursuit_respects_the_limits_and_follows_the_arc_through_the_target(
        x, y, yaw, target, goal_distance) -> None:
    pose = np.array([x, y, yaw])
    v, omega = pure_pursuit(pose, target, goal_distance, P.v_max, P.w_max, GAINS)
    assert 0.0 <= v <= P.v_max
    assert abs(omega) <= P.w_max
    dist = float(np.hypot(*(target - pose[:2])))
    alpha = math.remainder(math.atan2(target[1] - y, target[0] - x) - yaw, 2 * math.pi)
    if v < 1e-6 or dist < 1e-3 or abs(alpha) > GAINS.turn_in_place_rad:
        return
    # integrate the unicycle at the constant command: the arc passes through the target
    # (its length is at most pi/2 * dist for |alpha| < pi/3)
    t = np.linspace(0.0, 2.0 * dist / v, 40001)
    th = yaw + omega * t
    if abs(omega) > 1e-12:
        xs = x + v / omega * (np.sin(th) - math.sin(yaw))
        ys = y - v / omega * (np.cos(th) - math.cos(yaw))
    else:
        xs, ys = x + v * t * math.cos(yaw), y + v * t * math.sin(yaw)
    assert np.min(np.hypot(xs - target[0], ys - target[1])) <= 1e-3 * max(1.0, dist)


def test_pursuit_turns_in_place_when_the_target_is_behind() -> None:
    v, omega = pure_pursuit(np.array([0.0, 0.0, 0.0]), np.array([-1.0, 0.2]), 1.0,
                            P.v_max, P.w_max, GAINS)
    assert v == 0.0
    assert omega == P.w_max  # the target is to the left, beyond k_heading's saturation


@settings(max_examples=80, deadline=None)
@given(cloud, st.floats(0.0, 0.22), st.floats(-2.84, 2.84), st.floats(-math.pi, math.pi),
       st.floats(0.0, 5.0), st.sampled_from([-1.0, 1.0]))
def test_avoid_keeps_limits_and_never_drives_into_what_is_close_ahead(
        points, v, omega, desired, goal_distance, side) -> None:
    v_out, w_out = avoid(points, v, omega, desired, goal_distance, P.r_body, P.v_max,
                         P.w_max, GAINS, side)
    assert 0.0 <= v_out <= P.v_max
    assert abs(w_out) <= P.w_max
    ahead = _brute_travel(points, 0.0, P.r_body + GAINS.corridor_m, step=1e-3)
    if ahead < GAINS.stop_m - 1e-3:
        assert v_out == 0.0
    elif ahead < GAINS.slow_m:
        span = GAINS.slow_m - GAINS.stop_m
        assert v_out <= P.v_max * (ahead + 1e-3 - GAINS.stop_m) / span + 1e-12


near_cloud = st.lists(st.tuples(st.floats(0.15, 0.7), st.floats(-math.pi, math.pi)),
                     min_size=2, max_size=16).map(
    lambda xs: np.array([[r * math.cos(a), r * math.sin(a)] for r, a in xs]))


@settings(max_examples=40, deadline=None)
@given(near_cloud, st.floats(-0.3, 0.3), st.sampled_from([-1.0, 1.0]))
def test_avoid_steers_to_the_nearest_free_heading_by_angle(points, offset, side) -> None:
    """Against marched free travel and angles compared on the circle (not as numbers)."""
    # aim close to the first point, so that the desired bearing is usually blocked
    desired = math.remainder(math.atan2(points[0, 1], points[0, 0]) + offset, 2 * math.pi)
    width = P.r_body + GAINS.corridor_m
    n = round(math.pi / GAINS.heading_step_rad)
    headings = [k * math.pi / n for k in range(-n, n + 1)]
    travel = [_brute_travel(points, h, width, step=1e-3, reach=3.5) for h in headings]
    near_edge = [abs(t - GAINS.slow_m) < 2e-3 or abs(t - GAINS.stop_m) < 2e-3
                 for t in travel]
    assume(not any(near_edge))
    along = _brute_travel(points, desired, width, step=1e-3, reach=3.5)
    assume(abs(along - GAINS.slow_m) > 2e-3 and along < GAINS.slow_m)
    free = [h for h, t in zip(headings, travel, strict=True) if t >= GAINS.slow_m]
    free = free or [h for h, t in zip(headings, travel, strict=True) if t > GAINS.stop_m]
    assume(free)

    def cost(h: float) -> float:
        gap = math.atan2(math.sin(h - desired), math.cos(h - desired))
        return abs(gap) + (GAINS.hysteresis_rad if gap * side < 0 else 0.0)

    best = min(cost(h) for h in free)
    chosen = [h for h in free if cost(h) <= best + 1e-9]
    _, omega = avoid(points, 0.1, 0.0, desired, 5.0, P.r_body, P.v_max, P.w_max, GAINS, side)
    want = {float(np.clip(GAINS.k_heading * h, -P.w_max, P.w_max)) for h in chosen}
    assert any(omega == pytest.approx(w, abs=1e-9) for w in want)


def test_avoid_leaves_the_command_alone_when_the_way_is_free() -> None:
    far = np.array([[3.0, 0.0], [0.0, 0.2], [-0.3, 0.0]])  # beside and behind, not ahead
    assert avoid(far, 0.2, 0.3, 0.0, 4.0, P.r_body, P.v_max, P.w_max, GAINS) == (0.2, 0.3)


def _box(gap_heading: float) -> np.ndarray:
    """A ring of points 0.2 m around the origin (closer than stop_m to the inflated body),
    open over 120 deg around gap_heading (a 0.35 m gap, wide enough for the body)."""
    a = np.linspace(-math.pi, math.pi, 360, endpoint=False)
    keep = np.abs(np.remainder(a - gap_heading + math.pi, 2 * math.pi) - math.pi) > math.pi / 3
    return 0.2 * np.stack([np.cos(a[keep]), np.sin(a[keep])], axis=1)


@pytest.mark.parametrize("first_side", [-1.0, 1.0])
def test_boxed_in_with_the_way_out_behind_keeps_turning_one_way(first_side) -> None:
    """Symmetric box open behind, goal ahead: the robot turns round without dithering."""
    ctrl = make_decoupled_controller(P.r_body, P.v_max, P.w_max, GAINS)
    ring = _box(math.pi)  # world frame, robot at the origin facing +x, goal beyond the wall
    pose, side, signs = np.array([0.0, 0.0, 0.0]), first_side, []
    for _ in range(200):
        v, omega = ctrl(pose, np.zeros(2), np.array([2.0, 0.0]), ring, side)
        assert v == 0.0 or abs(math.remainder(pose[2] - math.pi, 2 * math.pi)) < math.pi / 3
        if omega != 0.0:
            side = math.copysign(1.0, omega)
            signs.append(side)
        pose = pose + np.array([0.0, 0.0, omega * 0.01])
    assert signs and all(s == first_side for s in signs[: len(signs) // 2])


PILLAR = [(0.0, 0.0, 0.25)]
WALLS = [(-2.5, -1.5, 2.5, -1.5), (2.5, -1.5, 2.5, 1.5), (2.5, 1.5, -2.5, 1.5),
         (-2.5, 1.5, -2.5, -1.5)]


def _drive(nav: DecoupledNavigator, pose: np.ndarray, steps: int) -> tuple[list, float]:
    """100 Hz unicycle (exact arcs), 5 Hz scans by ray casting; the path and min clearance."""
    dt, path, clear = 0.01, [pose[:2].copy()], math.inf
    for k in range(steps):
        if k % 20 == 0:
            ranges = ray_cast(pose[:2], pose[2], ANGLES, PILLAR, WALLS, P.range_max)
            nav.on_scan(ScanInput(ranges, float(ANGLES[0]), 2 * np.pi / BEAMS), pose, k * dt)
        v, omega = nav.on_pose(pose)
        assert 0.0 <= v <= P.v_max and abs(omega) <= P.w_max
        for _ in range(10):  # fine integration of the held command
            pose = pose + 0.1 * dt * np.array([v * math.cos(pose[2]), v * math.sin(pose[2]),
                                               omega])
        path.append(pose[:2].copy())
        clear = min(clear, clearance_to_world(pose[:2], PILLAR, WALLS) - P.r_body)
        if nav.arrived(pose):
            break
    return path, clear


def test_goes_round_a_pillar_on_its_line_and_returns_to_the_line() -> None:
    nav = DecoupledNavigator(P)
    nav.set_goal(np.array([2.0, 0.0]))
    path, clear = _drive(nav, np.array([-2.0, 0.0, 0.0]), 12_000)
    xy = np.array(path)
    assert nav.arrived(np.array([*xy[-1], 0.0]))
    assert clear > 0.0  # never touched the pillar or a wall
    assert np.max(np.abs(xy[:, 1])) > 0.25 + P.r_body  # it had to leave the line
    length = float(np.sum(np.hypot(*np.diff(xy, axis=0).T)))
    assert 4.0 < length < 5.5
    assert np.array_equal(nav.line_start, [-2.0, 0.0])  # planned once, never replanned
    late = xy[xy[:, 0] > 1.5]
    assert np.max(np.abs(late[:, 1])) < 0.1  # pure pursuit pulled it back onto the line


def test_no_scan_hold_and_arrival_give_zero_and_bad_scans_raise() -> None:
    nav = DecoupledNavigator(P)
    pose = np.array([0.0, 0.0, 0.0])
    assert nav.on_pose(pose) == (0.0, 0.0)  # no goal
    nav.set_goal(np.array([1.0, 0.0]))
    assert nav.on_pose(pose) == (0.0, 0.0)  # no scan yet
    scan = ScanInput(np.full(BEAMS, np.inf), float(ANGLES[0]), 2 * np.pi / BEAMS)
    result = nav.on_scan(scan, pose, 0.0)
    assert result is not None and result.status == "ok" and result.radius == 0.0
    assert nav.on_pose(pose)[0] > 0.0
    nav.hold()
    assert nav.on_pose(pose) == (0.0, 0.0)
    nav.on_scan(scan, pose, 0.2)
    bad = ScanInput(np.full(BEAMS, np.nan), float(ANGLES[0]), 2 * np.pi / BEAMS)
    with pytest.raises(InvalidScanError):
        nav.on_scan(bad, pose, 0.4)
    assert nav.on_pose(pose) == (0.0, 0.0)  # an invalid scan forgets the old one
    near = np.array([0.98, 0.01, 0.0])
    nav.on_scan(scan, near, 0.6)
    assert nav.arrived(near) and nav.on_pose(near) == (0.0, 0.0)


@pytest.mark.parametrize(("field", "value"), [("stop_m", 0.5), ("lookahead_m", 0.0),
                                               ("k_goal", math.nan),
                                               ("turn_in_place_rad", 2.0)])
def test_bad_gains_are_refused_once_by_the_factory(field, value) -> None:
    gains = DecoupledParams.model_construct(**{field: value})  # unchecked, as a caller's
    with pytest.raises(InvalidParamsError, match=field):
        make_decoupled_controller(P.r_body, P.v_max, P.w_max, gains)


def test_policy_field_defaults_and_names_a_bad_value() -> None:
    assert NavigatorParams().policy == "invariant_set"
    with pytest.raises(InvalidParamsError, match="'policy'"):
        params_from_mapping({"policy": "straight"})


def _laser(stamp: float) -> LaserScan:
    return LaserScan(stamp=stamp, angle_min=float(ANGLES[0]), angle_max=float(ANGLES[-1]),
                     angle_increment=2 * np.pi / BEAMS, time_increment=0.0, scan_time=0.2,
                     range_min=0.16, range_max=8.0, ranges=np.full(BEAMS, np.inf))


def test_runtime_with_the_decoupled_policy_keeps_the_safety_rules() -> None:
    rt = AgentRuntime("r1", P, clock=lambda: 0.0, goal=(2.0, 0.0))
    assert isinstance(rt.navigator, DecoupledNavigator)
    cmd, _ = rt.on_pose(Pose2D(stamp=0.0, x=0.0, y=0.0, yaw=0.0))
    assert (cmd.v, cmd.omega) == (0.0, 0.0)  # no scan yet
    info = rt.on_scan(_laser(0.0))
    assert info is not None and info.status == "ok" and info.D.size == 0
    assert (info.waypoint_x, info.waypoint_y) == pytest.approx((GAINS.lookahead_m, 0.0))
    cmd, _ = rt.on_pose(Pose2D(stamp=0.05, x=0.0, y=0.0, yaw=0.0))
    assert cmd.v > 0.0
    # a plan past its certified horizon: stop
    cmd, _ = rt.on_pose(Pose2D(stamp=P.certified_horizon + 0.1, x=0.0, y=0.0, yaw=0.0))
    assert (cmd.v, cmd.omega) == (0.0, 0.0)
    rt.on_scan(_laser(P.certified_horizon + 0.1))
    rt.on_estop("all", EStop(stamp=1.0, engaged=True))
    cmd, _ = rt.on_pose(Pose2D(stamp=P.certified_horizon + 0.15, x=0.0, y=0.0, yaw=0.0))
    assert (cmd.v, cmd.omega) == (0.0, 0.0)


def test_gains_come_from_the_decoupled_table_and_bad_ones_are_named(tmp_path) -> None:
    """`[decoupled]` in a --params file sets the tracker's gains (a longer lookahead moves
    the pursuit target); a bad gain fails where the file is read, naming the table."""
    path = tmp_path / "params.toml"
    path.write_text('policy = "decoupled"\n[decoupled]\nlookahead_m = 0.8\n')
    params = load_params(path)
    assert params.decoupled.lookahead_m == 0.8
    targets = []
    for p in (NavigatorParams(policy="decoupled"), params):
        nav = DecoupledNavigator(p)
        nav.set_goal(np.array([3.0, 0.0]))
        nav.on_scan(ScanInput(np.full(BEAMS, np.inf), float(ANGLES[0]), 2 * np.pi / BEAMS),
                    np.zeros(3), 0.0)
        targets.append(nav.waypoint_world[0])
    assert targets[0] == pytest.approx(0.3) and targets[1] == pytest.approx(0.8)
    path.write_text("[decoupled]\nstop_m = 0.5\n")
    with pytest.raises(InvalidParamsError, match=r"'decoupled'.*stop_m"):
        load_params(path)
