"""The jam resolver: reproducible, robot-specific backoff; every waypoint within D; jams resolve.

Oracles: brute force over the rays (retreat_step), dense time sampling (approaching), the
uniform distribution (backoff), the launcher's seeds (one per robot), and a closed loop of
two robots with their own scans in a 1 m corridor (ray casting, agent_test_helpers).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from agent_test_helpers import ray_cast
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from agent.constraints import direction_basis
from agent.errors import InvalidParamsError
from agent.liveness import (
    INSIDE_SLOTS,
    MAX_DOUBLINGS,
    OUTSIDE_SLOTS,
    JamResolver,
    approaching,
    away_from,
    backoff_wait,
    blocking_points,
    in_passage,
    retreat_aim,
    retreat_step,
)
from agent.navigator import Navigator
from agent.params import NavigatorParams
from agent.planner import Planner
from agent.scan import MeasurementSet, ScanInput, measurement_points
from deploy.bench.suite import seed_variant
from deploy.run.launcher import agent_params, scenario_path
from schemas.scenario import load_scenario

# -- (a) backoff draws: reproducible per seed, different between robots ------------------


def _draws(seed: int, jams: int, n: int = 32) -> list[float]:
    rng = np.random.default_rng(seed)
    return [backoff_wait(rng, jams, 4.0) for _ in range(n)]


def test_backoff_is_reproducible_for_a_seed_and_differs_between_seeds() -> None:
    assert _draws(7, 3) == _draws(7, 3)
    assert _draws(7, 3) != _draws(8, 3)


@pytest.mark.parametrize("jams", [1, 2, 3, MAX_DOUBLINGS + 1, MAX_DOUBLINGS + 4])
def test_backoff_window_doubles_per_jam_and_is_uniform(jams: int) -> None:
    slot = 4.0
    window = slot * 2 ** min(jams - 1, MAX_DOUBLINGS)
    rng = np.random.default_rng(123)
    draws = np.array([backoff_wait(rng, jams, slot) for _ in range(4000)])
    assert draws.min() >= 0.0 and draws.max() < window
    # uniform on [0, window): a window half or twice as wide fails this at once
    assert stats.kstest(draws, stats.uniform(loc=0.0, scale=window).cdf).pvalue > 1e-3


@pytest.mark.parametrize(("jams", "slot", "cap"), [(0, 4.0, 4), (1, 0.0, 4), (1, 4.0, -1)])
def test_backoff_refuses_bad_arguments(jams: int, slot: float, cap: int) -> None:
    with pytest.raises(InvalidParamsError):
        backoff_wait(np.random.default_rng(0), jams, slot, cap)


def test_launcher_gives_every_robot_its_own_reproducible_seed() -> None:
    base = load_scenario(scenario_path("doorway"))
    seeds = [agent_params(base, r)["rng_seed"] for r in base.robots]
    assert len(set(seeds)) == len(seeds)  # different robots, different streams
    assert seeds == [agent_params(base, r)["rng_seed"] for r in base.robots]  # stable
    other = seed_variant(base, 1)
    assert set(seeds).isdisjoint(agent_params(other, r)["rng_seed"] for r in other.robots)
    # the robots' resolvers, jammed by the same scans, wait different times
    waits = [_jam_waits(int(s)) for s in seeds]
    assert len({w[0] for w in waits}) == len(seeds)
    assert waits[0] == _jam_waits(int(seeds[0]))  # and the same again for the same seed
    # each robot's planner draws from its own seed
    a = Planner(NavigatorParams(rng_seed=int(seeds[0])))
    b = Planner(NavigatorParams(rng_seed=int(seeds[0])))
    c = Planner(NavigatorParams(rng_seed=int(seeds[1])))
    assert _planner_wait(a) == _planner_wait(b) != _planner_wait(c)


# -- helpers: measurement sets and scans with bodies -------------------------------------

BEAMS = 72
ANGLES = -np.pi + 2 * np.pi / BEAMS * np.arange(BEAMS)
BASIS = direction_basis(ANGLES)
OPEN_D = np.full(BEAMS, 1.0)


def _ms(points: list[tuple[float, float]], velocity: tuple[float, float] = (0.0, 0.0),
        bodies: bool = True) -> MeasurementSet:
    pts = np.array(points, dtype=float).reshape(-1, 2)
    k = pts.shape[0]
    moving = np.full(k, math.hypot(*velocity) > 0.0)
    return MeasurementSet(points=pts, velocities=np.tile(np.array(velocity, float), (k, 1)),
                          moving=moving, unconfirmed=np.zeros(k, dtype=bool),
                          bodies=np.full(k, bodies))


NEAR, FAR = _ms([(0.4, 0.0)]), _ms([(2.0, 0.0)])


def _jam(resolver: JamResolver, t: float, goal_norm: float = 3.0,
         D: np.ndarray = OPEN_D) -> float:
    """Hold ``resolver`` stuck behind a body from ``t`` until it jams; then the gap opens
    (the other robot backed off too) and it waits. Returns the stamp its wait began."""
    slot = NavigatorParams().stall_time_s  # every resolver here runs on the defaults
    assert resolver.update(t, NEAR, BASIS, D, 0.0, goal_norm) is None  # progress baseline
    t_jam = t + OUTSIDE_SLOTS * slot + 0.2
    assert resolver.update(t_jam, NEAR, BASIS, D, 0.0, goal_norm) is not None
    assert resolver.phase == "retreat"
    resolver.update(t_jam + 0.2, FAR, BASIS, D, 0.0, goal_norm)  # the gap is open
    assert resolver.phase == "wait"
    return t_jam + 0.2


def _jam_waits(seed: int, jams: int = 3) -> list[float]:
    """The waits (s) a robot seeded ``seed`` draws in ``jams`` successive head-on jams."""
    p = NavigatorParams(rng_seed=seed)
    resolver = JamResolver(p, np.random.default_rng(p.rng_seed))
    waits, t = [], 0.0
    for _ in range(jams):
        began = _jam(resolver, t)
        assert resolver.resume_at is not None
        waits.append(resolver.resume_at - began)
        t = resolver.resume_at + 0.2
        assert resolver.update(t, FAR, BASIS, OPEN_D, 0.0, 3.0) is None  # resumed
    return waits


def _body_scan(ranges: np.ndarray, body: np.ndarray,
               velocity: tuple[float, float] = (0.0, 0.0)) -> ScanInput:
    vel = np.where(body[:, None], np.array(velocity), 0.0)
    moving = body & (math.hypot(*velocity) > 0.0)
    return ScanInput(ranges, float(ANGLES[0]), 2 * np.pi / BEAMS, velocities=vel,
                     moving=moving, bodies=body)


def _head_on_scan(ahead: float = 0.5, walls: list[tuple] | None = None) -> ScanInput:
    """A robot ``ahead`` m ahead (centre), walls (segments) or open room otherwise."""
    ranges = ray_cast(np.zeros(2), 0.0, ANGLES, [(ahead, 0.0, 0.105)], walls or [], 8.0)
    body = np.isfinite(ray_cast(np.zeros(2), 0.0, ANGLES, [(ahead, 0.0, 0.105)], [], 8.0))
    body &= ranges >= ahead - 0.105 - 1e-9  # the walls may hide part of it
    return _body_scan(np.where(np.isfinite(ranges), ranges, 3.0), body)


def _planner_phases(planner: Planner, goal: np.ndarray, t_end: float,
                    scans: tuple[ScanInput, ScanInput]) -> list[tuple[float, str, object]]:
    """(stamp, jam phase, result) of ``planner`` fed scans[0] until it retreats, then
    scans[1] (the other robot backed off too: the gap is open)."""
    out: list[tuple[float, str, object]] = []
    for k in range(round(t_end / 0.2) + 1):
        backed = any(phase == "retreat" for _, phase, _ in out)
        res = planner.plan(scans[1] if backed else scans[0], goal, 0.2 * k)
        out.append((0.2 * k, planner.jam_phase, res))
    return out


def _planner_wait(planner: Planner) -> float:
    rows = _planner_phases(planner, np.array([3.0, 0.0]), 40.0,
                           (_head_on_scan(), _head_on_scan(ahead=1.6)))
    wait = [t for t, phase, _ in rows if phase == "wait"]
    return round(wait[-1] - wait[0], 6)


# -- the jam logic, step by step ----------------------------------------------------------


def test_a_head_on_stall_retreats_away_then_waits_then_resumes() -> None:
    p = NavigatorParams(stall_time_s=1.0)
    planner = Planner(p, rng=np.random.default_rng(3))
    rows = _planner_phases(planner, np.array([3.0, 0.0]), 16.0,
                           (_head_on_scan(), _head_on_scan(ahead=1.6)))
    phases = [phase for _, phase, _ in rows]
    first = phases.index("retreat")
    # the greedy rule and the side step had their stall_time_s each; no jam before
    assert OUTSIDE_SLOTS * p.stall_time_s <= rows[first][0] <= OUTSIDE_SLOTS * p.stall_time_s + 0.4
    retreat = rows[first][2]
    assert retreat.status == "stalled" and retreat.radius >= p.r_body
    assert retreat.waypoint[0] < 0.0  # away from the body ahead
    assert retreat.waypoint[1] < 0.0  # and to the robot's right
    waits = [(t, res) for t, phase, res in rows if phase == "wait"]
    assert waits and all(res.status == "stalled" and res.radius == 0.0 for _, res in waits)
    assert waits[-1][0] - waits[0][0] < p.stall_time_s  # the first window: one slot
    assert "clear" in phases[phases.index("wait"):]  # it resumed


def test_a_robot_in_a_corridor_holds_on_longer_than_one_in_the_open() -> None:
    p = NavigatorParams(stall_time_s=1.0)
    walls = [(-3.0, 0.45, 3.0, 0.45), (-3.0, -0.45, 3.0, -0.45)]
    scans = (_head_on_scan(walls=walls), _head_on_scan(ahead=1.6, walls=walls))
    rows = _planner_phases(Planner(p), np.array([3.0, 0.0]), 12.0, scans)
    first = [phase for _, phase, _ in rows].index("retreat")
    assert rows[first][0] >= INSIDE_SLOTS * p.stall_time_s
    ms = measurement_points(scans[0], p)
    assert in_passage(ms, 0.0, 0.735)
    assert not in_passage(measurement_points(_head_on_scan(), p), 0.0, 0.735)


def test_a_wedged_robot_keeps_pushing_instead_of_waiting() -> None:
    resolver = JamResolver(NavigatorParams(), np.random.default_rng(0))
    tight = np.full(BEAMS, 0.05)  # no room to back off a body radius anywhere
    resolver.update(0.0, NEAR, BASIS, tight, 0.0, 3.0)
    assert resolver.update(20.0, NEAR, BASIS, tight, 0.0, 3.0) is None
    assert resolver.phase == "clear"
    # and a robot at its goal never backs away from it
    assert resolver.update(40.0, NEAR, BASIS, OPEN_D, 0.0, 0.04) is None
    assert resolver.phase == "clear"


def test_a_waiting_robot_gives_way_and_defers_to_a_body_coming_at_it() -> None:
    p = NavigatorParams()
    resolver = JamResolver(p, np.random.default_rng(0))
    _jam(resolver, 0.0)
    assert resolver.resume_at is not None
    t_up = resolver.resume_at
    # someone walks into the gap in front: the waiting robot backs away from it, within D
    move = resolver.update(t_up - 0.1, _ms([(0.5, 0.1)]), BASIS, OPEN_D, 0.0, 3.0)
    assert move is not None and move.phase == "wait" and 0.0 < move.s <= OPEN_D[move.n]
    assert BASIS[move.n, 0] < 0.0
    # its time is up, but a body is coming at it: it defers (carrier sense) ...
    coming = _ms([(1.2, 0.0)], velocity=(-0.3, 0.0))
    assert resolver.update(t_up + 0.1, coming, BASIS, OPEN_D, 0.0, 3.0) is not None
    # ... and goes once nobody is
    assert resolver.update(t_up + 0.3, FAR, BASIS, OPEN_D, 0.0, 3.0) is None
    # the next jam of the episode: a window twice as wide, and the deferral ends with it
    began = _jam(resolver, t_up + 0.5)
    assert resolver.jams == 2
    cap = began + 2 * (2 * p.stall_time_s) + 1e-9  # wait < window, then at most one window
    assert resolver.update(cap, coming, BASIS, OPEN_D, 0.0, 3.0) is None


def test_getting_on_by_the_blocking_distance_since_a_jam_ends_the_episode() -> None:
    p = NavigatorParams()
    resolver = JamResolver(p, np.random.default_rng(0))
    t = 0.0
    for jams in (1, 2):
        _jam(resolver, t)
        assert resolver.jams == jams and resolver.resume_at is not None
        t = resolver.resume_at + 0.2
        resolver.update(t, FAR, BASIS, OPEN_D, 0.0, 3.0)
    block = p.yield_distance_m + p.r_inflated
    resolver.update(t + 1.0, FAR, BASIS, OPEN_D, 0.0, 3.0 - 0.5 * block)
    _jam(resolver, t + 2.0, goal_norm=3.0 - 0.5 * block)
    assert resolver.jams == 3  # got on since the last jam, but less than the blocking reach
    t = resolver.resume_at + 0.2
    resolver.update(t, FAR, BASIS, OPEN_D, 0.0, 3.0 - 0.5 * block)
    resolver.update(t + 1.0, FAR, BASIS, OPEN_D, 0.0, 3.0 - 1.6 * block)
    _jam(resolver, t + 2.0, goal_norm=3.0 - 1.6 * block)
    assert resolver.jams == 1  # past it: a new episode


def test_a_route_point_handed_over_again_is_no_progress() -> None:
    p = NavigatorParams()
    resolver = JamResolver(p, np.random.default_rng(0))
    resolver.update(0.0, NEAR, BASIS, OPEN_D, 0.0, 0.3)
    for k in range(1, 50):  # the same way point, handed over anew at every scan
        resolver.goal_changed()
        resolver.update(0.2 * k, NEAR, BASIS, OPEN_D, 0.0, 0.3)
    assert resolver.phase == "retreat"
    # a way point farther on is a new baseline, not a jam of its own
    fresh = JamResolver(p, np.random.default_rng(0))
    fresh.update(0.0, NEAR, BASIS, OPEN_D, 0.0, 0.3)
    fresh.goal_changed()
    assert fresh.update(0.2, NEAR, BASIS, OPEN_D, 0.0, 2.0) is None


def test_a_way_point_in_reach_is_no_goal_in_reach() -> None:
    """A route's way point just ahead (latched, |W - T| = 0) with the real goal 3 m on along
    the route: a head-on jam there is still resolved (retreat); only the real goal in reach
    ends a jam. Without to_go the same way point is taken for the goal: no retreat."""
    p = NavigatorParams(stall_time_s=1.0)
    scan = _head_on_scan()
    way_point = np.array([0.05, 0.0])
    phases = {}
    for name, to_go in (("route", 3.0), ("goal", None)):
        planner = Planner(p, rng=np.random.default_rng(3))
        seen = []
        for k in range(round(12.0 / 0.2) + 1):
            planner.plan(scan, way_point, 0.2 * k, to_go=to_go)
            seen.append(planner.jam_phase)
        phases[name] = seen
    assert "retreat" in phases["route"]
    assert set(phases["goal"]) == {"clear"}


# -- (b) every waypoint of the jam logic lies within D on its ray --------------------------


def _within_d(res) -> bool:
    if res.radius == 0.0:
        return True  # W at the robot: the degenerate disc, free whenever some D > 0
    ang = math.atan2(res.waypoint[1], res.waypoint[0])
    on_ray = np.isclose(np.cos(res.directions - ang), 1.0, atol=1e-12)
    return bool(np.any(on_ray & (res.D - res.radius >= -1e-12)))


@settings(max_examples=60, deadline=None)
@given(
    ranges=st.lists(st.floats(0.25, 6.0), min_size=BEAMS, max_size=BEAMS),
    body_at=st.integers(0, BEAMS - 1), body_width=st.integers(1, 12),
    speed=st.sampled_from([0.0, 0.0, 0.15, 0.3]), heading=st.floats(-np.pi, np.pi),
    goal_angle=st.floats(-np.pi, np.pi), goal_dist=st.floats(1.0, 5.0),
    seed=st.integers(0, 2**32 - 1),
)
def test_every_jam_waypoint_is_inside_the_feasible_set(ranges, body_at, body_width, speed,
                                                       heading, goal_angle, goal_dist,
                                                       seed) -> None:
    body = np.zeros(BEAMS, dtype=bool)
    body[(body_at + np.arange(body_width)) % BEAMS] = True
    scan = _body_scan(np.array(ranges), body,
                      (speed * math.cos(heading), speed * math.sin(heading)))
    goal = goal_dist * np.array([math.cos(goal_angle), math.sin(goal_angle)])
    planner = Planner(NavigatorParams(stall_time_s=0.5, rng_seed=seed))
    phases = set()
    for k in range(60):  # the same scan: no progress, so stall, side step, jam, wait
        res = planner.plan(scan, goal, 0.2 * k)
        phases.add(planner.jam_phase)
        assert _within_d(res), (k, planner.jam_phase, res.status)


@settings(max_examples=200, deadline=None)
@given(
    D=st.lists(st.floats(0.0, 4.0), min_size=4, max_size=48),
    away_angle=st.floats(-np.pi, np.pi), aim_angle=st.floats(-np.pi, np.pi),
    step=st.floats(0.05, 1.0),
)
def test_retreat_step_is_the_best_move_away_within_d(D, away_angle, aim_angle, step) -> None:
    D = np.array(D)
    dirs = -np.pi + 2 * np.pi / D.shape[0] * np.arange(D.shape[0])
    basis = direction_basis(dirs)
    away = np.array([math.cos(away_angle), math.sin(away_angle)])
    aim = np.array([math.cos(aim_angle), math.sin(aim_angle)])
    got = retreat_step(basis, D, away, aim, step)
    # brute force: every ray strictly away, every s on it up to min(D, step)
    best_score = 0.0
    for t, d in zip(dirs, D, strict=True):
        u = np.array([math.cos(t), math.sin(t)])
        if u @ away <= 0.0:
            continue
        for s in np.linspace(0.0, min(d, step), 9):
            best_score = max(best_score, s * float(u @ aim))
    if got is None:
        assert best_score <= 1e-12  # nothing away from the blockers with room
        return
    n, s = got
    assert 0.0 < s <= min(D[n], step)  # inside the feasible set, at most one step
    u = basis[n, :2]
    assert u @ away > 0.0
    assert s * float(u @ aim) >= best_score - 1e-9


@settings(max_examples=100, deadline=None)
@given(bearing=st.floats(-np.pi, np.pi),
       pts=st.lists(st.tuples(st.floats(-2, 2), st.floats(-2, 2)), min_size=1, max_size=8))
def test_retreat_aim_backs_off_from_the_blockers_towards_the_right(bearing, pts) -> None:
    points = np.array(pts)
    away, aim = retreat_aim(bearing, points)
    assert math.isclose(float(np.hypot(*away)), 1.0, rel_tol=1e-9)
    assert math.isclose(float(np.hypot(*aim)), 1.0, rel_tol=1e-9)
    ref = away_from(points)
    if ref is not None:
        assert np.allclose(away, ref)
    right = np.array([math.sin(bearing), -math.cos(bearing)])
    assert aim @ right >= away @ right - 1e-9  # turned towards the robot's right


def test_away_from_points_opposite_the_nearer_points() -> None:
    pts = np.array([[0.4, 0.0], [2.0, 0.1]])
    a = away_from(pts)
    assert a is not None and a[0] < -0.99
    assert away_from(np.zeros((0, 2))) is None
    assert away_from(np.array([[1.0, 0.0], [-1.0, 0.0]])) is None  # evenly around


@settings(max_examples=150, deadline=None)
@given(px=st.floats(-3, 3), py=st.floats(-3, 3), vx=st.floats(-0.6, 0.6),
       vy=st.floats(-0.6, 0.6), radius=st.floats(0.2, 1.0), horizon=st.floats(0.5, 4.0))
def test_approaching_matches_dense_time_sampling(px, py, vx, vy, radius, horizon) -> None:
    ms = MeasurementSet(points=np.array([[px, py]]), velocities=np.array([[vx, vy]]),
                        moving=np.array([True]), unconfirmed=np.array([False]))
    got = approaching(ms, radius, horizon).shape[0] == 1
    t = np.linspace(0.0, horizon, 20001)
    d = np.hypot(px + t * vx, py + t * vy)
    closing = px * vx + py * vy < 0.0
    margin = 1e-3 * (1.0 + math.hypot(vx, vy))
    if closing and d.min() <= radius - margin:
        assert got
    if not closing or d.min() > radius + margin:
        assert not got


@settings(max_examples=150, deadline=None)
@given(bearing=st.floats(-np.pi, np.pi), reach=st.floats(0.3, 1.5),
       pts=st.lists(st.tuples(st.floats(-2, 2), st.floats(-2, 2)), min_size=1, max_size=10),
       tracked=st.lists(st.booleans(), min_size=10, max_size=10))
def test_in_passage_matches_the_side_sectors(bearing, reach, pts, tracked) -> None:
    points = np.array(pts)
    flags = np.array(tracked[: points.shape[0]])
    ms = MeasurementSet(points=points, velocities=np.zeros_like(points),
                        moving=np.zeros(points.shape[0], dtype=bool),
                        unconfirmed=np.zeros(points.shape[0], dtype=bool), bodies=flags)
    left = right = False
    for (x, y), body in zip(pts, flags, strict=True):
        rel = math.atan2(y, x) - bearing
        rel = math.atan2(math.sin(rel), math.cos(rel))  # wrapped to (-pi, pi]
        if body or math.hypot(x, y) > reach or math.hypot(x, y) == 0.0:
            continue
        margin = 1e-9
        left |= math.pi / 4 + margin < rel < 3 * math.pi / 4 - margin
        right |= -3 * math.pi / 4 + margin < rel < -math.pi / 4 - margin
    if left and right:
        assert in_passage(ms, bearing, reach)


def test_blocking_points_are_tracked_points_ahead_and_near() -> None:
    pts = np.array([[0.5, 0.0], [-0.5, 0.0], [0.5, 0.1], [2.0, 0.0], [0.3, 0.3]])
    ms = MeasurementSet(points=pts, velocities=np.zeros((5, 2)),
                        moving=np.array([False, False, False, False, True]),
                        unconfirmed=np.zeros(5, dtype=bool),
                        bodies=np.array([True, True, False, True, False]))
    got = blocking_points(ms, 0.0, 0.735)
    # behind, untracked (a wall) and too far are left out
    assert {tuple(p) for p in got.tolist()} == {(0.5, 0.0), (0.3, 0.3)}


def test_a_stall_without_bodies_is_left_to_the_side_step() -> None:
    resolver = JamResolver(NavigatorParams(), np.random.default_rng(0))
    wall = _ms([(0.4, 0.0)], bodies=False)
    resolver.update(0.0, wall, BASIS, OPEN_D, 0.0, 3.0)
    assert resolver.update(30.0, wall, BASIS, OPEN_D, 0.0, 3.0) is None
    assert resolver.phase == "clear" and resolver.jams == 0


# -- (c) two robots head on in a 1 m corridor get through --------------------------------

HALF_WIDTH = 0.5
CORRIDOR = [(-3.5, HALF_WIDTH, 3.5, HALF_WIDTH), (-3.5, -HALF_WIDTH, 3.5, -HALF_WIDTH)]
LOOP_BEAMS = 180
LOOP_ANGLES = -np.pi + 2 * np.pi / LOOP_BEAMS * np.arange(LOOP_BEAMS)


def _robot_scan(me: np.ndarray, other: np.ndarray, other_v: np.ndarray,
                r_body: float, static_speed: float) -> ScanInput:
    """What ``me`` sees: walls and the other robot; beams on the other robot are a tracked
    body, moving (with its true velocity in the scan frame) when it is faster than the
    perception's static threshold."""
    disc = [(other[0], other[1], r_body)]
    ranges = ray_cast(me[:2], me[2], LOOP_ANGLES, disc, CORRIDOR, 8.0)
    on_other = ray_cast(me[:2], me[2], LOOP_ANGLES, disc, [], 8.0)
    body = np.isfinite(on_other) & (on_other <= ranges)
    c, s = math.cos(me[2]), math.sin(me[2])
    v_scan = np.array([c * other_v[0] + s * other_v[1], -s * other_v[0] + c * other_v[1]])
    moving = body & (math.hypot(*other_v) >= static_speed)
    vel = np.where(moving[:, None], v_scan, 0.0)
    return ScanInput(ranges, float(LOOP_ANGLES[0]), 2 * np.pi / LOOP_BEAMS, velocities=vel,
                     moving=moving, bodies=body)


def _unicycle(pose: np.ndarray, v: float, om: float, dt: float) -> np.ndarray:
    if abs(om) > 1e-9:
        return pose + np.array([v / om * (math.sin(pose[2] + om * dt) - math.sin(pose[2])),
                                -v / om * (math.cos(pose[2] + om * dt) - math.cos(pose[2])),
                                om * dt])
    return pose + np.array([v * dt * math.cos(pose[2]), v * dt * math.sin(pose[2]), 0.0])


def corridor_swap(seed: int, params: list[NavigatorParams], t_max: float) -> float | None:
    """Two robots swap ends of the 1 m corridor; the time both arrived (s), or None.

    100 Hz physics, 20 Hz commands, 5 Hz scans (staggered); starts jittered by ``seed``.
    Raises AssertionError if the robots touch each other or a wall."""
    rng = np.random.default_rng(seed)
    poses = [np.array([-1.0, 0.0, 0.0]), np.array([1.0, 0.0, math.pi])]
    for pose in poses:
        pose += np.array([*rng.uniform(-0.05, 0.05, 2), rng.uniform(-0.1, 0.1)])
    goals = [np.array([2.8, 0.0]), np.array([-2.8, 0.0])]
    navs = [Navigator(p) for p in params]
    for nav, goal in zip(navs, goals, strict=True):
        nav.set_goal(goal)
    vel = [np.zeros(2), np.zeros(2)]
    cmds = [(0.0, 0.0), (0.0, 0.0)]
    dt = 0.01
    r_body = params[0].r_body
    for step in range(int(t_max / dt)):
        for i in (0, 1):
            if step % 20 == 10 * i:
                scan = _robot_scan(poses[i], poses[1 - i], vel[1 - i], r_body,
                                   params[i].perception.static_speed_mps)
                navs[i].on_scan(scan, poses[i], step * dt)
            if step % 5 == 0:
                cmds[i] = (0.0, 0.0) if navs[i].arrived(poses[i]) else navs[i].on_pose(poses[i])
        for i in (0, 1):
            new = _unicycle(poses[i], *cmds[i], dt)
            vel[i] = (new[:2] - poses[i][:2]) / dt
            poses[i] = new
            assert abs(poses[i][1]) < HALF_WIDTH - r_body, "touched a wall"
        assert math.hypot(*(poses[0][:2] - poses[1][:2])) > 2 * r_body, "robots touched"
        if all(nav.arrived(p) for nav, p in zip(navs, poses, strict=True)):
            return step * dt
    return None


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_two_robots_head_on_in_a_1m_corridor_both_get_through(seed: int) -> None:
    params = [NavigatorParams(rng_seed=2 * seed + i) for i in (0, 1)]
    arrived = corridor_swap(seed, params, t_max=180.0)
    # 5.6 m each at up to 0.22 m/s is 25 s; the bound leaves room for jams and waits
    assert arrived is not None, "the robots did not both get through"
