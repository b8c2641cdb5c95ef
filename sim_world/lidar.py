"""2-D LiDAR ray casting against bodies (discs) and the static map.

Ranges follow REP-117: +inf no return within range_max, -inf a return closer than
range_min, NaN an invalid (dropped-out) beam. The sensor sits at the body centre and
beam angles are relative to the body's yaw, counter-clockwise (REP-103).

Casting is whole-array: robots x beams x primitives. Each primitive kind has its own kernel
``(origins, directions, primitives, candidate mask) -> (R, B) ranges``, so pruning primitives
by angular interval later only changes how the candidate mask is built.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_world.errors import InvalidInputError, WorldConfigError
from sim_world.geometry import StaticMap

__all__ = ["LidarSpec", "cast_scans"]

_TWO_PI = 2.0 * math.pi
# |cross(direction, edge)| below this (relative to the edge length) means ray || segment
_PARALLEL_EPS = 1e-12


@dataclass(frozen=True)
class LidarSpec:
    """Beam layout and sensor model.

    beams: number of beams >= 1; range_min, range_max: m, 0 <= range_min < range_max;
    fov: rad in (0, 2 pi]; noise_std: m, Gaussian noise on returns; dropout: probability
    that a beam reads NaN.
    """

    beams: int
    range_min: float
    range_max: float
    fov: float = _TWO_PI
    noise_std: float = 0.0
    dropout: float = 0.0

    def __post_init__(self) -> None:
        if isinstance(self.beams, bool) or not isinstance(self.beams, int) or self.beams < 1:
            raise WorldConfigError(f"lidar beams must be an integer >= 1, got {self.beams!r}")
        if not (math.isfinite(self.range_min) and math.isfinite(self.range_max)):
            raise WorldConfigError("lidar range_min and range_max must be finite")
        if not 0.0 <= self.range_min < self.range_max:
            raise WorldConfigError(
                f"lidar needs 0 <= range_min < range_max, got {self.range_min}, {self.range_max}"
            )
        if not (math.isfinite(self.fov) and 0.0 < self.fov <= _TWO_PI + 1e-9):
            raise WorldConfigError(f"lidar fov must be in (0, 2 pi], got {self.fov}")
        if not (math.isfinite(self.noise_std) and self.noise_std >= 0.0):
            raise WorldConfigError(f"lidar noise_std must be >= 0, got {self.noise_std}")
        if not (math.isfinite(self.dropout) and 0.0 <= self.dropout <= 1.0):
            raise WorldConfigError(f"lidar dropout must be in [0, 1], got {self.dropout}")

    @property
    def full_turn(self) -> bool:
        return self.fov >= _TWO_PI - 1e-9

    @property
    def angle_min(self) -> float:
        """rad, first beam relative to the body's x axis."""
        return -math.pi if self.full_turn else -0.5 * self.fov

    @property
    def angle_increment(self) -> float:
        """rad between beams; a full turn does not repeat the first beam."""
        if self.full_turn:
            return _TWO_PI / self.beams
        return self.fov / (self.beams - 1) if self.beams > 1 else 0.0

    @property
    def angle_max(self) -> float:
        return self.angle_min + (self.beams - 1) * self.angle_increment

    def angles(self) -> np.ndarray:
        """(B,) beam angles in rad relative to the body's yaw."""
        return self.angle_min + np.arange(self.beams, dtype=np.float64) * self.angle_increment


def cast_scans(
    poses: np.ndarray,
    spec: LidarSpec,
    discs: np.ndarray,
    self_index: np.ndarray,
    smap: StaticMap,
    rng: np.random.Generator | None,
) -> np.ndarray:
    """Scan from every pose.

    poses: (R, 3) [x m, y m, yaw rad] of the scanning robots.
    discs: (K, 3) [x, y, r] m of every body (robots and humans).
    self_index: (R,) int, index in ``discs`` of each scanning robot's own body (-1: none).
    rng: needed when noise_std > 0 or dropout > 0 (draws (R, B) normals, then (R, B) uniforms).
    Returns (R, B) float32 ranges in m with REP-117 special values.
    """
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or not np.all(np.isfinite(p)):
        raise InvalidInputError(f"poses must be finite with shape (R, 3), got {p.shape}")
    d = np.asarray(discs, dtype=np.float64).reshape(-1, 3)
    idx = np.asarray(self_index, dtype=np.int64).reshape(-1)
    if idx.shape[0] != p.shape[0]:
        raise InvalidInputError(f"self_index has {idx.shape[0]} entries for {p.shape[0]} poses")
    if np.any((idx < -1) | (idx >= d.shape[0])):
        raise InvalidInputError("self_index entries must be -1 or an index into discs")
    if (spec.noise_std > 0.0 or spec.dropout > 0.0) and rng is None:
        raise InvalidInputError("a noisy or dropping lidar needs an rng")

    origins = p[:, :2]
    theta = p[:, 2:3] + spec.angles()[None, :]
    directions = np.stack([np.cos(theta), np.sin(theta)], axis=-1)  # (R, B, 2)

    disc_mask = np.arange(d.shape[0])[None, :] != idx[:, None]  # (R, K) candidates
    ranges = _ray_disc_ranges(origins, directions, d, disc_mask)
    circles = smap.circles
    if circles.shape[0]:
        all_circles = np.ones((p.shape[0], circles.shape[0]), dtype=bool)
        ranges = np.minimum(ranges, _ray_disc_ranges(origins, directions, circles, all_circles))
    segs = smap.segments
    if segs.shape[0]:
        all_segs = np.ones((p.shape[0], segs.shape[0]), dtype=bool)
        ranges = np.minimum(ranges, _ray_segment_ranges(origins, directions, segs, all_segs))
    return _sensor_model(ranges, spec, rng)


def _ray_disc_ranges(
    origins: np.ndarray, directions: np.ndarray, discs: np.ndarray, candidate: np.ndarray
) -> np.ndarray:
    """Nearest entry distance of each ray into any candidate disc; 0 if the origin is inside.

    origins (R, 2), directions (R, B, 2) unit, discs (K, 3), candidate (R, K) bool -> (R, B).
    """
    r_count, b_count = directions.shape[:2]
    if discs.shape[0] == 0:
        return np.full((r_count, b_count), np.inf)
    rel = discs[None, :, :2] - origins[:, None, :]  # (R, K, 2)
    c = np.sum(rel * rel, axis=-1) - discs[None, :, 2] ** 2  # (R, K) < 0: origin inside
    b = np.einsum("rbi,rki->rbk", directions, rel)  # (R, B, K) projection of centre on ray
    disc = b * b - c[:, None, :]
    hit = (disc >= 0.0) & (b >= 0.0)
    t = b - np.sqrt(np.where(hit, disc, 0.0))
    inside = (c <= 0.0)[:, None, :]
    t = np.where(inside, 0.0, np.where(hit, np.maximum(t, 0.0), np.inf))
    t = np.where(candidate[:, None, :], t, np.inf)
    return t.min(axis=-1)


def _ray_segment_ranges(
    origins: np.ndarray, directions: np.ndarray, segments: np.ndarray, candidate: np.ndarray
) -> np.ndarray:
    """Nearest intersection distance of each ray with any candidate segment.

    origins (R, 2), directions (R, B, 2) unit, segments (S, 4), candidate (R, S) -> (R, B).
    Solves o + t d = a + s e by Cramer's rule; a ray collinear with a segment hits the
    nearer end (or 0 when the origin lies on it).
    """
    a = segments[None, :, 0:2] - origins[:, None, :]  # (R, S, 2) segment start from origin
    e = segments[:, 2:4] - segments[:, 0:2]  # (S, 2)
    dx, dy = directions[..., 0:1], directions[..., 1:2]  # (R, B, 1)
    ax, ay = a[:, None, :, 0], a[:, None, :, 1]  # (R, 1, S)
    ex, ey = e[None, None, :, 0], e[None, None, :, 1]  # (1, 1, S)
    denom = dx * ey - dy * ex  # cross(d, e), (R, B, S)
    num_t = ax * ey - ay * ex  # cross(a, e)
    num_s = ax * dy - ay * dx  # cross(a, d)
    elen = np.hypot(ex, ey)
    parallel = np.abs(denom) <= _PARALLEL_EPS * elen
    safe = np.where(parallel, 1.0, denom)
    t = num_t / safe
    s = num_s / safe
    crossing = ~parallel & (t >= 0.0) & (s >= 0.0) & (s <= 1.0)
    t_cross = np.where(crossing, t, np.inf)
    # collinear: origin on the segment's line; distances to both ends along the ray
    collinear = parallel & (np.abs(num_s) <= 1e-9 * np.maximum(elen, 1.0))
    t1 = dx * ax + dy * ay
    t2 = t1 + dx * ex + dy * ey
    t_col = np.where(
        t1 * t2 <= 0.0, 0.0, np.where((t1 > 0.0) & (t2 > 0.0), np.minimum(t1, t2), np.inf)
    )
    t_all = np.where(collinear, t_col, t_cross)
    t_all = np.where(candidate[:, None, :], t_all, np.inf)
    return t_all.min(axis=-1)


def _sensor_model(
    true_ranges: np.ndarray, spec: LidarSpec, rng: np.random.Generator | None
) -> np.ndarray:
    """Noise, REP-117 classification and dropout; (R, B) float64 -> float32.

    Classification uses the measured (noisy) value, as a real sensor would; noise is
    clamped at zero so it never produces a negative range.
    """
    measured = true_ranges.copy()
    if spec.noise_std > 0.0 and rng is not None:
        noise = rng.normal(0.0, spec.noise_std, size=measured.shape)
        finite = np.isfinite(measured)
        measured[finite] = np.maximum(measured[finite] + noise[finite], 0.0)
    out = np.where(measured > spec.range_max, np.inf, measured)
    out = np.where(out < spec.range_min, -np.inf, out)
    if spec.dropout > 0.0 and rng is not None:
        out = np.where(rng.random(size=out.shape) < spec.dropout, np.nan, out)
    return out.astype(np.float32)
