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
    x, y = points[:, 0], points[:, 1]
    counts = np.bincount(groups, minlength=n_groups).astype(np.float64)
    rho = np.hypot(x, y)
    inv = 1.0 / np.where(rho > 0.0, rho, 1.0)
    ux = np.bincount(groups, x * inv, n_groups)
    uy = np.bincount(groups, y * inv, n_groups)
    near = np.minimum.reduceat(rho, groups.searchsorted(np.arange(n_groups)))
    r = np.minimum(np.maximum(r_init, r_min), r_max)  # np.clip, without its wrapper
    scale = (near + r) / np.maximum(np.hypot(ux, uy), 1e-12)
    cx, cy = ux * scale, uy * scale
    a = np.zeros((n_groups, 3, 3))
    a[:, 2, 2] = counts + weight
    damp = _DAMPING * counts
    g = np.empty((n_groups, 3, 1))
    for _ in range(iterations):
        dx, dy = x - cx[groups], y - cy[groups]
        d = np.maximum(np.hypot(dx, dy), 1e-12)
        jx, jy = dx / d, dy / d  # minus d|p - c|/dc; d(residual)/dr = -1
        e = d - r[groups]
        sx, sy = np.bincount(groups, jx, n_groups), np.bincount(groups, jy, n_groups)
        a[:, 0, 0] = np.bincount(groups, jx * jx, n_groups) + damp
        a[:, 1, 1] = np.bincount(groups, jy * jy, n_groups) + damp
        a[:, 0, 1] = a[:, 1, 0] = np.bincount(groups, jx * jy, n_groups)
        a[:, 0, 2] = a[:, 2, 0] = sx
        a[:, 1, 2] = a[:, 2, 1] = sy
        # normal equations with J = [-jx, -jy, -1]: (J^T J) step = -J^T e - prior
        g[:, 0, 0] = np.bincount(groups, jx * e, n_groups)
        g[:, 1, 0] = np.bincount(groups, jy * e, n_groups)
        g[:, 2, 0] = np.bincount(groups, e, n_groups) - weight * (r - r_ref)
        step = np.linalg.solve(a, g)  # positive definite: damped normal equations
        cx, cy = cx + step[:, 0, 0], cy + step[:, 1, 0]
        r = np.minimum(np.maximum(r + step[:, 2, 0], r_min), r_max)
    d = np.hypot(x - cx[groups], y - cy[groups])
    e = d - r[groups]
    rms = np.sqrt(np.bincount(groups, e * e, n_groups) / counts)
    centres = np.empty((n_groups, 2))
    centres[:, 0] = cx
    centres[:, 1] = cy
    return DiscFit(centres=centres, radii=r, rms=rms,
                   counts=counts.astype(np.int64))
