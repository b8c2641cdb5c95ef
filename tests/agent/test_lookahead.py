"""Predicted contacts against brute force, and the planner's look-ahead and escape."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.constraints import direction_basis
from agent.lookahead import Movers, contact_times, movers_in_scan_frame
from agent.params import NavigatorParams
from agent.perception.pipeline import TrackSnapshot
from agent.planner import Planner
from agent.scan import ScanInput

CLEAR = 0.135


def _brute_first_contact(u, reach, movers: Movers, v, horizon, dt=1e-3, delay=0.0):
    """Dense time sampling of the same motion model: the first t with contact, or inf."""
    for t in np.arange(0.0, horizon + dt / 2, dt):
        q = min(max(v * (t - delay), 0.0), reach) * u
        for k in range(len(movers)):
            p = movers.positions[k] + movers.velocities[k] * t
            limit = CLEAR + movers.radii[k] + 2.0 * movers.speed_std[k] * t
            if math.hypot(q[0] - p[0], q[1] - p[1]) <= limit:
                return t
    return math.inf


def _in_contact_at(t, u, reach, movers: Movers, v, delay=0.0, slack=1e-9) -> bool:
    """The same motion model at one instant: some mover within its clearance at ``t``."""
    q = min(max(v * (t - delay), 0.0), reach) * u
    p = movers.positions + movers.velocities * t
    limit = CLEAR + movers.radii + 2.0 * movers.speed_std * t
    return bool(np.any(np.hypot(q[0] - p[:, 0], q[1] - p[:, 1]) <= limit + slack))


coord = st.floats(-4.0, 4.0, allow_nan=False)
speed = st.floats(-1.5, 1.5, allow_nan=False)


@settings(max_examples=80, deadline=None)
@given(theta=st.floats(-math.pi, math.pi), reach=st.floats(0.0, 1.0),
       movers=st.lists(st.tuples(coord, coord, speed, speed, st.floats(0.1, 0.3),
                                 st.floats(0.0, 0.2)), min_size=1, max_size=3),
       delay=st.one_of(st.just(None), st.floats(0.0, 3.5)))
def test_contact_time_is_never_later_than_brute_force_and_never_misses(theta, reach, movers,
                                                                       delay):
    """Setting off at once (no delay) or after standing ``delay`` s (the turn)."""
    arr = np.array(movers)
    m = Movers(arr[:, 0:2], arr[:, 2:4], arr[:, 4], arr[:, 5])
    # starts in contact are the planner's D = 0 case, not the look-ahead's: skip them
    if np.any(np.hypot(arr[:, 0], arr[:, 1]) <= CLEAR + arr[:, 4] + 0.02):
        return
    got = contact_times(direction_basis(np.array([theta])), np.array([reach]), m, CLEAR,
                        0.22, 3.0, None if delay is None else np.array([delay]))[0]
    brute = _brute_first_contact(np.array([math.cos(theta), math.sin(theta)]), reach, m,
                                 0.22, 3.0, delay=delay or 0.0)
    # exact; brute force samples every millisecond, so it may date a contact up to 1 ms late,
    # or miss one that lasts under 1 ms: then the contact must hold at the instant given
    u = np.array([math.cos(theta), math.sin(theta)])
    if math.isinf(brute):
        assert math.isinf(got) or _in_contact_at(got, u, reach, m, 0.22, delay or 0.0, 1e-6)
    else:
        assert brute - 1e-3 - 1e-9 <= got <= brute + 1e-9


@settings(max_examples=80, deadline=None)
@given(theta=st.floats(-math.pi, math.pi), reach=st.floats(0.05, 1.0),
       delay=st.floats(0.0, 2.0), t_meet=st.floats(0.1, 2.9),
       offset=st.tuples(st.floats(-0.3, 0.3), st.floats(-0.3, 0.3)),
       velocity=st.tuples(speed, speed), radius=st.floats(0.1, 0.3),
       sigma=st.floats(0.0, 0.2))
def test_a_mover_met_on_the_way_is_dated_as_brute_force_dates_it(theta, reach, delay, t_meet,
                                                                  offset, velocity, radius,
                                                                  sigma):
    """A mover put where the robot will be at ``t_meet`` (within its clearance), the robot
    standing ``delay`` s before it sets off: a contact by ``t_meet``, dated as dense
    sampling dates it (random movers of the test above rarely meet the robot at all)."""
    u = np.array([math.cos(theta), math.sin(theta)])
    q = min(max(0.22 * (t_meet - delay), 0.0), reach) * u
    v = np.array(velocity)
    start = q + np.array(offset) - v * t_meet
    m = Movers(start[None, :], v[None, :], np.array([radius]), np.array([sigma]))
    if not (np.hypot(*np.array(offset)) <= CLEAR + radius
            and np.hypot(*start) > CLEAR + radius + 0.02):
        return  # not in contact at t_meet, or in contact from the start (the D = 0 case)
    got = contact_times(direction_basis(np.array([theta])), np.array([reach]), m, CLEAR,
                        0.22, 3.0, np.array([delay]))[0]
    brute = _brute_first_contact(u, reach, m, 0.22, 3.0, delay=delay)
    assert brute <= t_meet + 1e-3
    assert brute - 1e-3 - 1e-9 <= got <= brute + 1e-9


def _one_mover(x: float, vx: float, radius: float, speed_std: float) -> Movers:
    """One confirmed track at (x, 0) m walking at (vx, 0) m/s, as the planner gets it."""
    tracks = TrackSnapshot(np.array([1]), np.array([[x, 0.0]]), np.array([[vx, 0.0]]),
                           np.array([radius]), np.array([True]), np.array([10]),
                           np.array([speed_std]))
    return movers_in_scan_frame(tracks, np.zeros(3), 0.1)


def test_a_person_walking_straight_at_the_robot_is_avoided_seconds_ahead():
    """Open space, a person 3.5 m ahead walking at the robot at 1 m/s, the goal behind them:
    the paper's rule drives straight at them (nothing in 0.34 s), the look-ahead steps aside."""
    p = NavigatorParams()
    scan = _open_scan()
    goal = np.array([5.0, 0.0])
    movers = _one_mover(3.5, -1.0, 0.25, 0.02)
    paper = Planner(p).plan(scan, goal, 0.0)
    ahead = Planner(p).plan(scan, goal, 0.0, movers)
    assert abs(math.atan2(paper.waypoint[1], paper.waypoint[0])) < 1e-6
    # the paper's waypoint meets the person within the look-ahead (brute force)
    assert _brute_first_contact(np.array([1.0, 0.0]), paper.radius, movers, p.v_max,
                                p.lookahead_s) < p.lookahead_s
    bearing = abs(math.atan2(ahead.waypoint[1], ahead.waypoint[0]))
    assert bearing > math.radians(10)
    # and the chosen waypoint really is clear of the person for the look-ahead (brute force)
    u = ahead.waypoint / np.linalg.norm(ahead.waypoint)
    assert math.isinf(_brute_first_contact(u, float(np.linalg.norm(ahead.waypoint)), movers,
                                           p.v_max, p.lookahead_s))
    # within the feasible set: at most D along its ray
    assert ahead.radius <= float(ahead.D.max()) + 1e-12


def test_when_every_move_meets_a_walker_the_paper_rule_decides():
    """Walkers everywhere ahead (a slow one straight ahead whose position is very uncertain:
    2 sigma of 0.8 m/s grows its disc 4.8 m over the look-ahead): every move meets one
    within the look-ahead (brute force, ray by ray), so the look-ahead has no choice to make
    and the waypoint is the paper's, not a ray forced sideways towards the latest contact."""
    p = NavigatorParams()
    scan = _open_scan()
    goal = np.array([4.0, 1.0])
    movers = _one_mover(1.5, -0.5, 0.25, 0.8)
    paper = Planner(p).plan(scan, goal, 0.0)
    ahead = Planner(p).plan(scan, goal, 0.0, movers)
    reach = np.minimum(np.maximum(scan.basis()[:, :2] @ goal, 0.0), paper.D[:-1])
    for u, r in zip(scan.basis()[:, :2], reach, strict=True):
        if r > 0.0:
            assert _brute_first_contact(u, float(r), movers, p.v_max, p.lookahead_s) < 3.0
    assert np.array_equal(ahead.waypoint, paper.waypoint) and ahead.status == paper.status


def test_escape_moves_out_of_the_way_and_never_towards_a_wall():
    """A wall 0.3 m to the robot's left, a person 0.5 m ahead closing at 1.2 m/s (no disc is
    free of their sweep): the robot escapes to the right, never left into the wall."""
    p = NavigatorParams()
    n = 360
    angles = -math.pi + np.arange(n) * (2 * math.pi / n)
    ranges = np.full(n, np.inf)
    left = (angles > 0.2) & (angles < math.pi - 0.2)
    ranges[left] = 0.3 / np.sin(angles[left])  # the wall y = 0.3
    ahead = np.abs(angles) < 0.35
    ranges[ahead] = 0.5
    moving = ahead.copy()
    vel = np.zeros((n, 2))
    vel[ahead] = (-1.2, 0.0)
    scan = ScanInput(ranges=ranges, angle_min=float(angles[0]),
                     angle_increment=2 * math.pi / n, velocities=vel, moving=moving,
                     bodies=ahead.copy())
    movers = _one_mover(0.7, -1.2, 0.2, 0.05)
    hold = Planner(p).plan(scan, np.array([3.0, 0.0]), 0.0)
    assert hold.status == "holding"
    out = Planner(p).plan(scan, np.array([3.0, 0.0]), 0.0, movers)
    assert out.status == "escape" and out.radius > 0.0
    assert out.waypoint[1] <= 1e-9  # never towards the wall on the left
    # brute force: driving to the escape waypoint meets the person later than staying
    u = out.waypoint / out.radius
    later = _brute_first_contact(u, out.radius, movers, p.v_max, p.lookahead_s)
    stay = _brute_first_contact(u, 0.0, movers, p.v_max, p.lookahead_s)
    assert later > stay
    # the escape disc keeps the static rule: no static point within W's disc + clearance
    static = ~moving & np.isfinite(ranges)
    pts = np.stack([ranges[static] * np.cos(angles[static]),
                    ranges[static] * np.sin(angles[static])], axis=1)
    gap = np.hypot(pts[:, 0] - out.waypoint[0], pts[:, 1] - out.waypoint[1]) - out.radius
    assert gap.min() >= p.r_inflated - 1e-9


def _open_scan() -> ScanInput:
    n = 360
    return ScanInput(ranges=np.full(n, np.inf), angle_min=-math.pi,
                     angle_increment=2 * math.pi / n)


def _walker_scan(cx: float, cy: float, vx: float, vy: float, radius: float) -> ScanInput:
    """Open space but for one walker, a disc at (cx, cy) m walking at (vx, vy) m/s, its
    returns marked moving at that velocity (as the perception hands them on)."""
    n = 360
    angles = -math.pi + np.arange(n) * (2 * math.pi / n)
    b = cx * np.cos(angles) + cy * np.sin(angles)
    disc = b * b - (cx * cx + cy * cy - radius * radius)
    hit = (disc >= 0.0) & (b > 0.0)
    ranges = np.full(n, np.inf)
    ranges[hit] = b[hit] - np.sqrt(disc[hit])
    vel = np.zeros((n, 2))
    vel[hit] = (vx, vy)
    return ScanInput(ranges=ranges, angle_min=float(angles[0]),
                     angle_increment=2 * math.pi / n, velocities=vel, moving=hit.copy(),
                     bodies=hit.copy())


def _turn_s(waypoint: np.ndarray, p: NavigatorParams) -> float:
    """Time to turn in place to drive at ``waypoint`` (forward or backward) at w_max."""
    bearing = abs(math.atan2(waypoint[1], waypoint[0]))
    return min(bearing, math.pi - bearing) / p.w_max


def test_a_robot_steps_out_of_a_walkers_line_instead_of_driving_into_it():
    """A walker 1.2 m behind on the robot's right, walking at 0.7 m/s along a line that
    passes 0.4 m from it; the goal lies across that line. The paper's rule latches the goal
    and its drive meets the walker; with the look-ahead the robot steps away, to a waypoint
    within D that (turning first) no walker meets over the look-ahead, where standing
    still would be walked into (brute force throughout)."""
    p = NavigatorParams(dodge_step_m=0.5)
    scan = _walker_scan(-1.2, -0.4, 0.7, 0.0, 0.25)
    goal = np.array([2.0, -2.0])
    tracks = TrackSnapshot(np.array([1]), np.array([[-1.2, -0.4]]), np.array([[0.7, 0.0]]),
                           np.array([0.25]), np.array([True]), np.array([10]),
                           np.array([0.05]))
    movers = movers_in_scan_frame(tracks, np.zeros(3), 0.1)
    paper = Planner(p).plan(scan, goal, 0.0)
    assert paper.status == "latched"
    u = paper.waypoint / paper.radius
    assert _brute_first_contact(u, paper.radius, movers, p.v_max, p.lookahead_s,
                                delay=_turn_s(paper.waypoint, p)) < p.lookahead_s
    assert _brute_first_contact(u, 0.0, movers, p.v_max, p.lookahead_s) < p.lookahead_s
    out = Planner(p).plan(scan, goal, 0.0, movers)
    assert out.status == "dodge" and out.radius > 0.0
    assert out.waypoint[1] > 0.0  # away from the walker's line, not across it
    u = out.waypoint / out.radius
    assert math.isinf(_brute_first_contact(u, out.radius, movers, p.v_max, p.lookahead_s,
                                           delay=_turn_s(out.waypoint, p)))
    # within the feasible set: at most D along its ray (the beam nearest its bearing)
    ray = int(np.argmin(np.abs(np.angle(np.exp(1j * (out.directions - math.atan2(
        out.waypoint[1], out.waypoint[0])))))))
    assert out.radius <= float(out.D[ray]) + 1e-12


def test_without_the_dodge_step_the_walkers_line_is_left_to_the_paper_rule():
    """``dodge_step_m = 0`` (the default) turns the dodge off: the same scene latches."""
    p = NavigatorParams()
    assert p.dodge_step_m == 0.0
    scan = _walker_scan(-1.2, -0.4, 0.7, 0.0, 0.25)
    tracks = TrackSnapshot(np.array([1]), np.array([[-1.2, -0.4]]), np.array([[0.7, 0.0]]),
                           np.array([0.25]), np.array([True]), np.array([10]),
                           np.array([0.05]))
    movers = movers_in_scan_frame(tracks, np.zeros(3), 0.1)
    assert Planner(p).plan(scan, np.array([2.0, -2.0]), 0.0, movers).status == "latched"
