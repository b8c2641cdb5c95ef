"""LiDAR casting against brute-force ray marching, plus REP-117 values and the noise model."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_world.errors import InvalidInputError, WorldConfigError
from sim_world.geometry import StaticMap, make_static_map
from sim_world.lidar.cast import cast_scans
from sim_world.lidar.spec import LidarSpec

STEP = 1e-3  # march step, m


def _orient(ax, ay, bx, by, cx, cy):
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


def march(origin, angle, discs, smap: StaticMap, limit: float) -> float:
    """First distance along the ray, in 1 mm steps, that is inside a disc or has just crossed
    a wall (walls are zero-thick, so a point test cannot see them; a step crossing one can).
    Returns +inf when nothing is met within ``limit``."""
    t = np.arange(0.0, limit + 2 * STEP, STEP)
    px = origin[0] + t * math.cos(angle)
    py = origin[1] + t * math.sin(angle)
    hit = np.zeros(t.shape, dtype=bool)
    for x, y, r in np.vstack([discs.reshape(-1, 3), smap.circles]):
        hit |= (px - x) ** 2 + (py - y) ** 2 <= r * r
    for x1, y1, x2, y2 in smap.segments:
        # step k-1 -> k properly crosses or touches the wall: orientation tests
        a0 = _orient(x1, y1, x2, y2, px[:-1], py[:-1])
        a1 = _orient(x1, y1, x2, y2, px[1:], py[1:])
        b0 = _orient(px[:-1], py[:-1], px[1:], py[1:], x1, y1)
        b1 = _orient(px[:-1], py[:-1], px[1:], py[1:], x2, y2)
        crossed = (a0 * a1 <= 0) & (b0 * b1 <= 0)
        hit[1:] |= crossed
    k = np.flatnonzero(hit)
    return float(t[k[0]]) if k.size else math.inf


def random_world(rng: np.random.Generator):
    n_disc = int(rng.integers(1, 6))
    discs = np.column_stack([rng.uniform(-2.5, 2.5, (n_disc, 2)), rng.uniform(0.05, 0.5, n_disc)])
    circles = np.column_stack([rng.uniform(-2.5, 2.5, (2, 2)), rng.uniform(0.05, 0.4, 2)])
    segs = rng.uniform(-2.5, 2.5, (int(rng.integers(0, 4)), 4))
    smap = make_static_map(
        (-3, -3, 3, 3), bool(rng.integers(0, 2)), circles.tolist(), segs.tolist()
    )
    return discs, smap


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_cast_matches_ray_marching(seed: int):
    rng = np.random.default_rng(seed)
    discs, smap = random_world(rng)
    # the first two discs scan; the rest are other bodies (sometimes overlapping the sensor)
    n_scan = min(2, discs.shape[0])
    poses = np.column_stack([discs[:n_scan, :2], rng.uniform(-math.pi, math.pi, n_scan)])
    self_index = np.arange(n_scan)
    spec = LidarSpec(beams=48, range_min=0.0, range_max=4.0)
    got = cast_scans(poses, spec, discs, self_index, smap, None)
    assert got.dtype == np.float32 and got.shape == (n_scan, 48)
    for r in range(n_scan):
        others = np.delete(discs, r, axis=0)
        for b, ang in enumerate(spec.angles()):
            ref = march(poses[r, :2], poses[r, 2] + ang, others, smap, spec.range_max)
            val = float(got[r, b])
            if math.isinf(val):
                assert val > 0 and ref > spec.range_max, (r, b, ref)
            else:
                # exact entry lies within the march step before the first marched hit
                assert ref - STEP - 1e-6 <= val <= ref + 1e-6, (r, b, val, ref)


def empty_map() -> StaticMap:
    return make_static_map((-10, -10, 10, 10), False, [], [])


def one_beam() -> LidarSpec:
    return LidarSpec(beams=1, range_min=0.1, range_max=5.0, fov=1e-3)


def test_angles_layout():
    full = LidarSpec(beams=360, range_min=0.1, range_max=8.0)
    assert full.angle_min == -math.pi
    assert full.angle_increment == pytest.approx(2 * math.pi / 360)
    assert full.angle_max == pytest.approx(math.pi - 2 * math.pi / 360)
    assert full.angles().shape == (360,)
    part = LidarSpec(beams=5, range_min=0.1, range_max=8.0, fov=math.pi)
    assert np.allclose(part.angles(), [-math.pi / 2, -math.pi / 4, 0, math.pi / 4, math.pi / 2])
    assert part.angle_max == pytest.approx(math.pi / 2)


def test_nearest_hit_wins_occlusion():
    discs = np.array([[0.0, 0.0, 0.1], [3.0, 0.0, 0.2], [1.5, 0.0, 0.3]])
    smap = make_static_map((-10, -10, 10, 10), False, [], [(2.0, -1.0, 2.0, 1.0)])
    got = cast_scans(np.array([[0.0, 0.0, 0.0]]), one_beam(), discs, np.array([0]), smap, None)
    assert got[0, 0] == pytest.approx(1.2, abs=1e-6)
    # without the near disc the wall occludes the far disc
    got = cast_scans(np.array([[0.0, 0.0, 0.0]]), one_beam(), discs[:2], np.array([0]), smap, None)
    assert got[0, 0] == pytest.approx(2.0, abs=1e-6)


def test_self_exclusion():
    discs = np.array([[0.0, 0.0, 0.3], [1.0, 0.0, 0.2]])
    spec = LidarSpec(beams=8, range_min=0.05, range_max=5.0)
    own = cast_scans(np.array([[0.0, 0.0, 0.0]]), spec, discs, np.array([0]), empty_map(), None)
    assert own[0, 4] == pytest.approx(0.8, abs=1e-6)  # beam 4 points along +x
    assert np.all(np.isposinf(np.delete(own[0], 4)))
    # not excluding its own body: the sensor is inside a disc, every beam is too close
    inside = cast_scans(np.array([[0.0, 0.0, 0.0]]), spec, discs, np.array([-1]), empty_map(), None)
    assert np.all(np.isneginf(inside))


def test_rep117_values():
    spec = LidarSpec(beams=4, range_min=0.2, range_max=3.0)
    smap = make_static_map((-10, -10, 10, 10), False, [(0.15, 0.0, 0.01)], [(0.0, 2.0, 1.0, 2.0)])
    got = cast_scans(
        np.array([[0.0, 0.0, 0.0]]), spec, np.empty((0, 3)), np.array([-1]), smap, None
    )
    # beams at -pi, -pi/2, 0, pi/2: nothing, nothing, too close (0.14 m), wall at 2 m
    assert np.isposinf(got[0, 0]) and np.isposinf(got[0, 1])
    assert np.isneginf(got[0, 2])
    assert got[0, 3] == pytest.approx(2.0)
    far = cast_scans(
        np.array([[0.0, -1.5, 0.0]]), spec, np.empty((0, 3)), np.array([-1]), smap, None
    )
    assert np.isposinf(far[0, 3])  # wall 3.5 m away, beyond range_max


def test_sensor_on_a_wall_and_collinear_ray():
    smap = make_static_map((-10, -10, 10, 10), False, [], [(1.0, 0.0, 3.0, 0.0)])
    spec = LidarSpec(beams=4, range_min=0.0, range_max=5.0)
    got = cast_scans(
        np.array([[0.0, 0.0, 0.0]]), spec, np.empty((0, 3)), np.array([-1]), smap, None
    )
    assert got[0, 2] == pytest.approx(1.0)  # the ray runs along the wall: hits its near end
    on = cast_scans(np.array([[2.0, 0.0, 0.0]]), spec, np.empty((0, 3)), np.array([-1]), smap, None)
    assert np.all(on[0, [0, 2]] == 0.0)


def wall_at_two() -> StaticMap:
    return make_static_map((-10, -10, 10, 10), False, [], [(2.0, -100.0, 2.0, 100.0)])


def test_noise_statistics():
    spec = LidarSpec(beams=181, range_min=0.1, range_max=50.0, fov=0.2, noise_std=0.02)
    poses = np.zeros((40, 3))
    clean = cast_scans(
        poses,
        LidarSpec(181, 0.1, 50.0, 0.2),
        np.empty((0, 3)),
        np.full(40, -1),
        wall_at_two(),
        None,
    )
    noisy = cast_scans(
        poses, spec, np.empty((0, 3)), np.full(40, -1), wall_at_two(), np.random.default_rng(7)
    )
    err = (noisy - clean).astype(np.float64).ravel()
    n = err.size
    assert abs(err.mean()) < 4 * 0.02 / math.sqrt(n)
    assert err.std() == pytest.approx(0.02, rel=0.05)


def test_noise_never_negative():
    smap = make_static_map((-10, -10, 10, 10), False, [], [(0.005, -1.0, 0.005, 1.0)])
    spec = LidarSpec(beams=50, range_min=0.0, range_max=5.0, fov=0.5, noise_std=0.05)
    got = cast_scans(
        np.zeros((200, 3)), spec, np.empty((0, 3)), np.full(200, -1), smap, np.random.default_rng(1)
    )
    assert np.all(np.isfinite(got)) and np.all(got >= 0.0)
    assert np.mean(got == 0.0) > 0.3  # clamped, not resampled or dropped


def test_dropout_rate():
    p = 0.1
    spec = LidarSpec(beams=360, range_min=0.1, range_max=5.0, dropout=p)
    got = cast_scans(
        np.zeros((50, 3)),
        spec,
        np.empty((0, 3)),
        np.full(50, -1),
        wall_at_two(),
        np.random.default_rng(11),
    )
    n = got.size
    rate = float(np.isnan(got).mean())
    assert abs(rate - p) < 4 * math.sqrt(p * (1 - p) / n)
    # dropped beams are NaN; the others keep their REP-117 meaning
    assert set(np.unique(np.isposinf(got[~np.isnan(got)]))) == {False, True}


def test_same_seed_same_scan():
    rng = np.random.default_rng(5)
    discs, smap = random_world(rng)
    spec = LidarSpec(beams=90, range_min=0.1, range_max=4.0, noise_std=0.01, dropout=0.05)
    poses = np.column_stack([discs[:1, :2], [0.3]])
    a = cast_scans(poses, spec, discs, np.array([0]), smap, np.random.default_rng(42))
    b = cast_scans(poses, spec, discs, np.array([0]), smap, np.random.default_rng(42))
    c = cast_scans(poses, spec, discs, np.array([0]), smap, np.random.default_rng(43))
    assert np.array_equal(a, b, equal_nan=True)
    assert not np.array_equal(a, c, equal_nan=True)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"beams": 0, "range_min": 0.1, "range_max": 1.0},
        {"beams": 10, "range_min": 1.0, "range_max": 1.0},
        {"beams": 10, "range_min": -0.1, "range_max": 1.0},
        {"beams": 10, "range_min": 0.1, "range_max": math.inf},
        {"beams": 10, "range_min": 0.1, "range_max": 1.0, "fov": 7.0},
        {"beams": 10, "range_min": 0.1, "range_max": 1.0, "noise_std": -1.0},
        {"beams": 10, "range_min": 0.1, "range_max": 1.0, "dropout": 1.5},
    ],
)
def test_bad_spec_rejected(kwargs):
    with pytest.raises(WorldConfigError):
        LidarSpec(**kwargs)


def test_bad_inputs_rejected():
    spec = LidarSpec(beams=4, range_min=0.1, range_max=1.0, noise_std=0.1)
    with pytest.raises(InvalidInputError):
        cast_scans(np.zeros((1, 3)), spec, np.zeros((1, 3)), np.array([0]), empty_map(), None)
    clean = LidarSpec(beams=4, range_min=0.1, range_max=1.0)
    with pytest.raises(InvalidInputError):
        cast_scans(np.zeros((1, 3)), clean, np.zeros((1, 3)), np.array([3]), empty_map(), None)
    with pytest.raises(InvalidInputError):
        cast_scans(
            np.full((1, 3), np.nan), clean, np.zeros((1, 3)), np.array([0]), empty_map(), None
        )
