"""Keep right near walls and in doors: a cost on the route's grid that depends on the way moved.

Two robots that meet head on in a door or a corridor slow each other to a crawl: the
paper's disc cannot be wider than the lateral gap to the other, so a robot passing another
0.3 m to its side gets waypoints of a few centimetres. Road traffic solves it without
talking, and so does the route here, for every robot alone, from its map:

* the *lanes* are the free cells of the (inflated) grid within ``reach_m`` of an occupied
  one: a door, a corridor, the strip along a wall, the ring round a pillar;
* a step in direction d from a lane cell is on the *wrong side* when the point
  ``offset_m`` to the left of the cell has its nearest occupied cell on the left of d (or is
  occupied itself): in a door the cell is left of its middle, or less than ``offset_m``
  right of it (the middle is where the nearest occupied cell changes sides); along a wall
  the wall is on the robot's left;
* such a step costs ``1 + cost`` times its length (agent/route/weights.py adds it to a
  step's cost).

The robots of each direction then take their own half of a door, ``offset_m`` clear of its
middle, so that two of them meeting there are ``2 offset_m`` apart or more; they keep walls
on their right (one on the left is kept ``reach_m`` away where there is room) and go round
pillars the same way, so that two streams along a wall or round a pillar do not meet head
on. Away from the map's obstacles the route is the shortest path, as without lanes. The
route only chooses the planner's goal: every waypoint is still inside the invariant set.

Arrays are in grid units unless named ``_m``: cell (i, j) is row i (y), column j (x).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt

from agent.errors import InvalidParamsError

__all__ = ["LaneField", "LaneRule"]

@dataclass(frozen=True)
class LaneRule:
    """cost (>= 0, 0: no lanes) of a wrong-side step per metre; offset_m (m, > 0): how far
    right of a door's middle the lane starts; reach_m (m, > 0): the lanes are the free cells
    that close to the inflated grid's obstacles."""

    cost: float
    offset_m: float
    reach_m: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.cost) and self.cost >= 0.0):
            raise InvalidParamsError(f"lane cost must be finite and >= 0, got {self.cost!r}")
        for name in ("offset_m", "reach_m"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise InvalidParamsError(f"lane {name} must be finite and > 0, got {value!r}")


class LaneField:
    """The wrong-side test of one grid: occupied (ny, nx) bool, resolution m per cell."""

    def __init__(self, occupied: np.ndarray, resolution: float, rule: LaneRule) -> None:
        self._rule = rule
        self._occupied = occupied
        self._shape = occupied.shape
        self._offset = rule.offset_m / resolution
        if occupied.any():
            dist, (ni, nj) = distance_transform_edt(~occupied, return_indices=True)
            self._near_i, self._near_j = ni, nj
            self._lane = (dist * resolution <= rule.reach_m) & ~occupied
        else:  # nothing to keep to: no lanes anywhere
            self._lane = np.zeros(self._shape, dtype=bool)
            self._near_i = self._near_j = np.zeros(self._shape, dtype=np.int64)
        self._lane.setflags(write=False)

    @property
    def rule(self) -> LaneRule:
        return self._rule

    @property
    def lane(self) -> np.ndarray:
        """(ny, nx) bool: the lane cells (read-only)."""
        return self._lane

    def wrong_side(self, i: np.ndarray, j: np.ndarray, dx: np.ndarray,
                   dy: np.ndarray) -> np.ndarray:
        """(K,) bool: a step in direction (dx, dy) (K,) (unit, grid axes) from cell
        (i, j) (K,) is on the wrong side (see the module docstring)."""
        ny, nx = self._shape
        wrong = self._lane[i, j]
        if not wrong.any():
            return wrong
        i, j, dx, dy = i[wrong], j[wrong], dx[wrong], dy[wrong]
        # the point offset to the left of the cell's centre, and the cell holding it
        u = j + 0.5 - self._offset * dy
        v = i + 0.5 + self._offset * dx
        si = np.clip(np.floor(v).astype(np.int64), 0, ny - 1)
        sj = np.clip(np.floor(u).astype(np.int64), 0, nx - 1)
        ox = self._near_j[si, sj] + 0.5 - u
        oy = self._near_i[si, sj] + 0.5 - v
        wrong[wrong] = (dx * oy - dy * ox > 0.0) | self._occupied[si, sj]
        return wrong
