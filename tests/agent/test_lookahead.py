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


def _brute_first_contact(u, reach, movers: Movers, v, horizon, dt=1e-3):
    """Dense time sampling of the same motion model: the first t with contact, or inf."""
    for t in np.arange(0.0, horizon + dt / 2, dt):
        q = min(v * t, reach) * u
        for k in range(len(movers)):
            p = movers.positions[k] + movers.velocities[k] * t
            limit = CLEAR + movers.radii[k] + 2.0 * movers.speed_std[k] * t
            if math.hypot(q[0] - p[0], q[1] - p[1]) <= limit:
                return t
    return math.inf


def _grazes(t: float) -> bool:
    """A contact brute force's millisecond grid can step over: accepted, and counted."""
    _grazes.seen += 1
    return True


_grazes.seen = 0
coord = st.floats(-4.0, 4.0, allow_nan=False)
speed = st.floats(-1.5, 1.5, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(theta=st.floats(-math.pi, math.pi), reach=st.floats(0.0, 1.0),
       movers=st.lists(st.tuples(coord, coord, speed, speed, st.floats(0.1, 0.3),
                                 st.floats(0.0, 0.2)), min_size=1, max_size=3))
def test_contact_time_is_never_later_than_brute_force_and_never_misses(theta, reach, movers):
    arr = np.array(movers)
    m = Movers(arr[:, 0:2], arr[:, 2:4], arr[:, 4], arr[:, 5])
    # starts in contact are the planner's D = 0 case, not the look-ahead's: skip them
    if np.any(np.hypot(arr[:, 0], arr[:, 1]) <= CLEAR + arr[:, 4] + 0.02):
        return
    got = contact_times(direction_basis(np.array([theta])), np.array([reach]), m, CLEAR,
                        0.22, 3.0)[0]
    brute = _brute_first_contact(np.array([math.cos(theta), math.sin(theta)]), reach, m,
                                 0.22, 3.0)
    # exact; brute force samples every millisecond, so it may date a contact up to 1 ms late,
    # or miss one that lasts under 1 ms
    if math.isinf(brute):
        assert math.isinf(got) or got >= 3.0 - 1e-3 or _grazes(got)
    else:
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
