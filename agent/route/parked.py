"""Robots parked on their goals, put on the map's route.

A map knows the walls, not the robots that have arrived: a robot parked on its goal will
not move again, and the greedy rule walks the next robot into the pocket beside it, where
it can stay for the rest of a run (deploy/docs/route.md, "Parked bodies"). As Nav2's
costmap puts what the sensors see on top of the static map, this layer puts one thing on
the map's grid: bodies that stood in the same cells for ``observe_parked_s``
(:class:`agent.route.observed.ParkedCells`), grown by the route's clearance like the map's
obstacles. The route replans over the merged grid at most every
``observe_replan_period_s``, and only when it changed; a body that leaves is gone from it
at the first scan that sees through where it stood. The route still only chooses the
planner's goal: the invariant set decides every waypoint.
"""

from __future__ import annotations

import math

import numpy as np

from agent.route.grid import OccupancyGrid, inflate_cells
from agent.route.observed import ParkedCells, beam_ends, static_returns
from agent.route.params import RouteParams
from agent.route.plan import Route
from agent.scan import ScanInput

__all__ = ["ParkedLayer", "make_parked_layer"]


class ParkedLayer:
    """The parked bodies on top of a map route: :meth:`observe` with every scan."""

    def __init__(self, route: Route, params: RouteParams, clearance: float, range_min: float,
                 range_max: float) -> None:
        self._route = route
        self._base = route.grid
        self._p = params
        self._clearance = clearance
        self._range_min = range_min
        self._range_max = range_max
        self._clear_range = (range_max if params.observe_clear_range_m is None
                             else params.observe_clear_range_m)
        parked_s = math.inf if params.observe_parked_s is None else params.observe_parked_s
        self._cells = ParkedCells(self._base.shape, self._base.origin, self._base.resolution,
                                  parked_s)
        self._checked_at: float | None = None  # stamp (s) of the last merge
        self._merged = np.zeros(self._base.shape, dtype=bool)  # parked cells, inflated

    @property
    def parked(self) -> np.ndarray:
        """(ny, nx) bool: the parked cells (not inflated)."""
        return self._cells.occupied

    def observe(self, scan: ScanInput, pose: np.ndarray, stamp: float) -> None:
        """Add a scan taken at pose (3,) world at ``stamp`` (s); when due and changed, the
        route gets the map with the parked bodies on it. A malformed scan is ignored."""
        beams = static_returns(scan)
        if beams is None:
            return
        ranges, angles, _, standing = beams
        ends = beam_ends(pose, ranges, angles, self._range_min, self._range_max,
                         self._clear_range)
        if ends is not None:
            start, tips, used, returned = ends
            self._cells.update(start, tips, (standing & returned)[used], stamp)
        due = (self._checked_at is None or stamp < self._checked_at
               or stamp - self._checked_at >= self._p.observe_replan_period_s)
        if not due:
            return
        self._checked_at = stamp
        merged = inflate_cells(self._cells.occupied, self._clearance, self._base.resolution)
        if np.array_equal(merged, self._merged):
            return
        self._merged = merged
        occupied = self._base.occupied | merged
        occupied.setflags(write=False)
        self._route.set_grid(OccupancyGrid(occupied=occupied, origin=self._base.origin,
                                           resolution=self._base.resolution))


def make_parked_layer(params: RouteParams, route: Route | None, r_inflated: float,
                      range_min: float, range_max: float) -> ParkedLayer | None:
    """The parked layer over the map route ``route`` for a robot kept ``r_inflated`` m from
    obstacles, or None: no map route, or ``observe_parked_s`` is None."""
    if route is None or params.observe_parked_s is None:
        return None
    return ParkedLayer(route, params, r_inflated + params.extra_clearance_m, range_min,
                       range_max)
