"""Robot placement for a scenario's ``[generate]`` table, and the geometry it needs.

Pure functions: arrays in, arrays out, randomness only through a passed
``numpy.random.Generator``. Positions in m (world frame), yaw in rad.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["circle_swap_positions", "obstacle_clearance", "random_positions"]


def circle_swap_positions(
    n: int, radius: float, center: tuple[float, float]
) -> tuple[np.ndarray, np.ndarray]:
    """Robot i at angle 2*pi*i/n on a circle, facing the centre; goal diametrically opposite.

    Returns ``starts`` (n, 3) ``[x, y, yaw]`` and ``goals`` (n, 2) ``[x, y]``.
    """
    theta = 2.0 * math.pi * np.arange(n) / n
    ring = np.stack([np.cos(theta), np.sin(theta)], axis=1)
    c = np.asarray(center, dtype=np.float64)
    yaw = np.arctan2(0.0 - ring[:, 1], -ring[:, 0])  # towards the centre; 0.0 - avoids -0.0
    starts = np.column_stack([c + radius * ring, yaw])
    goals = c - radius * ring
    return starts, goals


def obstacle_clearance(points: np.ndarray, circles: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Distance (m) from each point to the nearest obstacle surface; +inf with no obstacles.

    ``points`` (k, 2); ``circles`` (m, 3) rows ``[x, y, r]``; ``segments`` (s, 4) rows
    ``[x1, y1, x2, y2]``. Negative for a point inside a circle. Returns (k,).
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    best = np.full(pts.shape[0], np.inf)
    circ = np.asarray(circles, dtype=np.float64).reshape(-1, 3)
    if circ.shape[0]:
        d = np.linalg.norm(pts[:, None, :] - circ[None, :, :2], axis=2) - circ[None, :, 2]
        best = np.minimum(best, d.min(axis=1))
    seg = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
    if seg.shape[0]:
        a, b = seg[:, :2], seg[:, 2:]
        ab = b - a
        len2 = np.einsum("ij,ij->i", ab, ab)
        ap = pts[:, None, :] - a[None, :, :]
        # degenerate (zero-length) segments are points: projection parameter 0
        safe = np.where(len2 > 0.0, len2, 1.0)
        t = np.clip(np.einsum("kij,ij->ki", ap, ab) / safe, 0.0, 1.0)
        t = np.where(len2 > 0.0, t, 0.0)
        closest = a[None, :, :] + t[:, :, None] * ab[None, :, :]
        best = np.minimum(best, np.linalg.norm(pts[:, None, :] - closest, axis=2).min(axis=1))
    return best


_BATCH = 64  # candidates drawn (and obstacle-checked) per numpy call


def _place(
    rng: np.random.Generator,
    n: int,
    box: tuple[float, float, float, float],
    min_separation: float,
    min_clearance: float,
    circles: np.ndarray,
    segments: np.ndarray,
    avoid: np.ndarray | None,
    max_draws: int,
) -> np.ndarray | None:
    lo, hi = np.array(box[:2]), np.array(box[2:])
    placed = np.empty((0, 2))
    drawn = 0
    while placed.shape[0] < n and drawn < max_draws:
        batch = rng.uniform(lo, hi, size=(_BATCH, 2))
        drawn += _BATCH
        clear = obstacle_clearance(batch, circles, segments) >= min_clearance
        for p in batch[clear]:
            k = placed.shape[0]
            if k == n:
                break
            if k and np.min(np.linalg.norm(placed - p, axis=1)) < min_separation:
                continue
            # the own start, so that every robot actually has to travel
            if avoid is not None and np.linalg.norm(avoid[k] - p) < min_separation:
                continue
            placed = np.vstack([placed, p])
    return placed if placed.shape[0] == n else None


def random_positions(
    rng: np.random.Generator,
    n: int,
    box: tuple[float, float, float, float],
    min_separation: float,
    min_clearance: float,
    circles: np.ndarray,
    segments: np.ndarray,
    max_draws_per_robot: int = 500,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Rejection-sample n starts and n goals uniformly in ``box`` (xmin, ymin, xmax, ymax).

    Starts are pairwise >= ``min_separation`` apart, goals likewise, every goal is at least
    ``min_separation`` from its own start, and every point is >= ``min_clearance`` from the
    obstacle surfaces. Draw order: start candidates in batches of 64 points (x, y), then
    n yaws uniform in [-pi, pi), then goal candidates likewise. Returns ``starts`` (n, 3),
    ``goals`` (n, 2), or None if ``n * max_draws_per_robot`` draws were not enough.
    """
    budget = n * max_draws_per_robot
    starts = _place(rng, n, box, min_separation, min_clearance, circles, segments, None, budget)
    if starts is None:
        return None
    yaw = rng.uniform(-math.pi, math.pi, size=n)
    goals = _place(rng, n, box, min_separation, min_clearance, circles, segments, starts, budget)
    if goals is None:
        return None
    return np.column_stack([starts, yaw]), goals
