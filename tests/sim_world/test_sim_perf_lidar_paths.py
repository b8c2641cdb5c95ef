"""The two ways of finding the triples to evaluate give the same ranges, byte for byte.

``pruned_ranges`` works the (robot, primitive) pairs and beam runs out in Python floats for
few pairs and as arrays for many; test_sim_perf_lidar.py compares ``cast_scans`` (whichever
path it takes) with the old brute-force kernels by value. Here both paths are forced on the
same degenerate worlds and compared as bytes (signed zeros and all), before the sensor
model, so a difference in which triples are evaluated or in their order would show.
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_world.geometry import make_static_map
from sim_world.lidar.cast import cast_scans
from sim_world.lidar.prune import pruned_ranges
from sim_world.lidar.spec import LidarSpec, ScanGeometry


def _world(rng: np.random.Generator):
    """Robots on walls, on wall lines, inside discs, grazing; 1..361 beams, partial fields."""
    beams = int(rng.choice([1, 3, 90, 360, 361]))
    fov = float(rng.choice([2 * math.pi, math.pi, 0.3]))
    spec = LidarSpec(beams=beams, range_min=0.0, range_max=float(rng.choice([1.0, 3.0, 50.0])),
                     fov=fov)
    grid = rng.integers(-6, 7, (int(rng.integers(0, 5)), 4)) * 0.5
    grid = grid[np.hypot(grid[:, 2] - grid[:, 0], grid[:, 3] - grid[:, 1]) > 0]
    circles = np.column_stack([rng.uniform(-3, 3, (2, 2)), rng.uniform(0.01, 0.6, 2)])
    smap = make_static_map((-3.5, -3.5, 3.5, 3.5), bool(rng.integers(0, 2)),
                           circles.tolist(), grid.reshape(-1, 4).tolist())
    n = int(rng.integers(1, 12))
    discs = np.column_stack([rng.uniform(-3, 3, (n, 2)), rng.uniform(0.02, 0.5, n)])
    n_scan = int(rng.integers(1, n + 1))
    poses = np.column_stack([discs[:n_scan, :2], rng.uniform(-math.pi, math.pi, n_scan)])
    for r in range(n_scan):
        kind = int(rng.integers(0, 4))
        if kind == 1 and len(smap.segments):  # on a segment or on its line
            s = smap.segments[int(rng.integers(0, len(smap.segments)))]
            u = float(rng.choice([0.0, 0.5, 1.0, -0.5, 1.5]))
            poses[r, :2] = s[:2] + u * (s[2:] - s[:2])
            poses[r, 2] = math.atan2(s[3] - s[1], s[2] - s[0]) - spec.angle_min
        elif kind == 2:  # inside or on the rim of another body
            j = int(rng.integers(0, n))
            poses[r, :2] = discs[j, :2] + float(rng.choice([0.0, 0.5, 1.0])) * discs[j, 2]
        elif kind == 3:
            poses[r, 2] = float(rng.choice([0.0, math.pi / 2, -math.pi]))
        discs[r, :2] = poses[r, :2]
    self_index = np.where(rng.random(n_scan) < 0.8, np.arange(n_scan), -1)
    return poses, spec, discs, self_index, smap


@settings(max_examples=200, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_python_and_array_paths_give_the_same_bytes(seed: int):
    poses, spec, discs, self_index, smap = _world(np.random.default_rng(seed))
    geo = ScanGeometry.build(spec, smap)
    few = pruned_ranges(poses, discs, self_index, geo, few=True)
    many = pruned_ranges(poses, discs, self_index, geo, few=False)
    assert few.dtype == many.dtype and few.shape == many.shape
    assert few.tobytes() == many.tobytes()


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
