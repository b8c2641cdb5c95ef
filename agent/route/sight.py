"""Straight lines over an occupancy grid: exact line of sight, its weighted length, and the
nearest cell of a mask.

Grid coordinates are continuous ``[u, v]`` in cells (cell (i, j) is [j, j+1) x [i, i+1));
a segment is cut at every grid line it crosses and each piece lies in one cell (its
midpoint names it), so the traversal is exact, not sampled.
"""

from __future__ import annotations

import math

import numpy as np

from agent.route.weights import StepWeights

__all__ = ["line_of_sight", "nearest_cell", "weighted_sight"]


def _crossings(a: float, b: np.ndarray) -> np.ndarray:
    """Parameters t (K, M) in (0, 1] where segments from a to b (K,) (cell units, one
    axis) cross integer grid lines; padded with 1.0."""
    fa, fb = math.floor(a), np.floor(b)
    count = np.abs(fb - fa).astype(np.int64)
    steps = np.arange(1, int(count.max(initial=0)) + 1)[None, :]
    forward = (b >= a)[:, None]
    lines = np.where(forward, fa + steps, fa + 1 - steps)
    span = (b - a)[:, None]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # masked below
        t = (lines - a) / span
    return np.where(steps <= count[:, None], t, 1.0)


def _pieces(origin: np.ndarray, targets: np.ndarray,
            shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Segments from origin (2,) to targets (K, 2) (continuous grid coordinates) cut at
    every grid line they cross: ``(cells, frac, inside, span)``; the first three (K, M):
    the flat cell index of each piece (0 outside), the piece's share of its segment's
    length (0: a piece of zero length, or padding), and whether its cell is in the (ny, nx)
    grid; span (K, 2): the segments' vectors (cells)."""
    a = np.asarray(origin, dtype=np.float64)
    b = np.asarray(targets, dtype=np.float64).reshape(-1, 2)
    k = b.shape[0]
    t = np.concatenate((np.zeros((k, 1)), _crossings(float(a[0]), b[:, 0]),
                        _crossings(float(a[1]), b[:, 1]), np.ones((k, 1))), axis=1)
    t.sort(axis=1)
    mid = 0.5 * (t[:, :-1] + t[:, 1:])
    frac = t[:, 1:] - t[:, :-1]
    cu = np.floor(a[0] + mid * (b[:, 0] - a[0])[:, None]).astype(np.int64)
    cv = np.floor(a[1] + mid * (b[:, 1] - a[1])[:, None]).astype(np.int64)
    ny, nx = shape
    inside = (cu >= 0) & (cu < nx) & (cv >= 0) & (cv < ny)
    cells = np.where(inside, cv * nx + cu, 0)
    return cells, frac, inside, b - a


def line_of_sight(occupied: np.ndarray, origin: np.ndarray, targets: np.ndarray) -> np.ndarray:
    """(K,) bool: the segment from origin (2,) to each target (K, 2), both in continuous
    grid coordinates ``[u, v]`` (cells; cell (i, j) is [j, j+1) x [i, i+1)), meets no
    occupied cell of (ny, nx) and stays inside the grid.

    Exact traversal: the segment is cut at every grid line it crosses; each piece lies in
    one cell (its midpoint names it). A piece of zero length (the segment through a grid
    vertex) is in no cell.
    """
    cells, frac, inside, _ = _pieces(origin, targets, occupied.shape)
    return _clear(occupied, cells, frac, inside)


def _clear(occupied: np.ndarray, cells: np.ndarray, frac: np.ndarray,
           inside: np.ndarray) -> np.ndarray:
    """(K,) bool: no piece of positive length (of :func:`_pieces`) is in an occupied cell
    or off the grid."""
    hit = occupied.reshape(-1)[cells] | ~inside
    return ~np.any(hit & (frac > 0.0), axis=1)


def weighted_sight(occupied: np.ndarray, weights: StepWeights, origin: np.ndarray,
                   targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`line_of_sight` of each target (K,) bool, and the weighted length (K,) m of the
    segment to it (:meth:`agent.route.weights.StepWeights.segment_cost`)."""
    cells, frac, inside, span = _pieces(origin, targets, occupied.shape)
    seen = _clear(occupied, cells, frac, inside)
    length = np.hypot(span[:, 0], span[:, 1])
    direction = span / np.maximum(length, 1e-12)[:, None]
    cost = weights.segment_cost(cells, frac * (length * weights.resolution)[:, None],
                                direction)
    return seen, cost


def nearest_cell(mask: np.ndarray, cell: tuple[int, int]) -> tuple[int, int] | None:
    """The True cell of (ny, nx) ``mask`` nearest to ``cell`` (centre distance), or None."""
    i0, j0 = cell
    ny, nx = mask.shape
    for half in (8, max(ny, nx)):  # a near window first; the whole grid only if it is empty
        ia, ib = max(0, i0 - half), min(ny, i0 + half + 1)
        ja, jb = max(0, j0 - half), min(nx, j0 + half + 1)
        ii, jj = np.nonzero(mask[ia:ib, ja:jb])
        if ii.size == 0:
            continue
        d2 = (ii + ia - i0) ** 2 + (jj + ja - j0) ** 2
        best = int(np.argmin(d2))
        # a cell outside the window is farther than ``half``: this one is the nearest
        if d2[best] <= half * half or half >= max(ny, nx):
            return int(ii[best] + ia), int(jj[best] + ja)
    return None
