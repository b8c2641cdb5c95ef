"""What a metre of route costs: keeping off the walls, and keeping right in lanes.

The planner's disc is centred on the waypoint and reaches back to the robot, and it must keep
its clearance from every obstacle, so a robot beside a wall or a door post gets waypoints no
longer than its gap to them and crawls (doorway: robots waiting 20 s at a post while the
door's middle was free). A shortest path hugs every corner it rounds. So a route step costs

    1 + clearance.cost * max(0, 1 - g / clearance.distance_m) + lanes.cost * wrong_side

times its length: ``g`` is the cell's clearance beyond the inflated grid's edge (its
distance to the nearest occupied cell less one cell), so the route keeps ``distance_m`` off
the map's obstacles where there is room (a door's middle, a pillar rounded wide) and takes
the shortest way where there is none; ``wrong_side`` is the lanes' rule
(agent/route/lanes.py). With both costs 0 the route is the shortest path (``Route`` then
uses the plain undirected graph).

Arrays are in grid units unless named ``_m``: cell (i, j) is row i (y), column j (x).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.ndimage import distance_transform_edt
from scipy.sparse import csr_matrix

from agent.errors import InvalidParamsError
from agent.route.lanes import LaneField, LaneRule

__all__ = ["ClearanceRule", "StepWeights"]

#: the 8 steps (di, dj) of the route's graph
_STEPS = ((0, 1), (0, -1), (1, 0), (-1, 0), (1, 1), (1, -1), (-1, 1), (-1, -1))


@dataclass(frozen=True)
class ClearanceRule:
    """cost (>= 0, 0: none): extra cost per metre of a step at the inflated grid's edge;
    distance_m (m, > 0): it falls linearly to 0 at this clearance beyond the edge."""

    cost: float
    distance_m: float

    def __post_init__(self) -> None:
        if not (math.isfinite(self.cost) and self.cost >= 0.0):
            raise InvalidParamsError(f"clearance cost must be finite and >= 0, "
                                     f"got {self.cost!r}")
        if not (math.isfinite(self.distance_m) and self.distance_m > 0.0):
            raise InvalidParamsError(f"clearance distance_m must be finite and > 0, "
                                     f"got {self.distance_m!r}")


class StepWeights:
    """The cost factor of route steps over one grid: occupied (ny, nx) bool, resolution
    (m per cell); lanes and clearance: the rules (None or a zero cost: that term is 0)."""

    def __init__(self, occupied: np.ndarray, resolution: float, lanes: LaneRule | None,
                 clearance: ClearanceRule | None) -> None:
        self._shape = occupied.shape
        self._resolution = resolution
        self._lanes = (LaneField(occupied, resolution, lanes)
                       if lanes is not None and lanes.cost > 0.0 else None)
        self._extra = np.zeros(self._shape)
        if clearance is not None and clearance.cost > 0.0 and occupied.any():
            beyond = (distance_transform_edt(~occupied) - 1.0) * resolution
            self._extra = clearance.cost * np.clip(1.0 - beyond / clearance.distance_m,
                                                   0.0, 1.0)
            self._extra[occupied] = 0.0  # never stepped from: no cost to carry
        self._extra.setflags(write=False)

    @property
    def resolution(self) -> float:
        """m per cell of the grid the weights were made for."""
        return self._resolution

    @property
    def extra(self) -> np.ndarray:
        """(ny, nx) float: the clearance term of each cell (read-only)."""
        return self._extra

    def factor(self, i: np.ndarray, j: np.ndarray, dx: np.ndarray,
               dy: np.ndarray) -> np.ndarray:
        """(K,) cost per metre of a step in direction (dx, dy) (K,) (unit, grid axes) from
        cell (i, j) (K,)."""
        out = 1.0 + self._extra[i, j]
        if self._lanes is not None:
            out = out + self._lanes.rule.cost * self._lanes.wrong_side(i, j, dx, dy)
        return out

    def segment_cost(self, cells: np.ndarray, lengths: np.ndarray,
                     direction: np.ndarray) -> np.ndarray:
        """(K,) m: weighted lengths of K segments; cells (K, M) flat indices of the pieces
        each segment is cut into, lengths (K, M) m of the pieces (0: padding), direction
        (K, 2) unit vectors of the segments."""
        i, j = np.divmod(cells, self._shape[1])
        dx = np.broadcast_to(direction[:, :1], cells.shape)
        dy = np.broadcast_to(direction[:, 1:], cells.shape)
        return (lengths * self.factor(i, j, dx, dy)).sum(axis=1)

    def graph(self, free: np.ndarray) -> csr_matrix:
        """Sparse (N, N) graph, N = ny nx, of the (ny, nx) bool grid for a shortest-path
        search *from the goal*: entry (b, a) is the cost (m) of the step from a to b, its
        length times :meth:`factor` at a. Steps join 8-neighbours, a diagonal one only when
        both side cells are free (as the route's plain graph)."""
        ny, nx = free.shape
        idx = np.arange(ny * nx).reshape(ny, nx)
        rows, cols, weights = [], [], []
        for di, dj in _STEPS:
            ia, ib = max(0, -di), ny - max(0, di)
            ja, jb = max(0, -dj), nx - max(0, dj)
            ok = free[ia:ib, ja:jb] & free[ia + di:ib + di, ja + dj:jb + dj]
            if di and dj:
                ok = ok & free[ia + di:ib + di, ja:jb] & free[ia:ib, ja + dj:jb + dj]
            a = idx[ia:ib, ja:jb][ok]
            norm = math.hypot(di, dj)
            a_i, a_j = np.divmod(a, nx)
            factor = self.factor(a_i, a_j, np.full(a.shape, dj / norm),
                                 np.full(a.shape, di / norm))
            rows.append(a + di * nx + dj)
            cols.append(a)
            weights.append(self._resolution * norm * factor)
        return csr_matrix((np.concatenate(weights),
                           (np.concatenate(rows), np.concatenate(cols))),
                          shape=(ny * nx, ny * nx))
