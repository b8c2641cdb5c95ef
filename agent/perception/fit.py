"""Disc fits: the centre and radius of every body candidate at once (pure).

A body is a disc; the LiDAR sees part of its near side. Fitting the circle through
the visible points (rather than taking their centroid) puts the estimate at the body
centre whatever part is visible, which is what keeps occlusion and partial views
from producing phantom velocities. The fit is Gauss-Newton on
``sum_i (|p_i - c| - r)^2 + w (r - r_ref)^2`` for all candidates together (per-group
sums with bincount, one batched 3x3 solve per step), started behind the nearest
point along the mean bearing, so it converges to the far-side centre. A tiny
Levenberg damping keeps one- and two-point candidates well posed: their tangential
position stays at the start, on the bearing of the points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["DiscFit", "fit_discs", "tangent_radius"]

_DAMPING = 1e-3


@dataclass(frozen=True)
class DiscFit:
    """centres (C, 2) m, radii (C,) m, rms (C,) m residual, counts (C,) points per group."""

    centres: np.ndarray
    radii: np.ndarray
    rms: np.ndarray
    counts: np.ndarray


def tangent_radius(near: np.ndarray, half_width: np.ndarray) -> np.ndarray:
    """Radius (m) of a disc whose nearest point is at range ``near`` (m) and whose
    silhouette spans ``2 half_width`` (rad): ``sin a = r / (near + r)``."""
    s = np.sin(np.minimum(half_width, 1.2))
    return near * s / (1.0 - s)


def fit_discs(points: np.ndarray, groups: np.ndarray, n_groups: int, r_ref: np.ndarray,
              weight: np.ndarray, r_init: np.ndarray, r_min: float, r_max: float,
              iterations: int) -> DiscFit:
    """Fit one disc per group.

    points (K, 2) m in the sensor frame (origin at the sensor, which is what the
    initial guess assumes); groups (K,) int in 0..n_groups-1, sorted, every group
    non-empty; r_ref (C,) m prior radius; weight (C,) prior weight in points (large:
    radius held at r_ref); r_init (C,) m starting radius; radii are clamped to
    [r_min, r_max].
    """
    pts = np.ascontiguousarray(points.T)  # (2, K)
    x, y = pts[0], pts[1]
    counts = np.bincount(groups, minlength=n_groups).astype(np.float64)
    rho = np.hypot(x, y)
    inv = 1.0 / np.where(rho > 0.0, rho, 1.0)
    ux = np.bincount(groups, x * inv, n_groups)
    uy = np.bincount(groups, y * inv, n_groups)
    near = np.minimum.reduceat(rho, np.searchsorted(groups, np.arange(n_groups)))
    # state (3, C): cx, cy, r; clipping r is min(max(.)) (what np.clip computes, cheaper)
    state = np.empty((3, n_groups))
    r = np.minimum(np.maximum(r_init, r_min), r_max, out=state[2])
    scale = (near + r) / np.maximum(np.hypot(ux, uy), 1e-12)
    np.multiply(ux, scale, out=state[0])
    np.multiply(uy, scale, out=state[1])
    a = np.zeros((n_groups, 3, 3))
    a[:, 2, 2] = counts + weight
    flat_a = a.reshape(n_groups, 9)
    damp = _DAMPING * counts
    # all eight per-group sums of a step in one bincount: row k of w goes to bins k C + group
    # (each bin still adds its points in order, exactly as eight bincounts would)
    k_rows = 8
    bins = (groups[None, :] + n_groups * np.arange(k_rows)[:, None]).ravel()
    w = np.empty((k_rows, x.shape[0]))
    for _ in range(iterations):
        at = state[:, groups]  # cx, cy, r of every point's group
        dxy = pts - at[:2]
        d = np.maximum(np.hypot(dxy[0], dxy[1]), 1e-12)
        # rows: jx, jy, jx^2, jy^2, jx jy, jx e, jy e, e (j = minus d|p - c|/dc;
        # d(residual)/dr = -1)
        j = np.divide(dxy, d, out=w[0:2])
        np.multiply(j, j, out=w[2:4])
        np.multiply(j[0], j[1], out=w[4])
        e = np.subtract(d, at[2], out=w[7])
        np.multiply(j, e, out=w[5:7])
        sums = np.bincount(bins, w.ravel(), k_rows * n_groups).reshape(k_rows, n_groups)
        sums[2:4] += damp
        # J^T J: [[sum jx^2 + damp, sum jx jy, sum jx], [., sum jy^2 + damp, sum jy], [., ., n + w]]
        flat_a[:, :8] = sums[[2, 4, 0, 4, 3, 1, 0, 1]].T
        # normal equations with J = [-jx, -jy, -1]: (J^T J) step = -J^T e - prior
        g = sums[5:8]
        g[2] -= weight * (state[2] - r_ref)
        step = np.linalg.solve(a, g.T[:, :, None])[:, :, 0]
        state[:2] += step[:, :2].T
        np.minimum(np.maximum(state[2] + step[:, 2], r_min), r_max, out=state[2])
    at = state[:, groups]
    e = np.hypot(x - at[0], y - at[1]) - at[2]
    rms = np.sqrt(np.bincount(groups, e * e, n_groups) / counts)
    return DiscFit(centres=state[:2].T.copy(), radii=state[2].copy(), rms=rms,
                   counts=counts.astype(np.int64))
