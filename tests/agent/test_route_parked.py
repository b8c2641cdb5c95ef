"""Bodies parked on the map route: cells against the scan's own returns, the route's
choice before and after ``observe_parked_s``, and a body that leaves or walks on."""

from __future__ import annotations

import math

import numpy as np
from agent_test_helpers import ray_cast
from test_route import ROOM
from test_route_lanes import WALL

from agent.params import NavigatorParams
from agent.route.grid import OccupancyGrid
from agent.route.observed import make_observed_route
from agent.route.params import RouteParams
from agent.route.parked import ParkedLayer, make_parked_layer
from agent.route.plan import Route, make_route
from agent.scan import ScanInput

_BEAMS = 360
_ANGLES = -np.pi + 2 * np.pi / _BEAMS * np.arange(_BEAMS)
_POSE = np.array([-2.0, 0.0, 0.0])
_GOAL = np.array([2.5, 0.0])
_BODY = (0.0, 0.0, 0.3)  # a robot-sized body on the straight line to the goal
_PERIOD = 0.2


def _layer() -> tuple[Route, ParkedLayer]:
    p = NavigatorParams(route=RouteParams(segments=ROOM, observe_replan_period_s=_PERIOD))
    route = make_route(p.route, p.r_inflated)
    assert route is not None
    layer = make_parked_layer(p.route, route, p.r_inflated, p.range_min, p.range_max)
    assert layer is not None
    route.set_goal(_GOAL)
    return route, layer


def _scan(body: bool, moving: bool = False) -> tuple[ScanInput, np.ndarray]:
    circles = [_BODY] if body else []
    ranges = ray_cast(_POSE[:2], _POSE[2], _ANGLES, circles, ROOM, 8.0)
    walls = ray_cast(_POSE[:2], _POSE[2], _ANGLES, [], ROOM, 8.0)
    on_body = np.abs(ranges - walls) > 1e-9
    vel = np.zeros((_BEAMS, 2))
    if moving:
        vel[on_body] = (0.0, 0.5)
    scan = ScanInput(ranges, float(_ANGLES[0]), 2 * np.pi / _BEAMS, velocities=vel,
                     moving=on_body & moving, bodies=on_body.copy())
    return scan, on_body


def _body_cells(route: Route, scan: ScanInput, on_body: np.ndarray) -> set[tuple[int, int]]:
    """Oracle: the cells holding the scan's returns on the body, straight from the ranges."""
    g = route.grid
    r = np.asarray(scan.ranges)[on_body]
    a = _ANGLES[on_body] + _POSE[2]
    return {(math.floor((_POSE[1] + ri * math.sin(ai) - g.origin[1]) / g.resolution),
             math.floor((_POSE[0] + ri * math.cos(ai) - g.origin[0]) / g.resolution))
            for ri, ai in zip(r, a, strict=True)}


def test_a_body_standing_for_the_parked_time_is_routed_round_until_it_leaves() -> None:
    route, layer = _layer()
    parked_s = RouteParams().observe_parked_s
    scan, on_body = _scan(body=True)
    cells = _body_cells(route, scan, on_body)
    stamp = 0.0
    while stamp < parked_s - 1e-9:
        layer.observe(scan, _POSE, stamp)
        assert not layer.parked.any(), stamp  # standing, not parked yet
        assert route.update(_POSE[:2]).is_goal  # the room is open: the goal itself
        stamp += _PERIOD
    layer.observe(scan, _POSE, stamp)
    parked = {tuple(c) for c in np.argwhere(layer.parked)}
    assert parked == cells  # exactly the cells of its returns
    target = route.update(_POSE[:2])
    assert not target.is_goal and abs(target.point[1]) > _BODY[2]  # round it
    # one scan that sees through its cells (a beam grazing its rim does that) and one that
    # sees it again: still parked, its time not restarted
    gone, _ = _scan(body=False)
    for s in (gone, scan):
        stamp += _PERIOD
        layer.observe(s, _POSE, stamp)
        assert {tuple(c) for c in np.argwhere(layer.parked)} == cells
    # it drives off: the second scan in a row that sees through its cells clears them
    for k in range(2):
        stamp += _PERIOD
        layer.observe(gone, _POSE, stamp)
        assert layer.parked.any() == (k == 0)
    assert route.update(_POSE[:2]).is_goal


def test_a_moving_body_is_never_parked() -> None:
    route, layer = _layer()
    scan, _ = _scan(body=True, moving=True)
    for k in range(60):  # 12 s
        layer.observe(scan, _POSE, k * _PERIOD)
    assert not layer.parked.any()
    assert route.update(_POSE[:2]).is_goal


def test_no_map_route_or_no_parked_time_means_no_layer() -> None:
    p = NavigatorParams()
    assert make_parked_layer(p.route, None, p.r_inflated, p.range_min, p.range_max) is None
    off = RouteParams(segments=ROOM, observe_parked_s=None)
    route = make_route(off, p.r_inflated)
    assert make_parked_layer(off, route, p.r_inflated, p.range_min, p.range_max) is None


def test_without_a_map_a_standing_body_stays_out_of_the_scans_grid() -> None:
    """The parked layer is the map route's: the scans' own grid leaves every body out, a
    body standing twice the parked time too (route.md, *Parked bodies*)."""
    p = NavigatorParams(route=RouteParams(observe_replan_period_s=_PERIOD))
    observed = make_observed_route(p.route, p.r_inflated, p.range_min, p.range_max)
    assert observed is not None
    observed.set_goal(_GOAL)
    scan, on_body = _scan(body=True)
    stamp = 0.0
    while stamp < 2.0 * RouteParams().observe_parked_s:
        observed.observe(scan, _POSE, stamp)
        stamp += _PERIOD
    grid = observed.observed
    assert grid is not None
    r = np.asarray(scan.ranges)[on_body]
    a = _ANGLES[on_body]
    cells = {(math.floor((_POSE[1] + ri * math.sin(ai) - grid.origin[1]) / grid.resolution),
              math.floor((_POSE[0] + ri * math.cos(ai) - grid.origin[0]) / grid.resolution))
             for ri, ai in zip(r, a, strict=True)}
    assert cells and not any(grid.occupied[c] for c in cells)
    assert observed.update(_POSE[:2]).is_goal


def test_a_robot_cut_off_by_bodies_in_the_door_is_led_to_the_door() -> None:
    """Bodies that stood in the only door long enough fill it on the route's grid, and a
    robot beside the wall on the other side has no route to its goal there. The goal itself
    lies across the wall from it (the greedy rule pins it there: a doorway robot stood so
    for 200 s in a sweep); over the map it is led to the door, to wait for it to clear."""
    p = NavigatorParams(route=RouteParams(segments=ROOM + WALL))
    route = make_route(p.route, p.r_inflated)
    assert route is not None
    goal = np.array([-2.5, 0.8])
    route.set_goal(goal)
    position = np.array([0.32, 0.73])
    base = route.grid
    x, y = base.centres(np.arange(base.occupied.size)).T
    in_door = ((np.abs(x) < 0.3) & (np.abs(y) < 0.5)).reshape(base.shape)
    assert not np.all(base.occupied[in_door])  # the map's door is open
    route.set_grid(OccupancyGrid(base.occupied | in_door, base.origin, base.resolution),
                   overlay=True)
    target = route.update(position)
    assert not target.is_goal
    # the straight line to the point crosses x = 0 in the door, if at all
    if target.point[0] < 0.0:
        t = position[0] / (position[0] - target.point[0])
        assert abs(position[1] + t * (target.point[1] - position[1])) < 0.5
    assert math.isfinite(target.to_go_m)
    # the bodies leave: the route over the grid without them is the map's own
    route.set_grid(OccupancyGrid(base.occupied, base.origin, base.resolution), overlay=True)
    assert np.array_equal(route.update(position).point, target.point)
