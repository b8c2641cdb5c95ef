"""The pruned LiDAR path against the brute-force cast, value for value.

``cast_scans_dense`` intersects every beam with every primitive (robots x beams x
primitives at once); ``cast_scans`` intersects only the beams whose angle can reach a
primitive within range. Both are checked for geometry against ray marching in
test_sim_lidar.py; here worlds are built to stress the pruning: sensors on walls and wall
lines, beams exactly along walls, sensors inside or on the rim of discs, grazing beams,
partial fields of view, a single beam, and primitives just beyond range_max. A kept
:class:`ScanGeometry` built for another map must not be used.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_world.geometry import StaticMap, make_static_map
from sim_world.lidar.cast import cast_scans, cast_scans_dense
from sim_world.lidar.spec import LidarSpec, ScanGeometry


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
def test_pruned_equals_brute_force(seed: int):
    poses, spec, discs, self_index, smap = _world(np.random.default_rng(seed))
    dense = cast_scans_dense(poses, spec, discs, self_index, smap, None)
    assert _same(cast_scans(poses, spec, discs, self_index, smap, None), dense)
    # and one robot at a time (a world scanning robots as they come due)
    for r in range(poses.shape[0]):
        one = cast_scans(poses[r:r + 1], spec, discs, self_index[r:r + 1], smap, None)
        assert _same(one, dense[r:r + 1])


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_noise_and_dropout_draw_the_same_numbers(seed: int):
    poses, spec, discs, self_index, smap = _world(np.random.default_rng(seed))
    noisy = LidarSpec(spec.beams, 0.05, spec.range_max, spec.fov, noise_std=0.01, dropout=0.1)
    dense = cast_scans_dense(poses, noisy, discs, self_index, smap, np.random.default_rng(seed))
    pruned = cast_scans(poses, noisy, discs, self_index, smap, np.random.default_rng(seed))
    assert _same(pruned, dense)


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
        assert _same(got, cast_scans_dense(poses, spec, discs, np.arange(64), smap, None))


def test_a_kept_geometry_is_rebuilt_for_another_map():
    """A ScanGeometry built for one map is not used for another (cast_scans rebuilds it)."""
    spec = LidarSpec(beams=8, range_min=0.0, range_max=5.0)
    open_map = make_static_map((-2, -2, 2, 2), False, [], [])
    walled = make_static_map((-2, -2, 2, 2), True, [], [])
    pose, disc = np.zeros((1, 3)), np.array([[0.0, 0.0, 0.1]])
    stale = ScanGeometry.build(spec, open_map)
    assert not stale.fits(spec, walled)
    got = cast_scans(pose, spec, disc, np.array([0]), walled, None, stale)
    assert np.all(np.isfinite(got))  # the walls are seen
    assert np.all(np.isinf(cast_scans(pose, spec, disc, np.array([0]), open_map, None, stale)))
