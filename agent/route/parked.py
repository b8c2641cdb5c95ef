"""Robots parked on their goals, put on the map's route.

A map knows the walls, not the robots that have arrived: a robot parked on its goal will
not move again, and the greedy rule walks the next robot into the pocket beside it, where
it can stay for the rest of a run (deploy/docs/route.md, "Parked bodies"). As Nav2's
costmap puts what the sensors see on top of the static map, this layer puts one thing on
the map's grid: bodies that stood in the same cells for ``observe_parked_s``
(:class:`ParkedCells`), grown by the route's clearance like the map's
obstacles. The route replans over the merged grid at most every
``observe_replan_period_s``, and only when it changed; a body that leaves is gone from it
at the second scan in a row that sees through where it stood (one is a beam grazing its
rim as often as a body gone). The route still only chooses the
planner's goal: the invariant set decides every waypoint.
"""

from __future__ import annotations

import math

import numpy as np

from agent.route.grid import OccupancyGrid, inflate_cells
from agent.route.observed import beam_cells, beam_ends, static_returns
from agent.route.params import RouteParams
from agent.route.plan import Route
from agent.scan import ScanInput

__all__ = ["ParkedCells", "ParkedLayer", "make_parked_layer"]

_CLEAR_SCANS = 2


class ParkedCells:
    """Bodies parked in a grid (world frame, row 0 lowest y): per cell, the stamp (s) of the
    first return of a standing body since a beam last saw through the cell; a cell marked
    ``parked_s`` or longer before the newest scan is parked. A body that leaves is cleared
    by the second scan in a row that sees through where it stood, with no standing return
    in the cell between them."""

    def __init__(self, shape: tuple[int, int], origin: tuple[float, float], resolution: float,
                 parked_s: float) -> None:
        self.origin = origin
        self.resolution = resolution
        self._parked_s = parked_s
        self._since = np.full(shape, np.nan)
        self._through = np.zeros(shape, dtype=np.int64)  # scans in a row that saw through
        self._stamp = -math.inf  # of the newest scan

    @property
    def occupied(self) -> np.ndarray:
        """(ny, nx) bool: the parked cells."""
        with np.errstate(invalid="ignore"):  # NaN: no standing body there
            return self._stamp - self._since >= self._parked_s

    def update(self, start: np.ndarray, ends: np.ndarray, standing: np.ndarray,
               stamp: float) -> None:
        """One scan at ``stamp`` (s): beams from start (2,) to ends (U, 2) m world, standing
        (U,) bool for a return on a standing body (:func:`beam_ends`)."""
        if stamp < self._stamp:  # time went back (a replayed log): start over
            self._since[:] = np.nan
            self._through[:] = 0
        self._stamp = stamp
        offset = np.asarray(self.origin)
        held, through = beam_cells(self._since.shape, (start - offset) / self.resolution,
                                   (ends - offset) / self.resolution, standing)
        # a beam grazing a parked body's rim sees through a cell of it now and then, and
        # clearing there restarted its parked time: a robot beside three parked ones had
        # its route flip for 230 s (random16 seed 23; deploy/docs/comparison.md). A body
        # that left is seen through by every scan that looks, so two in a row clear it
        # (beam_cells leaves the held cells out of ``through``)
        self._through[through] += 1
        self._through[held] = 0
        self._since[self._through >= _CLEAR_SCANS] = np.nan
        self._since[held & np.isnan(self._since)] = stamp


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
        self._clear_range = params.clear_range(range_max)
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
        if not self._p.replan_due(self._checked_at, stamp):
            return
        self._checked_at = stamp
        merged = inflate_cells(self._cells.occupied, self._clearance, self._base.resolution)
        if np.array_equal(merged, self._merged):
            return
        self._merged = merged
        occupied = self._base.occupied | merged
        occupied.setflags(write=False)
        # the map's step costs: a gap between parked robots is no door (it moves when they do)
        self._route.set_grid(OccupancyGrid(occupied=occupied, origin=self._base.origin,
                                           resolution=self._base.resolution), overlay=True)


def make_parked_layer(params: RouteParams, route: Route | None, r_inflated: float,
                      range_min: float, range_max: float) -> ParkedLayer | None:
    """The parked layer over the map route ``route`` for a robot kept ``r_inflated`` m from
    obstacles, or None: no map route, or ``observe_parked_s`` is None."""
    if route is None or params.observe_parked_s is None:
        return None
    return ParkedLayer(route, params, r_inflated + params.extra_clearance_m, range_min,
                       range_max)
