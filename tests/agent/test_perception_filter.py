"""Disc fits against known discs; Kalman and assignment math against brute force."""

from __future__ import annotations

import itertools
import math

import numpy as np
from agent_test_helpers import ray_cast
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.perception.fit import fit_discs, tangent_radius
from agent.perception.tracker import associate, cv_predict, innovation_costs, kf_update

ANGLES = -math.pi + (2 * math.pi / 360) * np.arange(360)


def visible_arc(cx: float, cy: float, r: float, noise: float,
                rng: np.random.Generator) -> np.ndarray:
    ranges = ray_cast(np.zeros(2), 0.0, ANGLES, [(cx, cy, r)], [], 8.0)
    hit = np.isfinite(ranges)
    rho = ranges[hit] + rng.normal(0.0, noise, int(hit.sum()))
    return np.stack([rho * np.cos(ANGLES[hit]), rho * np.sin(ANGLES[hit])], axis=1)


@settings(max_examples=100, deadline=None)
@given(st.floats(0.6, 4.0), st.floats(-math.pi, math.pi), st.floats(0.08, 0.3))
def test_fit_recovers_clear_discs(dist: float, bearing: float, radius: float) -> None:
    cx, cy = dist * math.cos(bearing), dist * math.sin(bearing)
    pts = visible_arc(cx, cy, radius, 0.0, np.random.default_rng(0))
    if pts.shape[0] < 4:
        return
    g = np.zeros(pts.shape[0], dtype=np.int64)
    r0 = np.array([0.15])
    fit = fit_discs(pts, g, 1, r0, np.array([1e-4]), r0, 0.05, 0.35, 6)
    assert math.hypot(fit.centres[0, 0] - cx, fit.centres[0, 1] - cy) < 2e-3
    assert abs(fit.radii[0] - radius) < 2e-3
    assert fit.rms[0] < 1e-3


@settings(max_examples=100, deadline=None)
@given(st.floats(0.8, 4.0), st.floats(-math.pi, math.pi), st.floats(0.08, 0.3),
       st.floats(0.25, 0.75), st.booleans())
def test_partial_view_with_known_radius_finds_the_centre(
        dist: float, bearing: float, radius: float, keep: float, left: bool) -> None:
    """Only a part of the arc (one side hidden): the centroid moves, the fitted centre not."""
    cx, cy = dist * math.cos(bearing), dist * math.sin(bearing)
    pts = visible_arc(cx, cy, radius, 0.0, np.random.default_rng(1))
    k = max(2, round(keep * pts.shape[0]))
    if pts.shape[0] < 3:
        return
    part = pts[:k] if left else pts[-k:]
    g = np.zeros(part.shape[0], dtype=np.int64)
    r = np.array([radius])
    fit = fit_discs(part, g, 1, r, np.array([1e4]), r, 0.05, 0.35, 3)
    assert math.hypot(fit.centres[0, 0] - cx, fit.centres[0, 1] - cy) < 3e-3


def test_fit_groups_are_independent() -> None:
    rng = np.random.default_rng(2)
    a = visible_arc(2.0, 0.5, 0.105, 0.0, rng)
    b = visible_arc(-1.0, 2.5, 0.25, 0.0, rng)
    pts = np.concatenate([a, b])
    g = np.repeat([0, 1], [a.shape[0], b.shape[0]])
    r0 = np.full(2, 0.15)
    both = fit_discs(pts, g, 2, r0, np.full(2, 1e-4), r0, 0.05, 0.35, 6)
    one = fit_discs(b, np.zeros(b.shape[0], np.int64), 1, r0[:1], np.full(1, 1e-4),
                    r0[:1], 0.05, 0.35, 6)
    np.testing.assert_allclose(both.centres[1], one.centres[0], atol=1e-12)
    np.testing.assert_allclose(both.centres[0], [2.0, 0.5], atol=2e-3)


@given(st.floats(0.3, 6.0), st.floats(0.02, 0.3))
def test_tangent_radius_geometry(near: float, radius: float) -> None:
    half = math.asin(radius / (near + radius))
    assert math.isclose(float(tangent_radius(np.array([near]), np.array([half]))[0]),
                        radius, rel_tol=1e-9)


@settings(max_examples=50, deadline=None)
@given(st.floats(0.01, 1.0), st.floats(0.05, 3.0))
def test_cv_noise_matches_integrated_white_acceleration(dt: float, q: float) -> None:
    """Q = int_0^dt F(s) G q G^T F(s)^T ds, integrated numerically."""
    s = np.linspace(0.0, dt, 4001)
    qm = np.zeros((4, 4))
    for i, si in enumerate(s):
        f = np.eye(4)
        f[0, 2] = f[1, 3] = si
        g = f[:, 2:]  # F(s) G with G = [0; I]
        w = 0.5 if i in (0, len(s) - 1) else 1.0
        qm += w * q * (g @ g.T)
    qm *= dt / (len(s) - 1)
    _, p = cv_predict(np.zeros((1, 4)), np.zeros((1, 4, 4)), dt, q)
    np.testing.assert_allclose(p[0], qm, rtol=1e-5, atol=1e-12)


mat_entries = st.floats(-1.0, 1.0)


@settings(max_examples=100, deadline=None)
@given(st.lists(mat_entries, min_size=16, max_size=16), st.lists(mat_entries, min_size=6,
       max_size=6), st.floats(1e-4, 0.1))
def test_kf_update_equals_information_form(a: list[float], xz: list[float],
                                           var: float) -> None:
    m = np.array(a).reshape(4, 4)
    p = m @ m.T + 0.05 * np.eye(4)
    x = np.array(xz[:4])
    z = np.array(xz[4:])
    x1, p1 = kf_update(x[None], p[None], z[None], np.array([var]))
    h = np.hstack([np.eye(2), np.zeros((2, 2))])
    info = np.linalg.inv(p) + h.T @ h / var
    p_ref = np.linalg.inv(info)
    x_ref = p_ref @ (np.linalg.inv(p) @ x + h.T @ z / var)
    np.testing.assert_allclose(p1[0], p_ref, atol=1e-8, rtol=1e-6)
    np.testing.assert_allclose(x1[0], x_ref, atol=1e-8, rtol=1e-6)


@settings(max_examples=100, deadline=None)
@given(st.integers(1, 4), st.integers(1, 4), st.integers(0, 2**32 - 1))
def test_association_is_the_best_gated_assignment(n_t: int, n_c: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    x = np.zeros((n_t, 4))
    x[:, :2] = rng.uniform(-1.0, 1.0, (n_t, 2))
    p = np.repeat((0.02 * np.eye(4))[None], n_t, axis=0)
    z = rng.uniform(-1.0, 1.0, (n_c, 2))
    var = np.full(n_c, 0.01)
    d2, dist = innovation_costs(x, p, z, var)
    for i, j in itertools.product(range(n_t), range(n_c)):
        y = z[j] - x[i, :2]
        assert math.isclose(d2[i, j], float(y @ y) / 0.03, rel_tol=1e-9)
    gate, gmax = 9.0, 0.6
    rows, cols = associate(d2, dist, gate, gmax)
    ok = (d2 <= gate) & (dist <= gmax)
    assert all(ok[r, c] for r, c in zip(rows, cols, strict=True))
    assert len(set(rows.tolist())) == len(rows) and len(set(cols.tolist())) == len(cols)

    # brute force: most pairs first, then least cost, over every partial matching
    best = (0, 0.0)
    for k in range(1, min(n_t, n_c) + 1):
        for ts in itertools.permutations(range(n_t), k):
            for cs in itertools.combinations(range(n_c), k):
                if all(ok[t, c] for t, c in zip(ts, cs, strict=True)):
                    cost = sum(d2[t, c] for t, c in zip(ts, cs, strict=True))
                    if (k, -cost) > (best[0], -best[1]):
                        best = (k, cost)
    got_cost = float(d2[rows, cols].sum())
    # the Hungarian solution on gated costs keeps the most pairs, then the least cost
    assert len(rows) == best[0]
    assert got_cost <= best[1] + 1e-9
