"""2-D LiDAR ray casting against bodies (discs) and the static map.

Ranges follow REP-117: +inf no return within range_max, -inf a return closer than
range_min, NaN an invalid (dropped-out) beam. The sensor sits at the body centre and
beam angles are relative to the body's yaw, counter-clockwise (REP-103).

Work is proportional to what each beam can hit: for every (robot, primitive) pair the
primitive's angular interval as seen from the robot (padded by ``_ANGLE_PAD``) selects the
beams to intersect, and only those (robot, beam, primitive) triples are evaluated, with the
same elementwise kernels as the brute-force :func:`cast_scans_dense` (robots x beams x
primitives), which is kept as the reference the fast path is tested and benchmarked against.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_world.errors import InvalidInputError, WorldConfigError
from sim_world.geometry import StaticMap

__all__ = ["LidarSpec", "cast_scans", "cast_scans_dense"]

_TWO_PI = 2.0 * math.pi
# |cross(direction, edge)| below this (relative to the edge length) means ray || segment
_PARALLEL_EPS = 1e-12
# beams within this angle (rad) outside a primitive's exact interval are still intersected;
# rounding moves a grazing hit by far less (< 1e-9 rad once _NEAR_REL below is excluded)
_ANGLE_PAD = 1e-6
# a sensor closer than this (times the world's coordinate scale) to a primitive (disc
# surface, segment line) has every beam intersected: its angular interval is ill-conditioned
_NEAR_REL = 1e-6
# noisy returns this many sigma beyond range_max are treated as never reading under it
_NOISE_SIGMAS = 12.0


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
    """Scan from every pose, intersecting each beam only with what its angle can hit.

    poses: (R, 3) [x m, y m, yaw rad] of the scanning robots.
    discs: (K, 3) [x, y, r] m of every body (robots and humans).
    self_index: (R,) int, index in ``discs`` of each scanning robot's own body (-1: none).
    rng: needed when noise_std > 0 or dropout > 0 (draws (R, B) normals, then (R, B) uniforms).
    Returns (R, B) float32 ranges in m with REP-117 special values.

    Equal to :func:`cast_scans_dense` except that primitives farther than range_max
    (+ 12 noise sigmas) are skipped: with noise_std = 0 the output is identical, with noise
    a skipped return would have needed a > 12 sigma draw to read under range_max.
    """
    p, d, idx = _checked(poses, spec, discs, self_index, rng)
    dx, dy = (v.ravel() for v in _directions(p, spec))
    out = np.full(dx.size, np.inf)
    cutoff = spec.range_max + _NOISE_SIGMAS * spec.noise_std
    scale = 1.0 + max(_max_abs(p[:, :2]), _max_abs(d[:, :2]), _max_abs(smap.circles[:, :2]),
                      _max_abs(smap.segments))
    tol = _NEAR_REL * scale
    rounds = np.vstack([d, smap.circles])
    own = np.zeros((p.shape[0], rounds.shape[0]), dtype=bool)
    rows = np.flatnonzero(idx >= 0)
    own[rows, idx[rows]] = True
    flats, ts = [], []
    if rounds.shape[0]:
        f, t = _pruned_discs(p, spec, dx, dy, rounds, ~own, cutoff, tol)
        flats.append(f)
        ts.append(t)
    if smap.segments.shape[0]:
        f, t = _pruned_segments(p, spec, dx, dy, smap.segments, cutoff, tol)
        flats.append(f)
        ts.append(t)
    if flats:
        np.minimum.at(out, np.concatenate(flats), np.concatenate(ts))
    return _sensor_model(out.reshape(p.shape[0], spec.beams), spec, rng)


def cast_scans_dense(
    poses: np.ndarray,
    spec: LidarSpec,
    discs: np.ndarray,
    self_index: np.ndarray,
    smap: StaticMap,
    rng: np.random.Generator | None,
) -> np.ndarray:
    """The brute-force reference: every beam against every primitive, (R, B, K) at once.

    Same arguments, result and rng use as :func:`cast_scans` (without its range pruning).
    """
    p, d, idx = _checked(poses, spec, discs, self_index, rng)
    dx, dy = _directions(p, spec)
    dxe, dye = dx[:, :, None], dy[:, :, None]
    ranges = np.full(dx.shape, np.inf)
    for prims, candidate in (
        (d, np.arange(d.shape[0])[None, :] != idx[:, None]),
        (smap.circles, np.ones((p.shape[0], smap.circles.shape[0]), dtype=bool)),
    ):
        if prims.shape[0]:
            relx = (prims[None, :, 0] - p[:, None, 0])[:, None, :]  # (R, 1, K)
            rely = (prims[None, :, 1] - p[:, None, 1])[:, None, :]
            c = relx * relx + rely * rely - prims[None, None, :, 2] ** 2
            t = np.where(candidate[:, None, :], _disc_t(dxe, dye, relx, rely, c), np.inf)
            ranges = np.minimum(ranges, t.min(axis=-1))
    segs = smap.segments
    if segs.shape[0]:
        ax = (segs[None, :, 0] - p[:, None, 0])[:, None, :]
        ay = (segs[None, :, 1] - p[:, None, 1])[:, None, :]
        ex, ey = (segs[:, 2] - segs[:, 0])[None, None, :], (segs[:, 3] - segs[:, 1])[None, None, :]
        t = _segment_t(dxe, dye, ax, ay, ex, ey, np.hypot(ex, ey))
        ranges = np.minimum(ranges, t.min(axis=-1))
    return _sensor_model(ranges, spec, rng)


def _checked(
    poses: np.ndarray,
    spec: LidarSpec,
    discs: np.ndarray,
    self_index: np.ndarray,
    rng: np.random.Generator | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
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
    return p, d, idx


def _directions(p: np.ndarray, spec: LidarSpec) -> tuple[np.ndarray, np.ndarray]:
    """(R, B) x and y components of every beam's unit direction in the world frame."""
    theta = p[:, 2:3] + spec.angles()[None, :]
    return np.cos(theta), np.sin(theta)


def _max_abs(a: np.ndarray) -> float:
    return float(np.abs(a).max()) if a.size else 0.0


def _disc_t(
    dx: np.ndarray, dy: np.ndarray, relx: np.ndarray, rely: np.ndarray, c: np.ndarray
) -> np.ndarray:
    """Entry distance along unit rays (dx, dy) into discs centred at rel from the origin.

    c = |rel|^2 - r^2 (< 0: origin inside, distance 0); inf where missed. Elementwise,
    broadcasting: the dense and the pruned paths share it, so they agree bit for bit.
    """
    b = dx * relx + dy * rely  # projection of the centre on the ray
    disc = b * b - c
    hit = (disc >= 0.0) & (b >= 0.0)
    t = b - np.sqrt(np.where(hit, disc, 0.0))
    return np.where(c <= 0.0, 0.0, np.where(hit, np.maximum(t, 0.0), np.inf))


def _segment_t(
    dx: np.ndarray,
    dy: np.ndarray,
    ax: np.ndarray,
    ay: np.ndarray,
    ex: np.ndarray,
    ey: np.ndarray,
    elen: np.ndarray,
) -> np.ndarray:
    """Intersection distance of unit rays (dx, dy) with segments a + s e (a from the origin).

    Solves o + t d = a + s e by Cramer's rule; a ray collinear with a segment hits the
    nearer end (or 0 when the origin lies on it); inf where missed. Elementwise.
    """
    denom = dx * ey - dy * ex  # cross(d, e)
    num_t = ax * ey - ay * ex  # cross(a, e)
    num_s = ax * dy - ay * dx  # cross(a, d)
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
    return np.where(collinear, t_col, t_cross)


def _pruned_discs(
    p: np.ndarray,
    spec: LidarSpec,
    dx: np.ndarray,
    dy: np.ndarray,
    discs: np.ndarray,
    candidate: np.ndarray,
    cutoff: float,
    tol: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Flat (robot * B + beam) indices and entry distances of the rays that can hit a disc.

    p (R, 3), dx/dy (R * B,) flat, discs (K, 3) [x, y, r], candidate (R, K) -> (T,), (T,).
    """
    relx = discs[None, :, 0] - p[:, None, 0]  # (R, K)
    rely = discs[None, :, 1] - p[:, None, 1]
    dist = np.hypot(relx, rely)
    r = np.broadcast_to(discs[None, :, 2], dist.shape)
    ri, ki = np.nonzero(candidate & (dist - r <= cutoff + tol))
    relx, rely, dist, r = relx[ri, ki], rely[ri, ki], dist[ri, ki], r[ri, ki]
    near = dist <= r + tol  # inside or on the rim: every beam
    half = np.arcsin(np.minimum(r / np.where(near, np.inf, dist), 1.0))
    start = np.arctan2(rely, relx) - half
    flat, counts = _beam_runs(p[ri, 2], spec, start, 2.0 * half, near, ri)
    c = relx * relx + rely * rely - r**2
    t = _disc_t(dx[flat], dy[flat], _spread(relx, counts), _spread(rely, counts),
                _spread(c, counts))
    return flat, t


def _pruned_segments(
    p: np.ndarray,
    spec: LidarSpec,
    dx: np.ndarray,
    dy: np.ndarray,
    segs: np.ndarray,
    cutoff: float,
    tol: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Flat indices and intersection distances of the rays that can hit a segment (S, 4)."""
    ax = segs[None, :, 0] - p[:, None, 0]  # (R, S)
    ay = segs[None, :, 1] - p[:, None, 1]
    ex = np.broadcast_to(segs[None, :, 2] - segs[None, :, 0], ax.shape)
    ey = np.broadcast_to(segs[None, :, 3] - segs[None, :, 1], ax.shape)
    e2 = ex * ex + ey * ey  # > 0: make_static_map refuses zero-length segments
    u = np.clip(-(ax * ex + ay * ey) / e2, 0.0, 1.0)
    ri, si = np.nonzero(np.hypot(ax + u * ex, ay + u * ey) <= cutoff + tol)
    ax, ay, ex, ey = ax[ri, si], ay[ri, si], ex[ri, si], ey[ri, si]
    elen = np.hypot(ex, ey)
    bx, by = ax + ex, ay + ey  # far end from the origin
    num_t = ax * ey - ay * ex  # cross(a, e): per pair, the same for every beam
    near = np.abs(num_t) <= tol * elen  # origin on (or by) the segment's line
    a1 = np.arctan2(ay, ax)
    sweep = np.arctan2(ax * by - ay * bx, ax * bx + ay * by)  # signed angle end 1 -> end 2
    start = np.where(sweep >= 0.0, a1, a1 + sweep)
    width = np.abs(sweep)
    far = np.flatnonzero(~near)
    flat, n = _beam_runs(p[ri[far], 2], spec, start[far], width[far], near[far], ri[far])
    t = _crossing_t(
        dx[flat], dy[flat], *(_spread(v[far], n) for v in (ax, ay, ex, ey, elen, num_t))
    )
    if far.size == near.size:
        return flat, t
    # the full kernel (collinear rays) only where the sensor is on a segment's line
    cl = np.flatnonzero(near)
    f2, n = _beam_runs(p[ri[cl], 2], spec, start[cl], width[cl], near[cl], ri[cl])
    t2 = _segment_t(dx[f2], dy[f2], *(_spread(v[cl], n) for v in (ax, ay, ex, ey, elen)))
    return np.concatenate([flat, f2]), np.concatenate([t, t2])


def _crossing_t(
    dx: np.ndarray,
    dy: np.ndarray,
    ax: np.ndarray,
    ay: np.ndarray,
    ex: np.ndarray,
    ey: np.ndarray,
    elen: np.ndarray,
    num_t: np.ndarray,
) -> np.ndarray:
    """:func:`_segment_t` for a sensor off the segment's line by more than ``_NEAR_REL``.

    There ``collinear`` is always False (it needs the sensor within 1e-9 of the line), so
    this is the crossing branch alone, with cross(a, e) precomputed per pair: same bits
    (where a ray is not parallel, ``safe`` is ``denom``, so dividing by ``denom`` is equal).
    """
    denom = dx * ey
    denom -= dy * ex
    num_s = ax * dy
    num_s -= ay * dx
    crossing = np.abs(denom) > _PARALLEL_EPS * elen
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        t = np.divide(num_t, denom, out=num_t)
        s = np.divide(num_s, denom, out=num_s)
    crossing &= t >= 0.0
    crossing &= s >= 0.0
    crossing &= s <= 1.0
    t[~crossing] = np.inf
    return t


def _spread(values: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Per-pair values (P,) onto the triples of :func:`_beam_runs` (two pieces per pair)."""
    return np.repeat(np.concatenate([values, values]), counts)


def _beam_runs(
    yaw: np.ndarray,
    spec: LidarSpec,
    start: np.ndarray,
    width: np.ndarray,
    every: np.ndarray,
    robot: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Expand angular intervals into runs of (robot, beam) triples.

    Per pair (P,): the robot's yaw, interval [start, start + width] (rad, world frame,
    width < 2 pi), ``every`` (True: all beams), the robot index. Returns the flat index
    robot * B + beam of every beam whose angle lies in the padded interval, and the run
    lengths (2P,): each pair's run, then each pair's wrapped-around piece past beam B - 1.
    """
    beams = spec.beams
    inc = spec.angle_increment
    if inc <= 0.0:  # a single beam: no interval arithmetic
        every = np.ones_like(every)
        inc = 1.0
    off = np.mod(start - yaw - (spec.angle_min + _ANGLE_PAD), _TWO_PI)  # [0, 2 pi)
    end = off + width + 2.0 * _ANGLE_PAD
    lo = np.ceil(np.concatenate([off, off - _TWO_PI]) / inc)
    hi = np.floor(np.concatenate([end, end - _TWO_PI]) / inc)
    np.maximum(lo, 0.0, out=lo)
    np.minimum(hi, beams - 1.0, out=hi)
    if every.any():
        all_idx = np.flatnonzero(every)
        lo[all_idx], hi[all_idx] = 0.0, beams - 1.0
        hi[all_idx + every.size] = -1.0
    counts = np.maximum(hi - lo + 1.0, 0.0).astype(np.int64)
    ends = np.cumsum(counts)
    total = int(ends[-1]) if ends.size else 0
    base = np.concatenate([robot, robot]) * beams + lo.astype(np.int64) - (ends - counts)
    return np.repeat(base, counts) + np.arange(total), counts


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
