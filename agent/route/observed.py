"""Without a map: route over what the robot's own scans have shown to be static.

Nav2's obstacle layer, in a bounded window. Every scan (in the scan frame, with the pose at
its stamp) marks the cells that hold a return of static structure and clears the cells its
beams pass through before their returns; evidence per cell decides which cells are walls
(see :class:`ObservedGrid`). At most every ``observe_replan_period_s`` the walls are
inflated by the map route's clearance (:func:`agent.route.grid.inflate_cells`) and, when the
inflated grid changed, handed to the one route implementation (:class:`Route`,
``set_grid``). Unknown and seen-free cells are both free: an open room routes straight to
the goal, so the planner gets the real goal as without a route.

A return is static structure when it is finite, within ``[range_min, range_max]`` and not
flagged by perception as moving, unconfirmed or on a tracked body (a person or robot
standing still is a body, not a wall). Without perception's flags every return is static:
a body that leaves is cleared once enough scans have seen through where it stood.

Bodies that stand still are put on the map's route instead (agent/route/parked.py); this
grid leaves them out.
"""

from __future__ import annotations

import math

import numpy as np

from agent.errors import InvalidGoalError, InvalidScanError
from agent.route.grid import OccupancyGrid, inflate_cells
from agent.route.params import RouteParams
from agent.route.plan import Route, RouteTarget
from agent.scan import ScanInput, beam_labels

__all__ = ["ObservedGrid", "ObservedRoute", "beam_cells", "beam_ends", "make_observed_route",
           "static_returns", "window_origin"]

#: beams traced at once: bounds the (beams, crossings) arrays of one batch
_BEAM_BATCH = 512


def _entered_cells(a: np.ndarray, b: np.ndarray, axis: int,
                   shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    """The cells that segments from a (2,) to b (K, 2) (grid coordinates) enter by crossing
    a grid line across ``axis`` (0: the lines u = k, 1: v = k): flat indices (K, M) into
    ``shape`` and valid (K, M) bool (False: padding, or the cell lies outside)."""
    other = 1 - axis
    fa = math.floor(a[axis])
    fb = np.floor(b[:, axis])
    count = np.abs(fb - fa).astype(np.int64)
    steps = np.arange(1, int(count.max(initial=0)) + 1)[None, :]
    forward = (b[:, axis] >= a[axis])[:, None]
    lines = np.where(forward, fa + steps, fa + 1 - steps)
    valid = steps <= count[:, None]
    with np.errstate(divide="ignore", invalid="ignore"):  # no crossing: masked by valid
        t = (lines - a[axis]) / (b[:, axis] - a[axis])[:, None]
    x = a[other] + t * (b[:, other] - a[other])[:, None]
    # through a grid vertex the segment goes on into the diagonal cell: when it falls,
    # into the lower one (x is the row or column it crosses at)
    falling = (b[:, other] < a[other])[:, None]
    across = np.where(falling, np.ceil(x) - 1.0, np.floor(x))
    along = np.where(forward, lines, lines - 1.0)
    ny, nx = shape
    u, v = (along, across) if axis == 0 else (across, along)
    valid &= (u >= 0) & (u < nx) & (v >= 0) & (v < ny)
    flat = np.where(valid, v * nx + u, 0.0).astype(np.int64)
    return flat, valid


def beam_cells(shape: tuple[int, int], origin: np.ndarray, ends: np.ndarray,
               marks: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(hit, through), (ny, nx) bool each, of beams from origin (2,) to ends (B, 2), both in
    continuous grid coordinates ``[u, v]`` (cell (i, j) is [j, j+1) x [i, i+1)).

    hit: cells holding the end of a beam with ``marks`` (B,) True. through: cells a beam
    passes through (a piece of positive length inside the cell) other than the cell of its
    end, less the hit cells (a wall seen in this scan stays a wall: Nav2 too marks after it
    clears). Cells outside the grid are dropped. A segment enters every cell after its
    first by crossing a grid line, so these are its first cell and the cell after every
    crossing: exact, and no sorting of crossings."""
    ny, nx = shape
    a = np.asarray(origin, dtype=np.float64)
    ends = np.asarray(ends, dtype=np.float64).reshape(-1, 2)
    end_u = np.floor(ends[:, 0])
    end_v = np.floor(ends[:, 1])
    inside = (end_u >= 0) & (end_u < nx) & (end_v >= 0) & (end_v < ny)
    end_flat = np.where(inside, end_v * nx + end_u, -1.0).astype(np.int64)
    hit = np.zeros(ny * nx, dtype=bool)
    through = np.zeros(ny * nx, dtype=bool)
    hit[end_flat[marks & inside]] = True
    start_u, start_v = math.floor(a[0]), math.floor(a[1])
    if 0 <= start_u < nx and 0 <= start_v < ny:
        through[start_v * nx + start_u] = bool(np.any(end_flat != start_v * nx + start_u))
    for lo in range(0, ends.shape[0], _BEAM_BATCH):
        b = ends[lo:lo + _BEAM_BATCH]
        own_end = end_flat[lo:lo + _BEAM_BATCH, None]
        for axis in (0, 1):
            flat, valid = _entered_cells(a, b, axis, shape)
            through[flat[valid & (flat != own_end)]] = True
    through &= ~hit
    return hit.reshape(shape), through.reshape(shape)


def static_returns(scan: ScanInput
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """Ranges (B,) m, beam angles (B,) rad in the scan frame, static (B,) bool: not
    flagged moving (by default, a non-zero velocity, as the planner reads it), unconfirmed
    or on a body (:func:`agent.scan.beam_labels`), and standing (B,) bool: on a body, not
    moving and confirmed. None for a malformed scan (the planner rejects it right after)."""
    try:
        ranges = np.asarray(scan.ranges, dtype=np.float64)
        if ranges.ndim != 1:
            return None
        angles = scan.angles()
        _, moving, unconfirmed, bodies = beam_labels(scan, ranges.shape[0])
    except (TypeError, ValueError, InvalidScanError):
        return None
    return ranges, angles, ~(moving | unconfirmed | bodies), bodies & ~moving & ~unconfirmed


def window_origin(robot: np.ndarray, goal: np.ndarray, width: float,
                  resolution: float) -> tuple[float, float]:
    """Lower-left corner (m) of the observed window, a multiple of ``resolution``: centred
    between the robot (2,) and its goal (2,) m, but within ``width / 4`` of the robot on
    each axis, so that the robot starts well inside and the goal is inside whenever it is
    within ``width / 2`` on each axis (3 width / 4 at the most)."""
    centre = robot + np.clip(0.5 * (goal - robot), -0.25 * width, 0.25 * width)
    return (resolution * math.floor((centre[0] - 0.5 * width) / resolution),
            resolution * math.floor((centre[1] - 0.5 * width) / resolution))


def beam_ends(pose: np.ndarray, ranges: np.ndarray, angles: np.ndarray, range_min: float,
              range_max: float, clear_range: float
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """The beams of one scan that say something: start (2,) and ends (U, 2) m world of the
    used beams, used (B,) bool and returned (B,) bool (a finite return in ``[range_min,
    range_max]`` ends its beam; a beam with no return, beyond range_max or +inf, sees
    through up to ``clear_range`` m; NaN, -inf and too-close ranges say nothing). None when
    no beam says anything."""
    with np.errstate(invalid="ignore"):  # NaN ranges compare False: they say nothing
        returned = np.isfinite(ranges) & (ranges >= range_min) & (ranges <= range_max)
        no_return = ranges > range_max
    used = returned | no_return
    if not used.any():
        return None
    reach = np.where(returned, ranges, min(clear_range, range_max))[used]
    world = angles[used] + pose[2]
    start = np.asarray(pose[:2], dtype=np.float64)
    ends = np.column_stack((start[0] + reach * np.cos(world), start[1] + reach * np.sin(world)))
    return start, ends, used, returned


class ObservedGrid:
    """Evidence of static structure per cell of a square window (world frame).

    A scan adds ``hit_gain`` to every cell holding a static return and takes 1 from every
    cell it sees through (:func:`beam_cells`), clipped to ``[0, evidence_max]``; a cell
    with evidence > 0 is occupied. So a wall is one scan away, and a cell full of evidence
    is cleared after ``evidence_max`` scans that see through it without a hit (``hit_gain``
    for a cell hit once): a misread blob does not stay a wall, while a wall cell that
    grazing beams cross in most scans stays one as long as it is hit once in every
    ``hit_gain`` scans."""

    def __init__(self, origin: tuple[float, float], cells: int, resolution: float,
                 hit_gain: int, evidence_max: int) -> None:
        self.origin = origin
        self.resolution = resolution
        self._gain = hit_gain
        self._max = evidence_max
        self._evidence = np.zeros((cells, cells), dtype=np.int16)

    @property
    def evidence(self) -> np.ndarray:
        """(n, n) int16, row 0 lowest y (a read-only view)."""
        view = self._evidence.view()
        view.flags.writeable = False
        return view

    @property
    def occupied(self) -> np.ndarray:
        """(n, n) bool: the cells the scans say are static structure."""
        return self._evidence > 0

    def update(self, pose: np.ndarray, ranges: np.ndarray, angles: np.ndarray,
               static: np.ndarray, range_min: float, range_max: float,
               clear_range: float) -> None:
        """One scan: ranges (B,) m (REP-117) along angles (B,) rad in the frame of pose (3,)
        ``[x, y, yaw]`` world; static (B,) bool. A finite return in ``[range_min,
        range_max]`` ends its beam (and marks its cell when static); a beam with no return
        (beyond range_max, +inf) sees through up to ``clear_range`` m; the rest (NaN,
        -inf, too close) says nothing."""
        beams = beam_ends(pose, ranges, angles, range_min, range_max, clear_range)
        if beams is None:
            return
        start, ends, used, returned = beams
        offset = np.asarray(self.origin)
        hit, through = beam_cells(self._evidence.shape, (start - offset) / self.resolution,
                                  (ends - offset) / self.resolution, (static & returned)[used])
        e = self._evidence
        e[through] = np.maximum(e[through] - 1, 0)
        e[hit] = np.minimum(e[hit] + self._gain, self._max)


class ObservedRoute:
    """The route of a robot without a map, over its :class:`ObservedGrid`: the navigator
    calls :meth:`observe` with every scan, then :meth:`update` like :class:`Route`'s.

    The window is placed at the first scan of a goal (:func:`window_origin`) and kept for
    later goals inside it; a goal outside it places a new window (what was seen is
    forgotten). ``clearance``: obstacles are grown by it (m), as on a map."""

    def __init__(self, params: RouteParams, clearance: float, range_min: float,
                 range_max: float) -> None:
        self._p = params
        self._clearance = clearance
        self._range_min = range_min
        self._range_max = range_max
        self._clear_range = params.clear_range(range_max)
        self._cells = max(1, math.ceil(params.observe_window_m / params.observe_resolution_m))
        self._grid: ObservedGrid | None = None
        self._route: Route | None = None
        self._goal: np.ndarray | None = None
        self._checked_at: float | None = None  # stamp (s) of the last grid check

    @property
    def observed(self) -> ObservedGrid | None:
        """The evidence grid, or None before the first scan of a goal."""
        return self._grid

    @property
    def grid(self) -> OccupancyGrid | None:
        """The inflated grid the route runs over now, or None before the first scan."""
        return None if self._route is None else self._route.grid

    def set_goal(self, goal: np.ndarray) -> None:
        """New goal (2,) m world frame; the grid is checked at the next scan."""
        self._goal = goal
        self._checked_at = None
        if self._route is not None:
            self._route.set_goal(goal)
        g = self._grid
        if g is not None:
            extent = self._cells * g.resolution
            if not (g.origin[0] <= goal[0] < g.origin[0] + extent
                    and g.origin[1] <= goal[1] < g.origin[1] + extent):
                self._grid = None  # placed anew around the robot and this goal
                self._route = None

    def observe(self, scan: ScanInput, pose: np.ndarray, stamp: float) -> None:
        """Add a scan taken at pose (3,) world at ``stamp`` (s); give the route the grid
        when due (every ``observe_replan_period_s``, and at the first scan of a goal) and
        changed. A malformed scan is ignored (the planner rejects it)."""
        if self._goal is None:
            return
        beams = static_returns(scan)
        if beams is None:
            return
        p = self._p
        if self._grid is None:
            self._grid = ObservedGrid(
                window_origin(pose[:2], self._goal, p.observe_window_m, p.observe_resolution_m),
                self._cells, p.observe_resolution_m, p.observe_hit_gain, p.observe_evidence_max)
        ranges, angles, static, _ = beams
        self._grid.update(pose, ranges, angles, static, self._range_min, self._range_max,
                          self._clear_range)
        if not p.replan_due(self._checked_at, stamp):
            return
        self._checked_at = stamp
        inflated = inflate_cells(self._grid.occupied, self._clearance, self._grid.resolution)
        if self._route is not None and np.array_equal(inflated, self._route.grid.occupied):
            return  # no change the route could see: keep its field
        inflated.setflags(write=False)
        grid = OccupancyGrid(occupied=inflated, origin=self._grid.origin,
                             resolution=self._grid.resolution)
        if self._route is None:
            self._route = Route(grid, p.advance_m)
            self._route.set_goal(self._goal)
        else:
            self._route.set_grid(grid)

    def update(self, position: np.ndarray) -> RouteTarget:
        """The planner's goal for a robot at position (2,) m world frame (the real goal
        itself before the first scan)."""
        if self._goal is None:
            raise InvalidGoalError("the route has no goal: call set_goal first")
        if self._route is None:
            return RouteTarget(self._goal, True, False,
                               math.dist(np.asarray(position, dtype=np.float64), self._goal))
        return self._route.update(position)


def make_observed_route(params: RouteParams, r_inflated: float, range_min: float,
                        range_max: float) -> ObservedRoute | None:
    """The route over the scans for a robot kept ``r_inflated`` m from obstacles, or None:
    route or ``observe`` off, or a map given (then the map's route is the route)."""
    if not params.observes:
        return None
    return ObservedRoute(params, r_inflated + params.extra_clearance_m, range_min, range_max)
