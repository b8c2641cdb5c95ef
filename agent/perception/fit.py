"""Disc fits: the centre and radius of every body candidate at once (pure).

A body is a disc; the LiDAR sees part of its near side. Fitting the circle through
the visible points (rather than taking their centroid) puts the estimate at the body
centre whatever part is visible, which is what keeps occlusion and partial views
from producing phantom velocities. The fit is Gauss-Newton on
``sum_i (|p_i - c| - r)^2 + w (r - r_ref)^2`` for all candidates together (per-group
sums with bincount, one batched 3x3 solve per iteration), started behind the nearest
point along the mean bearing, so it converges to the far-side centre. A tiny
Levenberg damping keeps one- and two-point candidates well posed: their tangential
position stays at the start, on the bearing of the points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["DiscFit", "fit_discs"]

_DAMPING = 1e-3


@dataclass(frozen=True)
class DiscFit:
    """centres (C, 2) m, radii (C,) m, rms (C,) m residual, counts (C,) points per group."""

    centres: np.ndarray
    radii: np.ndarray
    rms: np.ndarray
    counts: np.ndarray


def fit_discs(points: np.ndarray, groups: np.ndarray, n_groups: int, r_ref: np.ndarray,
              weight: np.ndarray, r_min: float, r_max: float, iterations: int) -> DiscFit:
    """Fit one disc per group.

    points (K, 2) m in the sensor frame (origin at the sensor, which is what the
    initial guess assumes); groups (K,) int in 0..n_groups-1, every group non-empty;
    r_ref (C,) m prior radius; weight (C,) prior weight in points (large: radius
    held at r_ref); radii are clamped to [r_min, r_max].
    """
    x, y = points[:, 0], points[:, 1]
    counts = np.bincount(groups, minlength=n_groups).astype(np.float64)
    rho = np.hypot(x, y)
    safe_rho = np.where(rho > 0.0, rho, 1.0)
    ux = np.bincount(groups, x / safe_rho, n_groups)
    uy = np.bincount(groups, y / safe_rho, n_groups)
    norm = np.hypot(ux, uy)
    norm = np.where(norm > 0.0, norm, 1.0)
    near = np.full(n_groups, np.inf)
    np.minimum.at(near, groups, rho)
    r = np.clip(r_ref, r_min, r_max).astype(np.float64)
    dist0 = near + r
    c = np.stack([ux / norm * dist0, uy / norm * dist0], axis=1)
    eye_damp = np.diag([_DAMPING, _DAMPING, 0.0])
    for _ in range(iterations):
        dx, dy = x - c[groups, 0], y - c[groups, 1]
        d = np.hypot(dx, dy)
        d = np.where(d > 1e-12, d, 1e-12)
        jx, jy = -dx / d, -dy / d  # d(|p - c|)/dc; d(residual)/dr = -1
        e = d - r[groups]
        sxx = np.bincount(groups, jx * jx, n_groups)
        sxy = np.bincount(groups, jx * jy, n_groups)
        syy = np.bincount(groups, jy * jy, n_groups)
        sx = np.bincount(groups, jx, n_groups)
        sy = np.bincount(groups, jy, n_groups)
        a = np.empty((n_groups, 3, 3))
        a[:, 0, 0], a[:, 0, 1], a[:, 0, 2] = sxx, sxy, -sx
        a[:, 1, 0], a[:, 1, 1], a[:, 1, 2] = sxy, syy, -sy
        a[:, 2, 0], a[:, 2, 1], a[:, 2, 2] = -sx, -sy, counts + weight
        a += eye_damp * counts[:, None, None]
        g = np.stack([np.bincount(groups, jx * e, n_groups),
                      np.bincount(groups, jy * e, n_groups),
                      -np.bincount(groups, e, n_groups) + weight * (r - r_ref)], axis=1)
        step = np.linalg.solve(a, -g[:, :, None])[:, :, 0]
        c = c + step[:, :2]
        r = np.clip(r + step[:, 2], r_min, r_max)
    dx, dy = x - c[groups, 0], y - c[groups, 1]
    e = np.hypot(dx, dy) - r[groups]
    rms = np.sqrt(np.bincount(groups, e * e, n_groups) / counts)
    return DiscFit(centres=c, radii=r, rms=rms, counts=counts.astype(np.int64))
