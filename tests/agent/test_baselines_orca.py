"""The ORCA baseline: two robots in closed loop on their own scans and perception, a wall
against brute-force sweeps, the obstacle segments against the scan, the unicycle limits."""

from __future__ import annotations

import cmath
import math
from pathlib import Path

import numpy as np
import pytest
from agent_test_helpers import clearance_to_world, ray_cast
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st
from pydantic import ValidationError

from agent.baselines.orca import (
    OrcaNavigator,
    make_unicycle_converter,
    neighbour_agents,
    simplified_chain,
    static_segments,
    unicycle_command,
)
from agent.baselines.params import OrcaParams
from agent.errors import InvalidParamsError, InvalidScanError
from agent.params import NavigatorParams, load_params, params_from_mapping
from agent.perception import Perception
from agent.perception.pipeline import TrackSnapshot
from agent.runtime import AgentRuntime
from agent.scan import ScanInput
from schemas.messages import LaserScan, Pose2D

P = NavigatorParams(policy="orca")
BEAMS = 360
INC = 2 * math.pi / BEAMS
ANGLES = -math.pi + INC * np.arange(BEAMS)
PERIOD = 1.0 / P.scan_rate_hz
POSE_DT = 0.02  # s: 50 Hz poses, ten per scan
TAU_OBST = P.orca.time_horizon_obst_s
BIAS = P.orca.symmetry_break_rad


def toward(direction: float, speed: float = P.v_max) -> np.ndarray:
    """The preferred velocity for a goal at bearing direction (rad): speed along it,
    turned BIAS clockwise (keep right)."""
    return speed * np.array([math.cos(direction - BIAS), math.sin(direction - BIAS)])


# -- harness: exact unicycle arcs, analytic scans ----------------------------------------
def arc(pose: np.ndarray, v: float, omega: float, dt: float) -> np.ndarray:
    """The unicycle's exact pose after dt at constant (v, omega)."""
    x, y, th = (float(q) for q in pose)
    if abs(omega) < 1e-12:
        return np.array([x + v * dt * math.cos(th), y + v * dt * math.sin(th), th])
    th2 = th + omega * dt
    return np.array([x + v / omega * (math.sin(th2) - math.sin(th)),
                     y - v / omega * (math.cos(th2) - math.cos(th)), th2])


def body_mask(pose: np.ndarray, circles: list[tuple], ranges: np.ndarray) -> np.ndarray:
    """Ground truth: the beams whose return is on one of the circles."""
    alone = ray_cast(pose[:2], float(pose[2]), ANGLES, circles, [], P.range_max)
    with np.errstate(invalid="ignore"):
        return np.isfinite(alone) & (np.abs(alone - ranges) < 1e-9)


def static_scan(pose: np.ndarray, segments: list[tuple]) -> ScanInput:
    ranges = ray_cast(pose[:2], float(pose[2]), ANGLES, [], segments, P.range_max)
    return ScanInput(ranges=ranges, angle_min=float(ANGLES[0]), angle_increment=INC)


def perceived_scan(pose: np.ndarray, circles: list[tuple], perception: Perception,
                   stamp: float) -> ScanInput:
    """A 360-beam scan of the circles from pose, run through a real Perception, packed as
    the runtime packs it."""
    ranges = ray_cast(pose[:2], float(pose[2]), ANGLES, circles, [], P.range_max)
    motion = perception.update(ranges, ANGLES, pose, stamp, P.range_min, P.range_max)
    return ScanInput(ranges=ranges, angle_min=float(ANGLES[0]), angle_increment=INC,
                     velocities=motion.velocities, moving=motion.moving,
                     unconfirmed=motion.unconfirmed, bodies=motion.track_id >= 0,
                     tracks=perception.tracks)


# -- (a) two ORCA robots head-on ---------------------------------------------------------
@pytest.mark.parametrize("offset", [0.0, 0.05])
def test_two_orca_robots_pass_head_on_without_contact(offset: float) -> None:
    """Each robot runs its own OrcaNavigator on its own scans (the other's disc, cast
    analytically) through its own real Perception: no state is shared. Both reach their
    goals within 40 s (4 m at 0.22 m/s takes 18 s) and the centres never come closer
    than 2 r_body at any 20 ms step; the commands stay inside the limits; and the other
    robot was seen as a confirmed moving track (the neighbour path, not the wall path)."""
    poses = [np.array([-2.0, offset, 0.0]), np.array([2.0, -offset, math.pi])]
    goals = [np.array([2.0, offset]), np.array([-2.0, -offset])]
    navs = [OrcaNavigator(P), OrcaNavigator(P)]
    perceptions = [Perception(P.perception), Perception(P.perception)]
    for nav, goal in zip(navs, goals, strict=True):
        nav.set_goal(goal)
    arrived: list[float | None] = [None, None]
    closest = math.inf
    seen_moving = [False, False]
    steps_per_scan = round(PERIOD / POSE_DT)
    for k in range(round(40.0 / POSE_DT)):
        t = k * POSE_DT
        if k % steps_per_scan == 0:
            for i in (0, 1):
                other = poses[1 - i]
                scan = perceived_scan(poses[i], [(other[0], other[1], P.r_body)],
                                      perceptions[i], t)
                _, vel, _ = neighbour_agents(scan, poses[i][:2], P.orca.neighbor_dist_m,
                                               P.perception.max_speed_mps)
                seen_moving[i] |= bool(np.any(np.hypot(vel[:, 0], vel[:, 1]) > 0.1))
                navs[i].on_scan(scan, poses[i], t)
        commands = [navs[i].on_pose(poses[i]) for i in (0, 1)]
        for i, (v, omega) in enumerate(commands):
            assert 0.0 <= v <= P.v_max and abs(omega) <= P.w_max
            poses[i] = arc(poses[i], v, omega, POSE_DT)
            if arrived[i] is None and navs[i].arrived(poses[i]):
                arrived[i] = t + POSE_DT
        closest = min(closest, math.hypot(*(poses[0][:2] - poses[1][:2])))
        assert closest >= 2 * P.r_body, (t, closest)
        if None not in arrived:
            break
    assert None not in arrived, arrived
    assert all(seen_moving)


# -- (b) a wall ahead --------------------------------------------------------------------
def _distances(q: np.ndarray, seg: np.ndarray) -> np.ndarray:
    """Distance (N, S) m from every point q (N, 2) to every segment seg (S, 2, 2)."""
    a, ab = seg[:, 0], seg[:, 1] - seg[:, 0]
    rel = q[:, None, :] - a[None]
    denom = np.einsum("sk,sk->s", ab, ab)
    t = np.clip(np.einsum("nsk,sk->ns", rel, ab) / np.where(denom > 0, denom, 1.0), 0, 1)
    return np.linalg.norm(rel - t[..., None] * ab[None], axis=-1)


def _swept_clearance(position: np.ndarray, velocity: np.ndarray, wall: tuple) -> float:
    """Smallest clearance (m) to the wall of the centre moving at velocity over the
    obstacle horizon, marched in 1 ms steps (brute force)."""
    ts = np.linspace(0.0, TAU_OBST, round(TAU_OBST * 1000) + 1)
    centres = position + ts[:, None] * velocity
    return float(_distances(centres, np.array(wall, dtype=float).reshape(1, 2, 2)).min())


@settings(max_examples=30, deadline=None)
@given(st.floats(P.r_inflated + 0.02, 1.0), st.floats(-math.pi, math.pi),
       st.floats(-1.0, 1.0), st.floats(0.4, 3.0), st.floats(-math.pi, math.pi),
       st.floats(-0.5, 0.5))
def test_wall_ahead_never_gets_a_velocity_into_it(distance, bearing, tilt, half_length, yaw,
                                                   goal_side) -> None:
    """A wall segment (static beams only) between the robot and its goal: at every scan
    of a closed loop, ORCA's velocity swept over time_horizon_obst keeps the inflated disc
    off the true wall (brute force against the analytic segment; 1 mm for float32); when
    tracking error has already brought the robot inside r_inflated, the velocity does
    not close in on the wall. The body never touches the wall. This holds within the
    LiDAR's blind zone too (range_min > r_inflated: the closest readings are clamped)."""
    u = np.array([math.cos(bearing), math.sin(bearing)])
    along = np.array([-math.sin(bearing + tilt), math.cos(bearing + tilt)])
    centre = distance * u
    a, b = centre - half_length * along, centre + half_length * along
    wall = (a[0], a[1], b[0], b[1])
    start_clearance = clearance_to_world(np.zeros(2), [], [wall])
    assume(start_clearance >= P.r_inflated + 0.01)
    nav = OrcaNavigator(P)
    nav.set_goal((distance + 1.0) * u + goal_side * along)  # behind the wall
    pose = np.array([0.0, 0.0, yaw])
    steps_per_scan = round(PERIOD / POSE_DT)
    for k in range(20):
        nav.on_scan(static_scan(pose, [wall]), pose, k * PERIOD)
        vel = nav.velocity
        assert vel is not None
        clearance = clearance_to_world(pose[:2], [], [wall])
        if clearance >= P.r_inflated:
            assert _swept_clearance(pose[:2], vel, wall) >= P.r_inflated - 1e-3
        else:
            nearer = _swept_clearance(pose[:2], vel, wall)
            assert nearer >= clearance - 1e-3
        for _ in range(steps_per_scan):
            pose = arc(pose, *nav.on_pose(pose), POSE_DT)
            assert clearance_to_world(pose[:2], [], [wall]) >= P.r_body


def test_wall_straight_ahead_stops_short_of_it() -> None:
    """Facing a long wall 0.5 m ahead with the goal right behind it: the robot drives up
    to it (within r_inflated + 5 cm after 10 s) but never closer than r_inflated - 1 cm
    (the unicycle's tracking error inside RVO2's 0.2 s step)."""
    wall = (0.5, -3.0, 0.5, 3.0)
    nav = OrcaNavigator(P)
    nav.set_goal(np.array([1.0, 0.0]))
    pose = np.array([0.0, 0.0, 0.0])
    for k in range(50):
        nav.on_scan(static_scan(pose, [wall]), pose, k * PERIOD)
        for _ in range(round(PERIOD / POSE_DT)):
            pose = arc(pose, *nav.on_pose(pose), POSE_DT)
            assert 0.5 - pose[0] >= P.r_inflated - 0.01
    assert 0.5 - pose[0] <= P.r_inflated + 0.05  # it did drive up to the wall


# -- obstacle segments from the scan -----------------------------------------------------
room = st.tuples(st.floats(0.3, 2.0), st.floats(0.3, 2.0), st.floats(0.3, 2.0),
                 st.floats(0.3, 2.0))
disc = st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5), st.floats(0.08, 0.3))


@settings(max_examples=40, deadline=None)
@given(room, st.lists(disc, max_size=4), st.floats(-math.pi, math.pi),
       st.floats(0.0, 0.02), st.floats(0.3, 1.5), st.integers(0, 2**31 - 1))
# a beam straight into a corner of the room, which the ray caster misses (+inf): a CI draw
@example(walls=(0.3, 2.0, 1.0, 0.3), discs=[], yaw=0.0, noise=0.0, reach=1.0, seed=0)
def test_static_segments_cover_the_structure_and_only_it(walls, discs, yaw, noise, reach,
                                                         seed) -> None:
    """On a scan of a random box room with discs (the discs' beams are bodies), with
    range noise: every static point within reach lies within tol of a returned segment
    (nothing near is dropped); every returned segment is within reach + tol; and every point
    of every segment lies within tol of the polyline through consecutive static points at
    most join_gap apart, or within a beam footprint of a lone static point (nothing is
    invented, nothing is drawn across a body or a passable gap). Brute force throughout."""
    rng = np.random.default_rng(seed)
    left, right, down, up = walls
    box = [(-left, -down, right, -down), (right, -down, right, up), (right, up, -left, up),
           (-left, up, -left, -down)]
    circles = [(x, y, r) for x, y, r in discs
               if math.hypot(x, y) > r + 0.05 and -left < x < right and -down < y < up]
    pose = np.array([0.0, 0.0, yaw])
    ranges = ray_cast(pose[:2], yaw, ANGLES, circles, box, P.range_max)
    bodies = body_mask(pose, circles, ranges)
    ranges = ranges + rng.normal(0.0, noise, BEAMS)
    # world axes, robot at the origin: what the navigator hands static_segments
    pts = np.stack([ranges * np.cos(ANGLES + yaw), ranges * np.sin(ANGLES + yaw)], axis=1)
    static = ~bodies
    tol, gap = 0.01, 2 * P.r_inflated
    seg = static_segments(pts, static, True, gap, reach, INC, tol)
    near = static & (np.hypot(pts[:, 0], pts[:, 1]) <= reach)
    if np.count_nonzero(near):
        assert seg.shape[0] and np.all(_distances(pts[near], seg).min(axis=1) <= tol + 1e-9)
    if not seg.shape[0]:
        return
    assert np.all(_distances(np.zeros((1, 2)), seg) <= reach + tol)
    nxt = (np.arange(BEAMS) + 1) % BEAMS
    with np.errstate(invalid="ignore"):  # beams with no return are at inf: never joinable
        joinable = static & static[nxt] & (np.linalg.norm(pts[nxt] - pts, axis=1) <= gap)
    # a beam with no return is no point at all (a lone one would be at inf)
    lonely = static & np.isfinite(ranges) & ~joinable & ~joinable[np.arange(BEAMS) - 1]
    chain = np.stack([pts[joinable], pts[nxt][joinable]], axis=1)
    w = np.linspace(0.0, 1.0, 11)[:, None, None]
    samples = ((1 - w) * seg[None, :, 0] + w * seg[None, :, 1]).reshape(-1, 2)
    d_chain = _distances(samples, chain).min(axis=1) - tol if len(chain) else np.inf
    lone = pts[lonely]
    d_lone = (np.linalg.norm(samples[:, None] - lone[None], axis=-1)
              - 0.5 * np.linalg.norm(lone, axis=1) * INC).min(axis=1) if len(lone) else np.inf
    assert np.all(np.minimum(d_chain, d_lone) <= 1e-9)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-2, 2), st.floats(-2, 2)), min_size=1, max_size=30),
       st.floats(1e-3, 0.2))
def test_simplified_chain_stays_within_tol_of_every_point(raw, tol) -> None:
    """Every point of the chain lies within tol of the simplified polyline, whose
    vertices are chain points in order with both ends kept (brute force distances)."""
    chain = np.array(raw, dtype=float)
    out = simplified_chain(chain, tol)
    assert np.array_equal(out[0], chain[0]) and np.array_equal(out[-1], chain[-1])
    order = [int(np.flatnonzero((chain == v).all(axis=1))[0]) for v in out]
    assert order == sorted(order) or len(set(map(tuple, raw))) < len(raw)
    seg = np.stack([out[:-1], out[1:]], axis=1) if len(out) > 1 else np.array([[out[0]] * 2])
    assert np.all(_distances(chain, seg).min(axis=1) <= tol + 1e-9)


# -- neighbours --------------------------------------------------------------------------
def _tracks(positions, velocities, radii, confirmed) -> TrackSnapshot:
    n = len(radii)
    return TrackSnapshot(np.arange(n), np.array(positions, dtype=float).reshape(n, 2),
                         np.array(velocities, dtype=float).reshape(n, 2),
                         np.array(radii, dtype=float), np.array(confirmed, dtype=bool),
                         np.full(n, 5))


def test_neighbours_are_the_scans_tracks_near_the_robot() -> None:
    """Within neighbor_dist by centre, relative to the robot; velocity only when
    confirmed and not faster than the trusted limit."""
    tracks = _tracks([[1.0, 1.0], [4.5, 1.0], [1.0, 2.0], [1.5, -1.0]],
                     [[0.3, 0.0], [0.0, 0.0], [0.2, 0.2], [2.0, 0.0]],
                     [0.2, 0.2, 0.3, 0.15], [True, True, False, True])
    scan = ScanInput(np.full(BEAMS, np.inf), float(ANGLES[0]), INC, tracks=tracks)
    rel, vel, radii = neighbour_agents(scan, np.array([1.0, 0.0]), 3.0, 1.5)
    np.testing.assert_allclose(rel, [[0.0, 1.0], [0.0, 2.0], [0.5, -1.0]])
    np.testing.assert_allclose(vel, [[0.3, 0.0], [0.0, 0.0], [0.0, 0.0]])
    np.testing.assert_allclose(radii, [0.2, 0.3, 0.15])
    empty = neighbour_agents(ScanInput(np.ones(3), 0.0, 0.1), np.zeros(2), 3.0, 1.5)
    assert all(x.shape[0] == 0 for x in empty)


def test_an_oncoming_body_bends_the_velocity_and_a_far_one_does_not() -> None:
    """Free space: ORCA's velocity is the preferred one, v_max at the goal (turned BIAS
    right). A sensed body coming head-on within the horizon changes it; the same body
    beyond neighbor_dist does not."""
    pose = np.array([0.0, 0.0, 0.0])
    ranges = np.full(BEAMS, np.inf)

    def velocity_with(tracks: TrackSnapshot | None) -> np.ndarray:
        nav = OrcaNavigator(P)
        nav.set_goal(np.array([3.0, 0.0]))
        nav.on_scan(ScanInput(ranges, float(ANGLES[0]), INC, tracks=tracks), pose, 0.0)
        return nav.velocity

    np.testing.assert_allclose(velocity_with(None), toward(0.0), atol=1e-6)
    oncoming = _tracks([[1.0, 0.0]], [[-0.5, 0.0]], [0.2], [True])
    bent = velocity_with(oncoming)
    assert np.linalg.norm(bent - toward(0.0)) > 0.05
    far = _tracks([[P.orca.neighbor_dist_m + 0.5, 0.0]], [[-0.5, 0.0]], [0.2], [True])
    np.testing.assert_allclose(velocity_with(far), toward(0.0), atol=1e-6)


# -- the navigator interface -------------------------------------------------------------
def test_plan_result_goal_approach_hold_and_invalid_scans() -> None:
    nav = OrcaNavigator(P)
    free = ScanInput(np.full(BEAMS, np.inf), float(ANGLES[0]), INC)
    pose = np.array([1.0, 2.0, 0.7])
    assert nav.on_scan(free, pose, 0.0) is None  # no goal
    assert nav.on_pose(pose) == (0.0, 0.0)
    nav.set_goal(np.array([4.0, 6.0]))
    res = nav.on_scan(free, pose, 0.0)
    assert res is not None and res.status == "ok" and res.radius == 0.0
    assert res.directions.size == 0 and res.D.size == 0
    # the waypoint is one period of v_max towards the goal, in the scan frame
    bearing = cmath.phase(complex(3.0, 4.0))
    np.testing.assert_allclose(res.waypoint, PERIOD * toward(bearing - 0.7), atol=1e-6)
    np.testing.assert_allclose(nav.waypoint_world, pose[:2] + PERIOD * toward(bearing),
                               atol=1e-6)
    v, omega = nav.on_pose(pose)
    assert 0.0 < v <= P.v_max and omega > 0.0  # goal to the left of the heading
    nav.hold()
    assert nav.on_pose(pose) == (0.0, 0.0) and nav.waypoint_world is None
    # within v_max * goal_slowdown_s of the goal: "latched", speed distance / slowdown
    near = np.array([4.0 - 0.06, 6.0 - 0.08, 0.0])
    res = nav.on_scan(free, near, 1.0)
    assert res.status == "latched"
    assert math.hypot(*nav.velocity) == pytest.approx(0.1 / P.orca.goal_slowdown_s, rel=1e-5)
    at_goal = np.array([4.0 + 0.01, 6.0, 0.0])
    assert nav.arrived(at_goal) and nav.on_pose(at_goal) == (0.0, 0.0)
    # the goal itself: ORCA stands still, "holding"
    assert nav.on_scan(free, np.array([4.0, 6.0, 0.0]), 2.0).status == "holding"
    assert nav.on_pose(np.array([4.0, 6.0, 0.0])) == (0.0, 0.0)
    nav.on_scan(free, pose, 3.0)
    assert nav.on_pose(pose) != (0.0, 0.0)
    with pytest.raises(InvalidScanError):
        nav.on_scan(ScanInput(np.full(BEAMS, np.nan), float(ANGLES[0]), INC), pose, 4.0)
    assert nav.on_pose(pose) == (0.0, 0.0) and nav.velocity is None


def test_runtime_runs_the_orca_policy() -> None:
    rt = AgentRuntime("r1", P, clock=lambda: 0.0, goal=(2.0, 0.0))
    assert isinstance(rt.navigator, OrcaNavigator)
    rt.on_pose(Pose2D(stamp=0.0, x=0.0, y=0.0, yaw=0.0))
    info = rt.on_scan(LaserScan(stamp=0.0, angle_min=float(ANGLES[0]),
                                angle_max=float(ANGLES[-1]), angle_increment=INC,
                                time_increment=0.0, scan_time=0.2, range_min=0.16,
                                range_max=8.0, ranges=np.full(BEAMS, np.inf)))
    assert info is not None and info.status == "ok" and info.D.size == 0
    want = PERIOD * toward(0.0)
    assert (info.waypoint_x, info.waypoint_y) == pytest.approx(tuple(want), abs=1e-6)
    cmd, _ = rt.on_pose(Pose2D(stamp=0.05, x=0.0, y=0.0, yaw=0.0))
    assert cmd.v == pytest.approx(P.v_max * math.cos(BIAS), abs=1e-6)
    assert cmd.omega == pytest.approx(-P.orca.k_heading * BIAS, abs=1e-6)


# -- (c) parameters ----------------------------------------------------------------------
@pytest.mark.parametrize("key, value", [
    ("neighbor_dist_m", 0.0), ("neighbor_dist_m", -1.0), ("neighbor_dist_m", math.inf),
    ("max_neighbors", 0), ("max_neighbors", 2.5), ("time_horizon_s", 0.0),
    ("time_horizon_obst_s", math.nan), ("goal_slowdown_s", -0.1), ("k_heading", 0.0),
    ("turn_in_place_rad", 0.0), ("turn_in_place_rad", 1.6), ("wall_tolerance_m", 0.0),
    ("symmetry_break_rad", -0.01), ("symmetry_break_rad", 0.5),
    ("no_such_key", 1.0),
])
def test_bad_orca_params_raise(key: str, value: float) -> None:
    with pytest.raises(ValidationError):
        OrcaParams(**{key: value})
    with pytest.raises(InvalidParamsError, match=f"orca.{key}"):
        params_from_mapping({"policy": "orca", "orca": {key: value}})


def test_orca_params_from_a_toml_table(tmp_path: Path) -> None:
    path = tmp_path / "p.toml"
    path.write_text('policy = "orca"\n[orca]\nneighbor_dist_m = 2.5\nmax_neighbors = 4\n'
                    "time_horizon_s = 1.5\n")
    p = load_params(path)
    assert p.policy == "orca"
    assert (p.orca.neighbor_dist_m, p.orca.max_neighbors, p.orca.time_horizon_s) == (2.5, 4,
                                                                                      1.5)
    assert p.orca.time_horizon_obst_s == OrcaParams().time_horizon_obst_s
    with pytest.raises(ValidationError):
        p.orca.k_heading = 3.0  # type: ignore[misc]  # frozen


@pytest.mark.parametrize("kwargs", [
    {"v_max": 0.0}, {"w_max": -1.0}, {"k_heading": math.inf}, {"turn_in_place_rad": 2.0},
])
def test_bad_converter_gains_raise(kwargs: dict[str, float]) -> None:
    args = {"v_max": 0.22, "w_max": 2.84, "k_heading": 2.0, "turn_in_place_rad": 1.0} | kwargs
    with pytest.raises(InvalidParamsError):
        make_unicycle_converter(**args)


# -- (d) the unicycle conversion ---------------------------------------------------------
@settings(max_examples=300, deadline=None)
@given(st.just(0.0) | st.floats(1e-6, 1.0), st.floats(-math.pi, math.pi),
       st.floats(-10.0, 10.0),
       st.floats(0.05, 1.0), st.floats(0.1, 5.0), st.floats(0.1, 10.0),
       st.floats(0.05, math.pi / 2))
def test_unicycle_command_respects_the_limits(speed, direction, yaw, v_max, w_max, k_heading,
                                              turn) -> None:
    """0 <= v <= v_max and |omega| <= w_max for any velocity (up to several v_max) and
    heading; against an oracle for the heading error (complex phase): the robot turns
    towards the velocity at k_heading |e| (clipped), drives at min(|u| cos e, v_max), and
    only on the spot beyond the turn threshold."""
    u = speed * np.array([math.cos(direction), math.sin(direction)])
    v, omega = make_unicycle_converter(v_max, w_max, k_heading, turn)(u, yaw)
    assert 0.0 <= v <= v_max and abs(omega) <= w_max
    if speed == 0.0:
        assert (v, omega) == (0.0, 0.0)
        return
    err = cmath.phase(complex(u[0], u[1]) * cmath.exp(-1j * yaw))
    assume(abs(abs(err) - turn) > 1e-9 and abs(abs(err) - math.pi) > 1e-9)
    assert omega == pytest.approx(math.copysign(min(w_max, k_heading * abs(err)), err),
                                  abs=1e-9)
    if abs(err) > turn:
        assert v == 0.0
    else:
        assert v == pytest.approx(min(v_max, speed * math.cos(err)), abs=1e-12)
    assert unicycle_command(u, yaw, v_max, w_max, k_heading, turn) == (v, omega)
