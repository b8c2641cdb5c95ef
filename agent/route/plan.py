"""The route: a distance-to-goal field over the free grid, and the farthest visible point.

Pure functions take arrays (shapes and units in their docstrings); :class:`Route` keeps
one robot's state (the field of its goal, the route goal it holds). The field is
computed once per goal with ``scipy.sparse.csgraph.dijkstra`` over the 8-connected free
cells (a diagonal step needs both side cells free, so no path cuts an obstacle corner);
each scan follows the shortest-path tree from the robot's cell to the goal and hands the
planner the farthest route cell in line of sight (exact grid traversal over the inflated
grid), or the real goal itself once the end of the route is in sight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra

from agent.errors import InvalidGoalError
from agent.route.grid import OccupancyGrid, build_grid
from agent.route.lanes import LaneRule
from agent.route.params import RouteParams
from agent.route.sight import line_of_sight, nearest_cell, weighted_sight
from agent.route.weights import ClearanceRule, StepWeights

__all__ = [
    "Route",
    "RouteTarget",
    "distance_field",
    "free_graph",
    "make_route",
    "route_cells",
]

#: route points tested for line of sight per batch, farthest first
_LOS_BATCH = 64
#: with weights, a route point fewer cells on than this is no route point (see _choose)
_WEIGHTED_MIN_CELLS = 2


def free_graph(free: np.ndarray, resolution: float) -> csr_matrix:
    """Sparse (N, N) graph of an (ny, nx) bool grid, N = ny nx (row-major flat index):
    edges (m) between 4-neighbours and between diagonal neighbours whose two common side
    cells are free, every end free. Upper triangle only: use it undirected."""
    ny, nx = free.shape
    idx = np.arange(ny * nx).reshape(ny, nx)
    rows, cols, weights = [], [], []

    def add(a: np.ndarray, b: np.ndarray, ok: np.ndarray, w: float) -> None:
        rows.append(a[ok])
        cols.append(b[ok])
        weights.append(np.full(int(np.count_nonzero(ok)), w))

    add(idx[:, :-1], idx[:, 1:], free[:, :-1] & free[:, 1:], resolution)
    add(idx[:-1, :], idx[1:, :], free[:-1, :] & free[1:, :], resolution)
    side = free[:-1, :-1] & free[1:, 1:] & free[:-1, 1:] & free[1:, :-1]
    diag = resolution * math.sqrt(2.0)
    add(idx[:-1, :-1], idx[1:, 1:], side, diag)
    add(idx[:-1, 1:], idx[1:, :-1], side, diag)
    return csr_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
                      shape=(ny * nx, ny * nx))


def distance_field(graph: csr_matrix, source: int,
                   directed: bool = False) -> tuple[np.ndarray, np.ndarray]:
    """Shortest path length (m) from every node to ``source`` (N,) (+inf: unreachable) and
    the next node towards it (N,) (negative at the source and where unreachable).
    directed: ``graph`` holds each step from a to b as entry (b, a) (:meth:`StepWeights.graph`);
    else it is undirected (:func:`free_graph`)."""
    dist, pred = dijkstra(graph, directed=directed, indices=source, return_predecessors=True)
    return np.asarray(dist), np.asarray(pred)


def _centres_uv(flat: np.ndarray, nx: int) -> np.ndarray:
    """Grid coordinates ``[u, v]`` (K, 2) of the centres of cells (K,) (flat, row-major,
    ``nx`` columns)."""
    return np.column_stack((flat % nx, flat // nx)) + 0.5


def route_cells(pred: np.ndarray, start: int) -> np.ndarray:
    """Flat cells (L,) from ``start`` to the field's source along ``pred`` (N,)."""
    path = [start]
    node = int(pred[start])
    while node >= 0:
        path.append(node)
        node = int(pred[node])
    return np.asarray(path, dtype=np.int64)


@dataclass(frozen=True)
class RouteTarget:
    """What the planner aims at: ``point`` (2,) m world frame (the real goal array itself
    when ``is_goal``); ``changed``: it is another point than the previous target of this
    goal; ``to_go_m``: the route's length (m) left to the goal, the straight line to
    ``point`` and the route on from there (the measure of progress: it does not jump when
    the point is handed over)."""

    point: np.ndarray
    is_goal: bool
    changed: bool
    to_go_m: float


@dataclass(frozen=True)
class _Held:
    point: np.ndarray
    cost: float  # route length (m) from the point to the goal
    is_goal: bool


@dataclass
class _Field:
    """A grid's step graph and its distance field to the goal (``dist`` None: not computed
    for this grid and goal yet)."""

    grid: OccupancyGrid
    free: np.ndarray
    graph: csr_matrix
    dist: np.ndarray | None = None
    pred: np.ndarray | None = None
    routable: bool = False


class Route:
    """One robot's route over a grid: the field of the current goal and the held route
    goal. ``advance_m``: see :class:`agent.route.params.RouteParams`; lanes (keep right)
    and clearance (keep off the walls): the step costs of agent/route/weights.py (None or
    zero costs: the shortest path). A map's grid is fixed, and bodies parked on it are laid
    over it with :meth:`set_grid` (agent/route/parked.py); a grid drawn from the robot's own
    scans (agent/route/observed.py) is replaced with :meth:`set_grid`."""

    def __init__(self, grid: OccupancyGrid, advance_m: float,
                 lanes: LaneRule | None = None, clearance: ClearanceRule | None = None) -> None:
        self._advance = advance_m
        self._lane_rule = lanes if lanes is not None and lanes.cost > 0.0 else None
        self._clearance = clearance if clearance is not None and clearance.cost > 0.0 else None
        # how much dearer than the robot's route a held line may be (see _choose); none
        # with lanes, where it would let a held line cut into the other lane
        self._slack = advance_m if self._lane_rule is None else 0.0
        self._weights: StepWeights | None = None
        self._goal: np.ndarray | None = None
        self._held: _Held | None = None
        self.set_grid(grid)

    def set_grid(self, grid: OccupancyGrid, overlay: bool = False) -> None:
        """Route over ``grid`` from now on (same goal): the field is computed anew at the
        next :meth:`update`; the held route point stays held by the usual rule while it is
        reachable and in sight, else it is handed over. overlay: ``grid`` is the last grid
        set without it (the map) with bodies laid on it that may leave (robots parked on
        it; same shape): the step costs stay the map's, and a robot the bodies cut off from
        its goal is routed over the map (:meth:`update`)."""
        free = ~grid.occupied
        if self._lane_rule is None and self._clearance is None:
            graph = free_graph(free, grid.resolution)
        else:
            if self._weights is None or not overlay:
                self._weights = StepWeights(grid.occupied, grid.resolution, self._lane_rule,
                                            self._clearance)
            graph = self._weights.graph(free)
        self._field = _Field(grid, free, graph)
        if not overlay:
            self._map = self._field

    @property
    def grid(self) -> OccupancyGrid:
        return self._field.grid

    def set_goal(self, goal: np.ndarray) -> None:
        """New goal (2,) m world frame: its field is computed at the next :meth:`update`."""
        self._goal = goal
        for field in (self._field, self._map):
            field.dist = field.pred = None
        self._held = None

    def _computed(self, field: _Field, goal: np.ndarray) -> _Field:
        if field.dist is not None:
            return field
        cell = field.grid.cell_of(goal)
        source = None if cell is None else nearest_cell(field.free, cell)
        field.routable = source is not None
        if source is None:  # off the map, or a map without a free cell: no route
            field.dist = np.full(field.free.size, np.inf)
            field.pred = np.full(field.free.size, -1)
        else:
            field.dist, field.pred = distance_field(
                field.graph, source[0] * field.free.shape[1] + source[1],
                self._weights is not None)
        return field

    def update(self, position: np.ndarray) -> RouteTarget:
        """The planner's goal for a robot at position (2,) m world frame. Over a grid with
        bodies laid on the map, a robot they cut off from its goal (no cell with a route in
        sight of it over the map: a door full of robots that have stood in it for a while)
        is routed over the map itself, so that it is led to the door to wait, not handed its
        goal across the wall (deploy/docs/route.md, "Parked bodies")."""
        goal = self._goal
        if goal is None:
            raise InvalidGoalError("the route has no goal: call set_goal first")
        position = np.asarray(position, dtype=np.float64)
        field = self._computed(self._field, goal)
        chosen = self._choose(goal, position, field)
        if chosen is None:
            chosen = self._choose(goal, position, self._computed(self._map, goal))
        assert chosen is not None  # the map itself never cuts the robot off
        held = self._held
        # the same point chosen anew (near it, with nothing farther in sight) is no change
        changed = held is not None and (chosen.is_goal != held.is_goal
                                        or not np.array_equal(chosen.point, held.point))
        self._held = chosen
        to_go = math.dist(position, chosen.point) + chosen.cost
        return RouteTarget(chosen.point, chosen.is_goal, changed, to_go)

    def _recosted(self, held: _Held, field: _Field) -> _Held:
        """The held route point with its length to go on ``field`` (+inf: off the grid or
        cut off, so it is handed over)."""
        if held.is_goal or field.dist is None:
            return held
        cell = field.grid.cell_of(held.point)
        cost = math.inf if cell is None else float(field.dist[cell[0] * field.free.shape[1]
                                                              + cell[1]])
        return _Held(held.point, cost, False)

    def _choose(self, goal: np.ndarray, position: np.ndarray, field: _Field) -> _Held | None:
        """The route goal over ``field``; None: over bodies laid on the map, the robot is
        cut off from its goal."""
        held = None if self._held is None else self._recosted(self._held, field)
        at_goal = held if held is not None and held.is_goal else _Held(goal, 0.0, True)
        dist, pred = field.dist, field.pred
        if dist is None or pred is None or not field.routable:
            return at_goal
        nx = field.free.shape[1]
        reach = np.isfinite(dist).reshape(field.free.shape)
        cell = field.grid.cell_of(position)
        if cell is None:
            return at_goal  # off the map: the map says nothing about the way
        origin = field.grid.to_cells(position)[0]
        if not reach[cell]:
            # in the inflation (next to a wall) or cut off: start from the nearest cell
            # that has a route, unless it lies across the map's walls from an overlay
            start_cell = nearest_cell(reach, cell)
            if field is not self._map and (start_cell is None
                                           or not self._jump_in_sight(position, start_cell)):
                return None
            if start_cell is None:
                return at_goal
            cell = start_cell
            origin = np.array([cell[1] + 0.5, cell[0] + 0.5])
        path = route_cells(pred, cell[0] * nx + cell[1])
        k = self._farthest_visible(field, origin, path, dist, self._weights is not None)
        if self._weights is not None and k < _WEIGHTED_MIN_CELLS:
            # no line is as cheap as the route beyond the next cell (a robot pushed into
            # the other lane, or against a wall): a point that close would stop the
            # planner, so the plain line of sight decides until the robot is back
            k = self._farthest_visible(field, origin, path, dist, False)
        if k == path.shape[0] - 1:
            return at_goal
        candidate = _Held(field.grid.centres(path[k : k + 1])[0], float(dist[path[k]]), False)
        if held is None or held.is_goal:
            return candidate
        # hold the route goal while it is in sight, until the robot is near it or a
        # point ``advance`` shorter to go is in sight (see RouteParams.advance_m). In sight
        # with step weights: no dearer by the straight line than the robot's own route,
        # and by up to ``advance`` more once that route no longer passes through it (of two
        # ways round an obstacle, equally long, the robot's cell falls on one or the other
        # by a hair as it moves: the held one must not be lost with it)
        held_cell = field.grid.cell_of(held.point)
        held_flat = None if held_cell is None else held_cell[0] * nx + held_cell[1]
        off_route = held_flat is None or held_flat not in path
        slack = self._slack if off_route else 0.0
        start_cost = float(dist[path[0]])
        if not (candidate.cost >= held.cost - self._advance
                and self._in_sight(field, origin, start_cost, field.grid.to_cells(held.point),
                                   np.array([held.cost - slack]))[0]):
            return candidate
        if math.dist(position, held.point) > self._advance:
            return held
        if held_flat is None:  # off the grid: no way of its own to go on along
            return candidate
        return self._hand_over(field, origin, position, held, held_flat, candidate,
                               start_cost)

    def _hand_over(self, field: _Field, origin: np.ndarray, position: np.ndarray,
                   held: _Held, held_flat: int, candidate: _Held, start_cost: float) -> _Held:
        """The point after the held one, the robot near it: the farthest in sight on the
        held point's own route, unless the robot's own route (``candidate``) is shorter to
        go by more than ``advance`` (else the point flipped between two ways round parked
        robots every few seconds: random16 seed 2; deploy/docs/route.md, "Holding it").
        With nothing beyond the held point in sight it stays held on the same terms: else
        a robot standing between two ways round parked bodies, its own cell's route
        running the other way, was handed that way's point at every scan it stood by the
        held one, and turned from one to the other for 200 s (random16 seed 20)."""
        dist, pred = field.dist, field.pred
        if dist is None or pred is None:  # _choose hands over only on a computed field
            return candidate
        branch = route_cells(pred, held_flat)
        centres = _centres_uv(branch, field.free.shape[1])
        seen = np.flatnonzero(self._in_sight(field, origin, start_cost, centres, dist[branch]))
        if seen.size and seen[-1] == branch.shape[0] - 1:
            return candidate  # the goal's cell in sight: as ever
        k = int(seen[-1]) if seen.size else 0
        if k == 0 and math.dist(position, held.point) <= field.grid.resolution:
            return candidate  # at the held point, and nothing beyond it in sight: as ever
        along = (held if k == 0 else
                 _Held(field.grid.centres(branch[k : k + 1])[0], float(dist[branch[k]]), False))
        own = math.dist(position, candidate.point) + candidate.cost
        if math.dist(position, along.point) + along.cost > own + self._advance:
            return candidate
        return along

    def _jump_in_sight(self, position: np.ndarray, cell: tuple[int, int]) -> bool:
        """Whether the centre of ``cell`` is in sight of position (2,) m over the map (from
        the nearest free map cell when position is in the map's inflation)."""
        grid = self._map.grid
        here = grid.cell_of(position)
        origin = grid.to_cells(position)[0]
        if here is not None and not self._map.free[here]:
            near = nearest_cell(self._map.free, here)
            if near is None:
                return False
            origin = np.array([near[1] + 0.5, near[0] + 0.5])
        target = np.array([[cell[1] + 0.5, cell[0] + 0.5]])
        return bool(line_of_sight(grid.occupied, origin, target)[0])

    def _in_sight(self, field: _Field, origin: np.ndarray, start_cost: float,
                  targets: np.ndarray, costs: np.ndarray, weighted: bool = True) -> np.ndarray:
        """(K,) bool: targets (K, 2) (grid coordinates) in sight of origin over ``field``'s
        grid; with step weights also no dearer on the straight line than along the route,
        whose cost to go is ``start_cost`` (m) from origin's cell and ``costs`` (K,) m from
        the targets (so that a line of sight never cuts through the other lane or past a
        post the route keeps off)."""
        occupied = field.grid.occupied
        if self._weights is None or not weighted:
            return line_of_sight(occupied, origin, targets)
        seen, straight = weighted_sight(occupied, self._weights, origin, targets)
        # a cell's width of slack: origin is anywhere in its cell, the route from its centre
        return seen & (straight <= start_cost - costs + field.grid.resolution)

    def _farthest_visible(self, field: _Field, origin: np.ndarray, path: np.ndarray,
                          dist: np.ndarray, weighted: bool) -> int:
        """Index into path (L,) of the farthest cell whose centre is in sight of origin over
        ``field``; dist (N,) m: its route's cost to go from every cell; weighted: a line of
        sight must be no dearer than the route too (:meth:`_in_sight`)."""
        centres = _centres_uv(path, field.free.shape[1])
        start_cost = float(dist[path[0]])
        for stop in range(path.shape[0], 0, -_LOS_BATCH):
            lo = max(0, stop - _LOS_BATCH)
            seen = np.flatnonzero(self._in_sight(field, origin, start_cost, centres[lo:stop],
                                                 dist[path[lo:stop]], weighted))
            if seen.size:
                return lo + int(seen[-1])
        return 0  # the start cell: origin lies in it, so it is always in sight


def make_route(params: RouteParams, r_inflated: float) -> Route | None:
    """The route of ``params`` for a robot kept ``r_inflated`` m from obstacles by its
    planner, or None (disabled or no map). Raises InvalidParamsError on a bad map file."""
    if not params.enabled or not params.has_map:
        return None
    grid = build_grid(np.asarray(params.segments, dtype=np.float64).reshape(-1, 4),
                      np.asarray(params.circles, dtype=np.float64).reshape(-1, 3),
                      params.map_file, params.resolution_m, params.margin_m,
                      r_inflated + params.extra_clearance_m, params.allow_unknown)
    return None if grid is None else Route(grid, params.advance_m,
                                           params.lane_rule(r_inflated),
                                           params.clearance_rule())
