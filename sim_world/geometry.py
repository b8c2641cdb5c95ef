"""Static map (walls, round and straight obstacles) and distance helpers.

All lengths are metres, in the world frame (REP-103: x forward/east, y left/north).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sim_world.errors import InvalidInputError, WorldConfigError

_SPAWN_TRIES = 512  # random candidates tried by free_spawn_pose

__all__ = [
    "StaticMap",
    "as_complex",
    "disc_clearance_to_map",
    "free_spawn_pose",
    "make_static_map",
    "pair_clearance_rows",
    "pairwise_clearance",
    "point_segment_distance",
]


@dataclass(frozen=True)
class StaticMap:
    """Obstacles that never move.

    circles: (C, 3) float64 [x, y, r] in m, r > 0.
    segments: (S, 4) float64 [x1, y1, x2, y2] in m (zero thickness).
    bounds: (xmin, ymin, xmax, ymax) in m; bodies must stay inside.
    """

    circles: np.ndarray
    segments: np.ndarray
    bounds: tuple[float, float, float, float]


def make_static_map(
    bounds: Sequence[float],
    walls: bool,
    circles: Sequence[Sequence[float]],
    segments: Sequence[Sequence[float]],
) -> StaticMap:
    """Validate and build a :class:`StaticMap`; ``walls=True`` adds the four bound segments."""
    b = np.asarray(bounds, dtype=np.float64)
    if b.shape != (4,) or not np.all(np.isfinite(b)):
        raise WorldConfigError(f"bounds must be 4 finite numbers, got {bounds!r}")
    xmin, ymin, xmax, ymax = (float(v) for v in b)
    if not (xmin < xmax and ymin < ymax):
        raise WorldConfigError(f"bounds need xmin < xmax and ymin < ymax, got {bounds!r}")
    c = np.asarray(circles, dtype=np.float64).reshape(-1, 3) if len(circles) else np.empty((0, 3))
    if c.shape[1] != 3 or not np.all(np.isfinite(c)) or np.any(c[:, 2] <= 0.0):
        raise WorldConfigError("circles must be finite [x, y, r] with r > 0")
    s = np.asarray(segments, dtype=np.float64).reshape(-1, 4) if len(segments) else np.empty((0, 4))
    if s.shape[1] != 4 or not np.all(np.isfinite(s)):
        raise WorldConfigError("segments must be finite [x1, y1, x2, y2]")
    if np.any(np.hypot(s[:, 2] - s[:, 0], s[:, 3] - s[:, 1]) <= 0.0):
        raise WorldConfigError("segments must have non-zero length")
    if walls:
        frame = np.array(
            [
                [xmin, ymin, xmax, ymin],
                [xmax, ymin, xmax, ymax],
                [xmax, ymax, xmin, ymax],
                [xmin, ymax, xmin, ymin],
            ]
        )
        s = np.vstack([s, frame])
    c.setflags(write=False)
    s.setflags(write=False)
    return StaticMap(circles=c, segments=s, bounds=(xmin, ymin, xmax, ymax))


def point_segment_distance(points: np.ndarray, segments: np.ndarray) -> np.ndarray:
    """Euclidean distance from each point to each segment.

    points: (K, 2) m; segments: (S, 4) m with non-zero length. Returns (K, S) m.
    """
    p = _as_points(points)
    s = np.asarray(segments, dtype=np.float64).reshape(-1, 4)
    ex, ey = s[:, 2] - s[:, 0], s[:, 3] - s[:, 1]  # (S,)
    rx = p[:, None, 0] - s[None, :, 0]  # (K, S) point from the segment start
    ry = p[:, None, 1] - s[None, :, 1]
    # projection parameter clamped to the segment; length > 0 guaranteed by make_static_map
    u = (rx * ex + ry * ey) / (ex * ex + ey * ey)
    np.minimum(np.maximum(u, 0.0, out=u), 1.0, out=u)  # np.clip, without its overhead
    rx -= u * ex
    ry -= u * ey
    # sqrt of squares, not hypot: several times faster and exact to an ulp at map scales
    return np.sqrt(rx * rx + ry * ry)


def disc_clearance_to_map(positions: np.ndarray, radii: np.ndarray, smap: StaticMap) -> np.ndarray:
    """Surface clearance of discs to the nearest static obstacle.

    positions: (K, 2) m; radii: (K,) m. Returns (K,) m, negative when penetrating,
    +inf when the map has no obstacles.
    """
    p = _as_points(positions)
    r = np.asarray(radii, dtype=np.float64).reshape(-1)
    if r.shape[0] != p.shape[0]:
        raise InvalidInputError(f"radii has {r.shape[0]} entries for {p.shape[0]} positions")
    parts = []
    if smap.circles.shape[0]:
        c = smap.circles
        dx = p[:, None, 0] - c[None, :, 0]
        dy = p[:, None, 1] - c[None, :, 1]
        parts.append((np.sqrt(dx * dx + dy * dy) - c[None, :, 2]).min(axis=1))
    if smap.segments.shape[0]:
        parts.append(point_segment_distance(p, smap.segments).min(axis=1))
    if not parts:
        return np.full(p.shape[0], np.inf)
    best = parts[0] if len(parts) == 1 else np.minimum(parts[0], parts[1])
    return best - r


def pairwise_clearance(positions: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Surface-to-surface distances (centre distance minus both radii).

    positions: (K, 2) m; radii: (K,) m. Returns (K, K) m with +inf on the diagonal.
    """
    p = np.asarray(positions, dtype=np.float64)
    r = np.asarray(radii, dtype=np.float64).reshape(-1)
    if p.ndim != 2 or p.shape[1] != 2 or r.shape[0] != p.shape[0]:
        raise InvalidInputError(
            f"positions (K, 2) and radii (K,) expected, got {p.shape}, {r.shape}"
        )
    sums = r[:, None] + r[None, :]  # grouped so that the result is exactly symmetric
    np.fill_diagonal(sums, -np.inf)  # x - (-inf) = +inf on the diagonal
    return pair_clearance_rows(p, p, sums)


def pair_clearance_rows(rows: np.ndarray, p: np.ndarray, sums: np.ndarray) -> np.ndarray:
    """:func:`pairwise_clearance` restricted to some rows, with the radius sums given.

    rows (J, 2), p (K, 2) m; sums (J, K) m (-inf on a row's own column, where the result is
    +inf). :func:`pairwise_clearance` is this for every row, so entries agree bit for bit.
    """
    dx = rows[:, None, 0] - p[None, :, 0]
    dy = rows[:, None, 1] - p[None, :, 1]
    # sqrt of squares, not hypot (several times faster); squares keep it exactly symmetric
    dx *= dx
    dy *= dy
    dx += dy
    out = np.sqrt(dx, out=dx)
    out -= sums  # x - (-inf) = +inf: a body is never its own neighbour
    return out


def as_complex(p: np.ndarray) -> np.ndarray:
    """(K, 2) float64 points as (K,) complex x + iy (a view when the rows allow one)."""
    if p.strides[1] == p.itemsize:
        return p.view(np.complex128)[:, 0]
    return np.ascontiguousarray(p).view(np.complex128)[:, 0]


def free_spawn_pose(smap: StaticMap, positions: np.ndarray, radii: np.ndarray, radius: float,
                    rng: np.random.Generator) -> tuple[float, float, float]:
    """A free pose (x m, y m, yaw rad) for a disc of ``radius`` m in the band within 4 radii
    of the bounds, facing the centre: clear of every disc (positions (K, 2), radii (K,) m)
    and static obstacle by at least one radius. Raises WorldConfigError when none is found
    among ``_SPAWN_TRIES`` random candidates."""
    xmin, ymin, xmax, ymax = smap.bounds
    band = 4.0 * radius
    lo = np.array([xmin + 1.5 * radius, ymin + 1.5 * radius])
    hi = np.array([xmax - 1.5 * radius, ymax - 1.5 * radius])
    if np.any(hi <= lo):
        raise WorldConfigError(f"world too small to spawn a body of radius {radius}")
    cand = lo + rng.random((_SPAWN_TRIES, 2)) * (hi - lo)
    edge = np.minimum.reduce(
        [cand[:, 0] - xmin, xmax - cand[:, 0], cand[:, 1] - ymin, ymax - cand[:, 1]]
    )
    ok = edge <= band
    ok &= disc_clearance_to_map(cand, np.full(len(cand), radius), smap) >= radius
    if len(radii):
        gap = np.hypot(
            cand[:, None, 0] - positions[None, :, 0],
            cand[:, None, 1] - positions[None, :, 1],
        )
        ok &= np.all(gap - radii[None, :] - radius >= radius, axis=1)
    good = np.flatnonzero(ok)
    if good.size == 0:
        raise WorldConfigError(f"no free spawn spot for radius {radius}")
    x, y = cand[good[0]]
    cx, cy = 0.5 * (xmin + xmax), 0.5 * (ymin + ymax)
    return float(x), float(y), math.atan2(cy - y, cx - x)


def _as_points(points: np.ndarray) -> np.ndarray:
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 2:
        raise InvalidInputError(f"points must have shape (K, 2), got {p.shape}")
    return p
