"""The pruned LiDAR path against the brute-force one it replaced, bit for bit.

``_old_cast`` is the robots x beams x primitives implementation as it stood before the
pruning (verbatim kernels), so the fast path is compared with code it shares nothing with
but the sensor model. Worlds are built to stress the pruning: sensors on walls and wall
lines, beams exactly along walls, sensors inside or on the rim of discs, grazing beams,
partial fields of view, a single beam, and primitives just beyond range_max.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_world.geometry import StaticMap, make_static_map
from sim_world.lidar.cast import _sensor_model, cast_scans, cast_scans_dense
from sim_world.lidar.spec import LidarSpec

_PARALLEL_EPS = 1e-12


def _old_cast(poses, spec, discs, self_index, smap, rng):
    p = np.asarray(poses, dtype=np.float64)
    d = np.asarray(discs, dtype=np.float64).reshape(-1, 3)
    idx = np.asarray(self_index, dtype=np.int64).reshape(-1)
    origins = p[:, :2]
    theta = p[:, 2:3] + spec.angles()[None, :]
    directions = np.stack([np.cos(theta), np.sin(theta)], axis=-1)
    disc_mask = np.arange(d.shape[0])[None, :] != idx[:, None]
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



def _beam_along(spec: LidarSpec, direction: float, k: int) -> float:
    """A yaw that makes beam k point (to rounding) along ``direction``."""
    return direction - spec.angle_min - k * spec.angle_increment


def _world(rng: np.random.Generator):
    """Robots, other bodies and a map with deliberate degeneracies (see the module doc)."""
    beams = int(rng.choice([1, 4, 7, 90, 360, 361]))
    fov = float(rng.choice([2 * math.pi, math.pi, 0.3, 4.0]))
    range_max = float(rng.choice([1.0, 3.0, 50.0]))
    spec = LidarSpec(beams=beams, range_min=0.0, range_max=range_max, fov=fov)
    grid = rng.integers(-6, 7, (int(rng.integers(0, 5)), 4)) * 0.5  # axis-aligned or diagonal
    grid = grid[np.hypot(grid[:, 2] - grid[:, 0], grid[:, 3] - grid[:, 1]) > 0]
    free = rng.uniform(-3, 3, (int(rng.integers(0, 3)), 4))
    segs = np.vstack([grid, free]).reshape(-1, 4)
    circles = np.column_stack([rng.uniform(-3, 3, (2, 2)), rng.uniform(0.01, 0.6, 2)])
    smap = make_static_map((-3.5, -3.5, 3.5, 3.5), bool(rng.integers(0, 2)),
                           circles.tolist(), segs.tolist())
    n_bodies = int(rng.integers(1, 9))
    discs = np.column_stack([rng.uniform(-3, 3, (n_bodies, 2)), rng.uniform(0.02, 0.5, n_bodies)])
    n_scan = int(rng.integers(1, n_bodies + 1))
    poses = np.column_stack([discs[:n_scan, :2], rng.uniform(-math.pi, math.pi, n_scan)])
    for r in range(n_scan):
        kind = int(rng.integers(0, 6))
        s = smap.segments[int(rng.integers(0, len(smap.segments)))] if len(smap.segments) else None
        if kind == 1 and s is not None:  # on the segment (an end or inside)
            u = float(rng.choice([0.0, 1.0, 0.5, rng.uniform()]))
            poses[r, :2] = s[:2] + u * (s[2:] - s[:2])
        elif kind == 2 and s is not None:  # on its line beyond an end, a beam along it
            poses[r, :2] = s[:2] - float(rng.uniform(0.1, 1.0)) * (s[2:] - s[:2])
            k = int(rng.integers(0, beams))
            poses[r, 2] = _beam_along(spec, math.atan2(s[3] - s[1], s[2] - s[0]), k)
        elif kind == 3:  # inside, on the rim of, or grazing another disc
            j = int(rng.integers(0, n_bodies))
            gap = float(rng.choice([0.0, -0.5, 1e-9, 0.3])) * discs[j, 2]
            ang = rng.uniform(-math.pi, math.pi)
            poses[r, :2] = discs[j, :2] + (discs[j, 2] + gap) * np.array([math.cos(ang),
                                                                          math.sin(ang)])
            if gap > 0 and beams > 1:
                dist = discs[j, 2] + gap
                tangent = ang + math.pi + math.asin(discs[j, 2] / dist)
                poses[r, 2] = _beam_along(spec, tangent, int(rng.integers(0, beams)))
        elif kind == 4:  # axis-aligned yaw: beams exactly parallel to grid walls
            poses[r, 2] = float(rng.choice([0.0, math.pi / 2, -math.pi, math.pi / 4]))
        discs[r, :2] = poses[r, :2]
    self_index = np.where(rng.random(n_scan) < 0.9, np.arange(n_scan), -1)
    return poses, spec, discs, self_index, smap


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=True)


@settings(max_examples=300, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_pruned_equals_brute_force_bit_for_bit(seed: int):
    poses, spec, discs, self_index, smap = _world(np.random.default_rng(seed))
    old = _old_cast(poses, spec, discs, self_index, smap, None)
    assert _same(cast_scans(poses, spec, discs, self_index, smap, None), old)
    assert _same(cast_scans_dense(poses, spec, discs, self_index, smap, None), old)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_noise_and_dropout_draw_the_same_numbers(seed: int):
    poses, spec, discs, self_index, smap = _world(np.random.default_rng(seed))
    noisy = LidarSpec(spec.beams, 0.05, spec.range_max, spec.fov, noise_std=0.01, dropout=0.1)
    old = _old_cast(poses, noisy, discs, self_index, smap, np.random.default_rng(seed))
    new = cast_scans(poses, noisy, discs, self_index, smap, np.random.default_rng(seed))
    assert _same(new, old)


def _crowd(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, StaticMap]:
    """n robots of radius 0.105 m on a jittered grid in a walled square with pillars."""
    side = math.ceil(math.sqrt(n))
    g = (np.stack(np.meshgrid(np.arange(side), np.arange(side)), -1).reshape(-1, 2)[:n]
         - (side - 1) / 2) * 0.6
    pos = g + rng.uniform(-0.1, 0.1, g.shape)
    half = 0.3 * side + 1.0
    smap = make_static_map((-half, -half, half, half), True,
                           [(0.3 * side + 0.5, 0.0, 0.2)], [(-0.5, half - 0.4, 0.5, half - 0.4)])
    poses = np.column_stack([pos, rng.uniform(-math.pi, math.pi, n)])
    return poses, np.column_stack([pos, np.full(n, 0.105)]), smap


def test_a_dense_crowd_with_short_range_equals_brute_force():
    rng = np.random.default_rng(3)
    poses, discs, smap = _crowd(64, rng)
    for range_max in (0.5, 2.0, 8.0):  # short ranges exercise the distance pruning
        spec = LidarSpec(beams=360, range_min=0.16, range_max=range_max)
        got = cast_scans(poses, spec, discs, np.arange(64), smap, None)
        assert _same(got, _old_cast(poses, spec, discs, np.arange(64), smap, None))
