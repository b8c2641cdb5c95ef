"""Returns on the static map are static structure, whatever perception made of them; the
map's geometry bounds the waypoint where the scan misses it."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.navigator import Navigator
from agent.params import NavigatorParams
from agent.route.known import MAP_POINT_SPACING_M, make_map_points, make_on_map
from agent.route.params import RouteParams
from agent.scan import ScanInput


def _brute_distance(p, seg, circ):
    best = math.inf
    for x1, y1, x2, y2 in seg:
        for t in np.linspace(0.0, 1.0, 2001):
            best = min(best, math.hypot(p[0] - (x1 + t * (x2 - x1)), p[1] - (y1 + t * (y2 - y1))))
    for cx, cy, r in circ:
        best = min(best, abs(math.hypot(p[0] - cx, p[1] - cy) - r))
    return best


@settings(max_examples=40, deadline=None)
@given(px=st.floats(-3, 3), py=st.floats(-3, 3))
def test_on_map_matches_brute_force_distance(px, py):
    seg = [(-2.0, -1.0, 2.0, -1.0), (0.5, 0.0, 0.5, 2.0)]
    circ = [(-1.0, 1.0, 0.25)]
    on_map = make_on_map(RouteParams(segments=seg, circles=circ), tolerance_m=0.05)
    d = _brute_distance((px, py), seg, circ)
    if abs(d - 0.05) > 2e-3:  # the brute force samples segments every 2 mm
        assert bool(on_map(np.array([[px, py]]))[0]) == (d <= 0.05)


def test_no_map_no_mask():
    assert make_on_map(RouteParams()) is None
    assert make_on_map(RouteParams(enabled=False, circles=[(0.0, 0.0, 0.2)])) is None


def test_a_pillar_on_the_map_is_not_a_body_and_does_not_trigger_the_right_of_way():
    """A pillar 0.5 m ahead, tracked as a standing body: with the map its returns are
    static, so the planner does not aim right of it (the greedy rule goes round it)."""
    n = 360
    angles = -math.pi + np.arange(n) * (2 * math.pi / n)
    cx, r = 0.5, 0.2
    ranges = np.full(n, np.inf)
    hit = np.abs(np.sin(angles)) * cx <= r
    ahead = hit & (np.cos(angles) > 0)
    ranges[ahead] = cx * np.cos(angles[ahead]) - np.sqrt(r ** 2 - (cx * np.sin(angles[ahead])) ** 2)
    bodies = np.isfinite(ranges)
    scan = ScanInput(ranges=ranges, angle_min=-math.pi, angle_increment=2 * math.pi / n,
                     velocities=np.zeros((n, 2)), moving=np.zeros(n, dtype=bool),
                     unconfirmed=np.zeros(n, dtype=bool), bodies=bodies)
    goal = np.array([2.0, 0.0])
    plain = Navigator(NavigatorParams(route={"enabled": False}))
    mapped = Navigator(NavigatorParams(route={"circles": [(cx, 0.0, r)], "advance_m": 0.5}))
    for nav in (plain, mapped):
        nav.set_goal(goal)
    res_plain = plain.on_scan(scan, np.zeros(3), 0.0)
    res_mapped = mapped.on_scan(scan, np.zeros(3), 0.0)
    # the right-of-way aim (45 deg right) only without the map
    assert res_plain.waypoint[1] < 0.0
    assert mapped._known_static(scan, np.zeros(3)).bodies.sum() == 0
    assert res_mapped.status in ("ok", "latched", "stalled")


# -- the map as obstacles: a wall the LiDAR misses still bounds the waypoint ----------------

def _segment_distance(p: np.ndarray, seg: tuple) -> float:
    """Exact distance (m) from p (2,) to a segment [x1, y1, x2, y2]."""
    a, b = np.array(seg[:2]), np.array(seg[2:])
    d = b - a
    t = min(max(float(np.dot(p - a, d) / np.dot(d, d)), 0.0), 1.0)
    return float(np.hypot(*(p - a - t * d)))


def test_map_points_are_the_geometry_within_reach_in_the_robot_frame():
    seg = [(1.0, -1.0, 1.0, 1.0)]
    circ = [(-2.0, 0.0, 0.3)]
    points = make_map_points(RouteParams(segments=seg, circles=circ))
    pose = np.array([0.5, 0.2, math.pi / 2])
    near = points(pose, 1.5)  # the wall is within reach, the circle is not
    world = pose[:2] + near @ np.array([[0.0, 1.0], [-1.0, 0.0]])  # back to world
    assert near.shape[0] > 100
    assert np.allclose(world[:, 0], 1.0)
    assert np.all(np.hypot(*(world - pose[:2]).T) <= 1.5 + 1e-12)
    gaps = np.diff(np.sort(world[:, 1]))
    assert gaps.max() <= MAP_POINT_SPACING_M + 1e-12
    # the robot frame: the wall 0.5 m east of a robot facing north is on its right (y < 0)
    assert np.allclose(near[:, 1], -0.5)
    assert make_map_points(RouteParams()) is None
    assert make_map_points(RouteParams(segments=seg, map_obstacles=False)) is None


#: a wall across the room with a 1 m door (y in [-0.5, 0.5]), as in the doorway scene
DOOR = [(0.0, -3.0, 0.0, -0.5), (0.0, 0.5, 0.0, 3.0)]


def test_a_door_jamb_seen_edge_on_bounds_the_disc_with_the_map():
    """A robot in the door plane sees the zero-thickness walls edge-on: no beam returns from
    them, and without the map its waypoint disc crosses the wall; with the map it keeps
    the clearance (exact segment distance, less the half-millimetre the sampling allows)."""
    n = 360
    scan = ScanInput(ranges=np.full(n, np.inf), angle_min=-math.pi,
                     angle_increment=2 * math.pi / n)
    pose = np.array([0.0, 0.0, 0.0])
    goal = np.array([-0.6, 2.0])  # behind the northern wall, on its west side
    plain = Navigator(NavigatorParams(route={"enabled": False}))
    mapped = Navigator(NavigatorParams(route={"segments": DOOR}))
    clearances = {}
    for name, nav in (("plain", plain), ("mapped", mapped)):
        nav.set_goal(goal)
        res = nav.on_scan(scan, pose, 0.0)
        assert res is not None and res.radius > 0.0
        w = nav.waypoint_world
        clearances[name] = min(_segment_distance(w, s) for s in DOOR) - res.radius
    r = NavigatorParams().clearance_radius
    assert clearances["plain"] < r - 0.05, clearances  # the disc crosses the jamb
    assert clearances["mapped"] >= r - 5e-4, clearances


@settings(max_examples=60, deadline=None)
@given(x=st.floats(-1.5, 1.5), y=st.floats(-1.5, 1.5), yaw=st.floats(-math.pi, math.pi),
       gx=st.floats(-3.0, 3.0), gy=st.floats(-3.0, 3.0),
       wall=st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(-2, 2), st.floats(-2, 2)))
def test_with_the_map_no_waypoint_disc_reaches_a_mapped_wall(x, y, yaw, gx, gy, wall):
    """Blind scan (no return at all), random wall and pose: the adopted disc (W, R0) keeps
    the clearance radius from the wall's exact geometry, whenever the robot plans at all."""
    if math.hypot(wall[2] - wall[0], wall[3] - wall[1]) < 0.1:
        return
    pose = np.array([x, y, yaw])
    p = NavigatorParams(route={"segments": [wall], "map_obstacles": True})
    if _segment_distance(pose[:2], wall) <= p.clearance_radius + 0.01:
        return  # the robot itself is too close: the planner holds or backs off
    nav = Navigator(p)
    nav.set_goal(np.array([gx, gy]))
    n = 180
    scan = ScanInput(ranges=np.full(n, np.inf), angle_min=-math.pi,
                     angle_increment=2 * math.pi / n)
    res = nav.on_scan(scan, pose, 0.0)
    if res is None or res.status == "holding":
        return
    w = nav.waypoint_world
    assert _segment_distance(w, wall) - res.radius >= p.clearance_radius - 5e-4
