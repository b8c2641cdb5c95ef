"""Lanes and step weights: the wrong-side test against brute force, the weighted field (lanes
and clearance) against a brute-force Dijkstra, the segment cost against dense sampling, and
robots keeping right through a door and along a wall."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_route import _MOVES, _brute_dijkstra

from agent.errors import InvalidParamsError
from agent.params import NavigatorParams
from agent.route.lanes import LaneField, LaneRule
from agent.route.params import RouteParams
from agent.route.plan import distance_field, make_route, route_cells
from agent.route.sight import weighted_sight
from agent.route.weights import ClearanceRule, StepWeights
from deploy.run.offline import run_offline
from schemas.scenario import scenario_from_mapping


@st.composite
def _grids(draw, max_side: int = 9) -> np.ndarray:
    ny = draw(st.integers(3, max_side))
    nx = draw(st.integers(3, max_side))
    cells = draw(st.lists(st.booleans(), min_size=ny * nx, max_size=ny * nx))
    occupied = np.array(cells, dtype=bool).reshape(ny, nx)
    occupied[0, 0] = True  # at least one obstacle, at least one free cell
    occupied[-1, -1] = False
    return occupied


def _brute_wrong(occupied: np.ndarray, i: int, j: int, dx: float, dy: float,
                 offset: float, reach: float) -> bool | None:
    """The wrong-side rule by enumeration (grid units); None when the nearest occupied
    cell of the shifted point is a tie between the two sides (either answer is right)."""
    ny, nx = occupied.shape
    occ = np.argwhere(occupied).astype(float)  # (K, 2) rows (i, j)
    if occupied[i, j] or float(np.min(np.hypot(occ[:, 0] - i, occ[:, 1] - j))) > reach:
        return False
    u, v = j + 0.5 - offset * dy, i + 0.5 + offset * dx
    if min(abs(u - round(u)), abs(v - round(v))) < 1e-6:
        return None  # on a grid line: which cell holds it is down to rounding
    si, sj = min(max(math.floor(v), 0), ny - 1), min(max(math.floor(u), 0), nx - 1)
    if occupied[si, sj]:
        return True
    d = np.hypot(occ[:, 0] - si, occ[:, 1] - sj)
    nearest = occ[np.abs(d - d.min()) < 1e-9]
    sides = {bool(dx * (ni + 0.5 - v) - dy * (nj + 0.5 - u) > 0.0) for ni, nj in nearest}
    return sides.pop() if len(sides) == 1 else None


@settings(max_examples=120, deadline=None)
@given(occupied=_grids(), offset=st.floats(0.3, 2.5), reach=st.floats(0.5, 4.0))
def test_wrong_side_matches_brute_force(occupied, offset, reach) -> None:
    res = 0.05
    field = LaneField(occupied, res, LaneRule(2.0, offset * res, reach * res))
    for i, j in np.ndindex(occupied.shape):
        for di, dj in _MOVES:
            n = math.hypot(di, dj)
            got = field.wrong_side(np.array([i]), np.array([j]), np.array([dj / n]),
                                   np.array([di / n]))[0]
            want = _brute_wrong(occupied, i, j, dj / n, di / n, offset, reach)
            if want is not None:
                assert got == want, (i, j, di, dj)


def _brute_clearance(occupied: np.ndarray, i: int, j: int, res: float,
                     rule: ClearanceRule) -> float:
    """The clearance term of cell (i, j) by enumeration: its centre's distance to the
    nearest occupied cell's centre, less one cell, against the rule's distance."""
    occ = np.argwhere(occupied).astype(float)
    beyond = (float(np.min(np.hypot(occ[:, 0] - i, occ[:, 1] - j))) - 1.0) * res
    return rule.cost * min(max(1.0 - beyond / rule.distance_m, 0.0), 1.0)


def _step_factor(field: LaneField, cost: float, occupied: np.ndarray, res: float,
                 clearance: ClearanceRule):
    """The cost per metre of a step (di, dj) from cell a, for test_route's oracle: the
    lanes' wrong side (tested against enumeration above) plus the clearance term."""
    def factor(a: tuple[int, int], di: int, dj: int) -> float:
        n = math.hypot(di, dj)
        wrong = field.wrong_side(np.array([a[0]]), np.array([a[1]]), np.array([dj / n]),
                                 np.array([di / n]))[0]
        return 1.0 + cost * wrong + _brute_clearance(occupied, a[0], a[1], res, clearance)
    return factor


@settings(max_examples=100, deadline=None)
@given(occupied=_grids(), cost=st.floats(0.0, 5.0), clear=st.floats(0.0, 5.0),
       clear_m=st.floats(0.02, 0.3), data=st.data())
def test_weighted_field_and_route_match_brute_force_dijkstra(occupied, cost, clear, clear_m,
                                                             data) -> None:
    res = 0.05
    free = ~occupied
    lanes, clearance = LaneRule(cost, 0.08, 0.3), ClearanceRule(clear, clear_m)
    field = LaneField(occupied, res, lanes)
    weights = StepWeights(occupied, res, lanes, clearance)
    cells = np.argwhere(free)
    src = tuple(cells[data.draw(st.integers(0, len(cells) - 1))])
    nx = free.shape[1]
    dist, pred = distance_field(weights.graph(free), src[0] * nx + src[1], True)
    factor = _step_factor(field, cost, occupied, res, clearance)
    want = _brute_dijkstra(free, src, res, factor)
    got = dist.reshape(free.shape)
    assert np.array_equal(np.isinf(got), np.isinf(want))
    np.testing.assert_allclose(got[np.isfinite(want)], want[np.isfinite(want)], atol=1e-12)
    start = tuple(cells[data.draw(st.integers(0, len(cells) - 1))])
    if not np.isfinite(want[start]):
        return
    # following the tree from start costs exactly its cost to go: the route is cheapest
    path = np.column_stack(np.divmod(route_cells(pred, start[0] * nx + start[1]), nx))
    total = 0.0
    for a, b in itertools.pairwise(path):
        di, dj = int(b[0] - a[0]), int(b[1] - a[1])
        total += res * math.hypot(di, dj) * factor((int(a[0]), int(a[1])), di, dj)
    assert total == pytest.approx(want[start], abs=1e-9)


@settings(max_examples=150, deadline=None)
@given(occupied=_grids(max_side=12), data=st.data())
def test_segment_cost_matches_dense_sampling(occupied, data) -> None:
    res, cost, clearance = 0.1, 3.0, ClearanceRule(2.0, 0.25)
    ny, nx = occupied.shape
    field = LaneField(occupied, res, LaneRule(cost, 0.15, 0.35))
    weights = StepWeights(occupied, res, LaneRule(cost, 0.15, 0.35), clearance)
    extra = np.array([[0.0 if occupied[i, j] else _brute_clearance(occupied, i, j, res,
                                                                     clearance)
                       for j in range(nx)] for i in range(ny)])
    coord = st.tuples(st.floats(0.0, nx, exclude_max=True), st.floats(0.0, ny, exclude_max=True))
    a = np.array(data.draw(coord))
    targets = np.array(data.draw(st.lists(coord, min_size=1, max_size=5)))
    _, got = weighted_sight(occupied, weights, a, targets)
    t = (np.arange(40_000) + 0.5) / 40_000
    for b, c in zip(targets, got, strict=True):
        span = b - a
        length = float(np.hypot(*span)) * res
        if length < 1e-9:
            assert c == pytest.approx(0.0, abs=1e-9)
            continue
        d = span / np.hypot(*span)
        pts = a + t[:, None] * span
        i = np.clip(np.floor(pts[:, 1]).astype(int), 0, ny - 1)
        j = np.clip(np.floor(pts[:, 0]).astype(int), 0, nx - 1)
        wrong = field.wrong_side(i, j, np.full(i.shape, d[0]), np.full(i.shape, d[1]))
        want = length * float(np.mean(1.0 + cost * wrong + extra[i, j]))
        # a sample's cell is wrong only within a few samples of a grid line
        top = cost + clearance.cost
        assert c == pytest.approx(want, abs=length * top * 8 * (nx + ny) / t.size + 1e-9)


def test_lane_rule_checks_its_values_and_params_derive_the_offset() -> None:
    for bad in ((-1.0, 0.1, 0.5), (1.0, 0.0, 0.5), (1.0, 0.1, math.nan)):
        with pytest.raises(InvalidParamsError):
            LaneRule(*bad)
    p = NavigatorParams()
    assert RouteParams().lane_rule(p.r_inflated) is None  # off by default
    assert RouteParams(lane_cost=2.0).lane_rule(p.r_inflated) == LaneRule(2.0, p.r_inflated, 0.6)
    assert RouteParams(lane_cost=1.0, lane_offset_m=0.2).lane_rule(p.r_inflated).offset_m == 0.2


# -- a door in a wall across the room ----------------------------------------------------

ROOM = [(-4.0, -3.0, 4.0, -3.0), (4.0, -3.0, 4.0, 3.0), (4.0, 3.0, -4.0, 3.0),
        (-4.0, 3.0, -4.0, -3.0)]
WALL = [(0.0, -3.0, 0.0, -0.5), (0.0, 0.5, 0.0, 3.0)]  # a 1 m door at y in [-0.5, 0.5]


def _door_crossing(route_params: RouteParams, start: tuple[float, float],
                   goal: tuple[float, float]) -> float:
    """y (m) at which a robot that drives straight to each route point in turn (what the
    planner is handed) crosses x = 0 on its way from start to goal."""
    p = NavigatorParams(route=route_params)
    route = make_route(p.route, p.r_inflated)
    assert route is not None
    route.set_goal(np.array(goal))
    pos = np.array(start, dtype=float)
    for _ in range(100):
        point = route.update(pos).point
        if np.sign(point[0]) != np.sign(pos[0]):
            return float(pos[1] + (point[1] - pos[1]) * (0.0 - pos[0]) / (point[0] - pos[0]))
        pos = np.array(point, dtype=float)
    raise AssertionError(f"never through the door: stuck at {pos}")


@pytest.mark.parametrize("start_y", [-0.8, 0.0, 0.8])
def test_routes_through_a_door_keep_right(start_y: float) -> None:
    lanes = RouteParams(segments=ROOM + WALL, lane_cost=2.0, clearance_cost=0.0)
    offset = NavigatorParams().r_inflated
    east = _door_crossing(lanes, (-2.5, start_y), (2.5, -start_y))
    west = _door_crossing(lanes, (2.5, start_y), (-2.5, -start_y))
    # heading east the right is south; each keeps offset_m clear of the door's middle
    assert east <= -offset + 0.05 and west >= offset - 0.05
    shortest = RouteParams(segments=ROOM + WALL, lane_cost=0.0, clearance_cost=0.0)
    if start_y != 0.0:  # without lanes the two routes along one side share its door post
        assert _door_crossing(shortest, (-2.5, start_y), (2.5, start_y)) == pytest.approx(
            _door_crossing(shortest, (2.5, start_y), (-2.5, start_y)), abs=0.051)


def test_a_wall_is_kept_on_the_right() -> None:
    """A wall along y = 0, robots 0.45 m north of it: going east (wall on the right) the
    route stays close; going west it keeps reach_m (0.6 m, beyond the inflation) away."""
    wall = RouteParams(segments=[*ROOM, (-2.0, 0.0, 2.0, 0.0)], lane_cost=2.0,
                       clearance_cost=0.0)
    east = _door_crossing(wall, (-1.5, 0.45), (1.5, 0.45))
    west = _door_crossing(wall, (1.5, 0.45), (-1.5, 0.45))
    inflation = NavigatorParams().r_inflated + RouteParams().extra_clearance_m
    assert east < 0.5
    assert west > inflation + 0.6 - 0.05


def _door_scenario(lane_cost: float) -> dict:
    return {
        "name": "door_alone", "duration_s": 60.0, "lockstep": True,
        "world": {"bounds": [-4.0, -3.0, 4.0, 3.0], "walls": True, "obstacles": [
            {"kind": "segment", "x1": x1, "y1": y1, "x2": x2, "y2": y2}
            for x1, y1, x2, y2 in WALL]},
        "agent": {"route": {"lane_cost": lane_cost, "clearance_cost": 0.0}},
        "robots": [{"id": "e", "start": [2.5, -0.8, math.pi], "goal": [-2.5, -0.8]}],
    }


@pytest.mark.parametrize("lane_cost", [2.0, 0.0])
def test_a_robot_alone_keeps_right_through_the_door(lane_cost: float) -> None:
    """Closed loop (sim world, scans, perception, planner): going west along the south
    side, the shortest way passes south of the door's middle; the lane is the north half,
    offset_m (0.15 m) clear of the middle."""
    scenario = scenario_from_mapping(_door_scenario(lane_cost), source="door_alone")
    result = run_offline(scenario, keep_trajectory=True)
    assert result.metrics["robots"]["e"]["time_to_goal_s"] is not None
    ys = [float(y) for _, _, x, y, _ in result.trajectory  # rows of strings, as the csv
          if abs(float(x)) < 0.05]
    assert ys
    if lane_cost > 0.0:
        assert min(ys) > 0.1, ys
    else:
        assert max(ys) < -0.02, ys
