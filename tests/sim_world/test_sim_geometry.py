"""Static map construction and clearance, against dense sampling of the obstacle outlines."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_world.errors import InvalidInputError, WorldConfigError
from sim_world.geometry import disc_clearance_to_map, make_static_map, point_segment_distance


def dense_outline(circles: np.ndarray, segments: np.ndarray, n: int = 20001) -> np.ndarray:
    """Points on every circle perimeter and along every segment."""
    pts = []
    u = np.linspace(0.0, 1.0, n)
    for x, y, r in circles:
        a = u * 2 * math.pi
        pts.append(np.column_stack([x + r * np.cos(a), y + r * np.sin(a)]))
    for x1, y1, x2, y2 in segments:
        pts.append(np.column_stack([x1 + u * (x2 - x1), y1 + u * (y2 - y1)]))
    return np.vstack(pts)


def inside_any_circle(p: np.ndarray, circles: np.ndarray) -> bool:
    return any(math.hypot(p[0] - x, p[1] - y) < r for x, y, r in circles)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_clearance_matches_dense_sampling(seed: int):
    rng = np.random.default_rng(seed)
    circles = np.column_stack([rng.uniform(-3, 3, (3, 2)), rng.uniform(0.1, 0.6, 3)])
    segs = rng.uniform(-3, 3, (3, 4))
    smap = make_static_map((-4, -4, 4, 4), True, circles.tolist(), segs.tolist())
    pos = rng.uniform(-3.8, 3.8, (6, 2))
    radii = rng.uniform(0.05, 0.3, 6)
    got = disc_clearance_to_map(pos, radii, smap)
    outline = dense_outline(smap.circles, smap.segments)
    for k in range(6):
        dist = float(np.min(np.hypot(outline[:, 0] - pos[k, 0], outline[:, 1] - pos[k, 1])))
        # inside a circle the distance to its outline counts negatively (penetration)
        if inside_any_circle(pos[k], circles):
            assert got[k] < -radii[k]
        else:
            # the outline is sampled at <= 0.6 mm spacing, so brute force overestimates a little
            assert got[k] <= dist - radii[k] + 1e-12
            assert got[k] >= dist - radii[k] - 1e-3


def test_walls_add_the_four_bounds():
    smap = make_static_map((-1, -2, 3, 4), True, [], [])
    assert smap.segments.shape == (4, 4)
    pts = smap.segments.reshape(-1, 2)
    assert {tuple(p) for p in pts} == {(-1, -2), (3, -2), (3, 4), (-1, 4)}
    # a disc at the centre of the box is as far from the walls as the nearest side
    c = disc_clearance_to_map(np.array([[1.0, 1.0]]), np.array([0.5]), smap)
    assert c[0] == pytest.approx(2.0 - 0.5)
    assert make_static_map((-1, -2, 3, 4), False, [], []).segments.shape == (0, 4)


def test_no_obstacles_means_infinite_clearance():
    smap = make_static_map((-1, -1, 1, 1), False, [], [])
    assert np.all(np.isinf(disc_clearance_to_map(np.zeros((2, 2)), np.ones(2), smap)))


@pytest.mark.parametrize(
    ("bounds", "circles", "segments"),
    [
        ((0, 0, 0, 1), [], []),
        ((0, 0, 1), [], []),
        ((0, 0, float("nan"), 1), [], []),
        ((0, 0, 1, 1), [(0.5, 0.5, 0.0)], []),
        ((0, 0, 1, 1), [(0.5, 0.5, -1.0)], []),
        ((0, 0, 1, 1), [], [(0.2, 0.2, 0.2, 0.2)]),
        ((0, 0, 1, 1), [], [(0.2, 0.2, float("inf"), 0.2)]),
    ],
)
def test_make_static_map_rejects(bounds, circles, segments):
    with pytest.raises(WorldConfigError):
        make_static_map(bounds, True, circles, segments)


def test_map_arrays_are_read_only():
    smap = make_static_map((0, 0, 1, 1), True, [(0.5, 0.5, 0.1)], [])
    with pytest.raises(ValueError):
        smap.circles[0, 0] = 3.0


def test_point_segment_distance_cases():
    seg = np.array([[0.0, 0.0, 2.0, 0.0]])
    pts = np.array([[1.0, 1.0], [-3.0, 4.0], [5.0, 0.0], [1.5, 0.0]])
    assert np.allclose(point_segment_distance(pts, seg)[:, 0], [1.0, 5.0, 3.0, 0.0])
    with pytest.raises(InvalidInputError):
        point_segment_distance(np.zeros(3), seg)
