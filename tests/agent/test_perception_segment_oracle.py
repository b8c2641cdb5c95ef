"""Segmentation's fast paths against the plain loops of perception_oracles.py.

Scans are ray cast in a walled room with discs, noise and special beams, over full turns
and partial fields of view, so clusters, walls (IEPF, wall-line beams) and body candidates
are all exercised. Where the fast path is exact (same expressions, batched) the
comparison is exact.
"""

from __future__ import annotations

import math

import numpy as np
from agent_test_helpers import ray_cast
from hypothesis import given, settings
from hypothesis import strategies as st
from perception_oracles import (
    body_candidates_ref,
    iepf_ref,
    locally_straight_ref,
    runs_ref,
    structure_ref,
)

from agent.perception.params import PerceptionParams
from agent.perception.segment import (
    body_candidates,
    break_threshold,
    clusters,
    runs_of,
    scan_geometry,
)
from agent.perception.walls import _iepf_leaves, locally_straight, structure_mask

P = PerceptionParams()
RMIN, RMAX = 0.16, 8.0
seeds = st.integers(0, 2**32 - 1)


def _scan(data: st.DataObject) -> tuple[np.ndarray, np.ndarray, bool]:
    full = data.draw(st.booleans())
    n = data.draw(st.integers(3, 400))
    span = 2 * math.pi if full else data.draw(st.floats(0.3, 5.5))
    angles = -math.pi + (span / n if full else span / (n - 1)) * np.arange(n)
    half = data.draw(st.floats(1.0, 5.0))
    walls = [(-half, -half, half, -half), (half, -half, half, half), (half, half, -half, half),
             (-half, half, -half, -half)]
    pos = st.floats(-half + 0.3, half - 0.3)
    discs = data.draw(st.lists(st.tuples(pos, pos, st.floats(0.05, 0.4)), max_size=8))
    origin = np.array([data.draw(pos), data.draw(pos)])
    yaw = data.draw(st.floats(-math.pi, math.pi))
    ranges = ray_cast(origin, yaw, angles, discs, walls, RMAX)
    rng = np.random.default_rng(data.draw(seeds))
    ranges = ranges + rng.normal(0.0, data.draw(st.sampled_from([0.0, 0.005, 0.01, 0.03])), n)
    specials = rng.random(n) < data.draw(st.sampled_from([0.0, 0.02, 0.1]))
    ranges[specials] = rng.choice([math.nan, math.inf, -math.inf, 0.05, 9.0], specials.sum())
    return ranges, angles, full


def _polyline(rng: np.random.Generator, n: int, grid: bool) -> np.ndarray:
    """n points along a few straight legs with noise; on a coarse grid (many exact ties in
    the chord distance, where "the first peak" matters) when grid."""
    legs = rng.integers(1, 5)
    corners = rng.uniform(-4.0, 4.0, (legs + 1, 2))
    t = np.sort(rng.uniform(0.0, legs, n))
    k = np.minimum(t.astype(int), legs - 1)
    f = (t - k)[:, None]
    pts = corners[k] * (1.0 - f) + corners[k + 1] * f
    pts += rng.normal(0.0, rng.choice([0.0, 0.005, 0.05]), pts.shape)
    if grid:
        pts = np.round(pts * 4.0) / 4.0
    return pts


@settings(max_examples=200, deadline=None)
@given(seeds, st.lists(st.integers(1, 80), min_size=1, max_size=6), st.booleans(),
       st.sampled_from([0.01, 0.05, 0.2]), st.integers(2, 8), st.sampled_from([0.0, 0.25, 4.0]))
def test_batched_iepf_is_the_plain_recursion(seed: int, sizes: list[int], grid: bool,
                                             tol: float, n_min: int, l_min2: float) -> None:
    """First splits of all runs at once, short pieces on floats, long ones on arrays."""
    rng = np.random.default_rng(seed)
    q = np.concatenate([_polyline(rng, s, grid) for s in sizes])
    cont = np.ones(q.shape[0], dtype=bool)
    cont[np.cumsum(sizes)[:-1]] = False
    cont[0] = False
    runs = runs_of(np.ones(q.shape[0], dtype=bool), cont)
    candidate = (rng.random(len(runs)) < 0.8) & (runs.sizes >= n_min)  # as walls are chosen
    xs, ys = q[:, 0].tolist(), q[:, 1].tolist()
    want = []
    for k in candidate.nonzero()[0].tolist():
        a = int(runs.starts[k])
        want += iepf_ref(xs, ys, a, a + int(runs.sizes[k]) - 1, tol, n_min, l_min2)
    assert sorted(_iepf_leaves(q, runs, candidate, tol, n_min, l_min2)) == sorted(want)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.tuples(st.booleans(), st.booleans()), min_size=1, max_size=40), seeds,
       st.booleans())
def test_runs_and_windows_on_tiny_scans(beams: list[tuple[bool, bool]], seed: int,
                                        full: bool) -> None:
    inside = np.array([b[0] for b in beams])
    # a beam continues only an inside predecessor (what every caller passes)
    cont = inside & np.roll(inside, 1) & np.array([b[1] for b in beams])
    if not full:
        cont[0] = False
    runs = runs_of(inside, cont)
    assert [r.tolist() for r in runs.split()] == runs_ref(inside.tolist(), cont.tolist())
    pts = np.random.default_rng(seed).normal(0.0, 1.0, (inside.shape[0], 2))
    labels = runs.labels(inside.shape[0])
    for tol in (0.05, 0.5):
        assert (locally_straight(pts, labels, tol, full).tolist()
                == locally_straight_ref(pts, labels.tolist(), tol, full))


@settings(max_examples=150, deadline=None)
@given(st.data())
def test_walls_and_candidates_are_the_plain_rules(data: st.DataObject) -> None:
    ranges, angles, _ = _scan(data)
    n = ranges.shape[0]
    cl, good, link, full = clusters(ranges, angles, RMIN, RMAX, P)
    geometry = scan_geometry(angles, P)
    assert geometry.full_turn == full
    assert geometry.spacing == abs(math.remainder(float(angles[1] - angles[0]), 2 * math.pi))
    rg = np.where(good, ranges, 0.0)
    pts = rg[:, None] * geometry.unit
    labels = cl.labels(n).tolist()
    assert (locally_straight(pts, cl.labels(n), P.line_tol_m, full).tolist()
            == locally_straight_ref(pts, labels, P.line_tol_m, full))
    mask, line = structure_mask(pts, good, cl, link, full, geometry.spacing, P)
    ref_mask, ref_line = structure_ref(pts, good.tolist(), labels, link.tolist(), full,
                                       geometry.spacing, P)
    assert mask.tolist() == ref_mask and line.tolist() == ref_line
    c = body_candidates(ranges, good, link, mask, line, full, RMAX, P)
    ref_runs, ref_occluded = body_candidates_ref(ranges, good.tolist(), link.tolist(),
                                                 ref_mask, ref_line, full, RMAX, P)
    assert [r.tolist() for r in c.runs.split()] == ref_runs
    assert c.occluded.shape == (len(ref_runs), 2)
    assert [tuple(o) for o in c.occluded.tolist()] == ref_occluded


@settings(max_examples=100, deadline=None)
@given(st.data())
def test_the_cached_layout_is_the_formula(data: st.DataObject) -> None:
    """scan_geometry keeps sin(dphi) and sin(lambda - dphi) per layout: the thresholds are
    break_threshold's, bit for bit, and the unit vectors are cos and sin of the angles."""
    ranges, angles, _ = _scan(data)
    geometry = scan_geometry(angles, P)
    dphi = np.abs([math.remainder(float(a - b), 2 * math.pi)
                   for a, b in zip(angles, np.roll(angles, 1), strict=True)])
    np.testing.assert_allclose(geometry.dphi, dphi, rtol=0.0, atol=1e-12)
    rho = np.abs(np.nan_to_num(ranges, posinf=9.0, neginf=0.0))
    assert np.array_equal(geometry.break_threshold(rho.copy(), P),
                          break_threshold(rho, geometry.dphi, P))
    assert np.array_equal(geometry.unit, np.stack([np.cos(angles), np.sin(angles)], axis=1))
