"""Faster kernels against the code they replaced, bit for bit: disc fits, the Kalman
update and innovation costs, the swept-segment closed form and the cached beam basis.

The ``old_*`` functions are the implementations as they stood before the speed-up
(verbatim, docstrings dropped). Also: the Hungarian solver the tracker loads without
``import scipy.optimize`` is scipy's own, and importing the tracker does not pull in
scipy.optimize (that is its point: start-up time).
"""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import scipy.optimize
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.constraints import _segment_table, _swept_pairs, direction_basis, swept_h
from agent.controller import _wrap_scalar, wrap_angle
from agent.perception.fit import _DAMPING, DiscFit, fit_discs
from agent.perception.tracker import innovation_costs, kf_update, linear_sum_assignment
from agent.scan import ScanInput
from agent.waypoint import closest_on_rays

# ---- the old implementation (verbatim) ---------------------------------------------------


def old_fit_discs(points: np.ndarray, groups: np.ndarray, n_groups: int, r_ref: np.ndarray,
              weight: np.ndarray, r_init: np.ndarray, r_min: float, r_max: float,
              iterations: int) -> DiscFit:
    x, y = points[:, 0], points[:, 1]
    counts = np.bincount(groups, minlength=n_groups).astype(np.float64)
    rho = np.hypot(x, y)
    inv = 1.0 / np.where(rho > 0.0, rho, 1.0)
    ux = np.bincount(groups, x * inv, n_groups)
    uy = np.bincount(groups, y * inv, n_groups)
    near = np.full(n_groups, np.inf)
    np.minimum.at(near, groups, rho)
    r = np.clip(r_init, r_min, r_max)
    scale = (near + r) / np.maximum(np.hypot(ux, uy), 1e-12)
    cx, cy = ux * scale, uy * scale
    a = np.zeros((n_groups, 3, 3))
    a[:, 2, 2] = counts + weight
    damp = _DAMPING * counts
    for _ in range(iterations):
        dx, dy = x - cx[groups], y - cy[groups]
        d = np.maximum(np.hypot(dx, dy), 1e-12)
        jx, jy = dx / d, dy / d  # minus d|p - c|/dc; d(residual)/dr = -1
        e = d - r[groups]
        sx, sy = np.bincount(groups, jx, n_groups), np.bincount(groups, jy, n_groups)
        a[:, 0, 0] = np.bincount(groups, jx * jx, n_groups) + damp
        a[:, 1, 1] = np.bincount(groups, jy * jy, n_groups) + damp
        a[:, 0, 1] = a[:, 1, 0] = np.bincount(groups, jx * jy, n_groups)
        a[:, 0, 2] = a[:, 2, 0] = sx
        a[:, 1, 2] = a[:, 2, 1] = sy
        # normal equations with J = [-jx, -jy, -1]: (J^T J) step = -J^T e - prior
        g = np.stack([np.bincount(groups, jx * e, n_groups),
                      np.bincount(groups, jy * e, n_groups),
                      np.bincount(groups, e, n_groups) - weight * (r - r_ref)], axis=1)
        step = np.linalg.solve(a, g[:, :, None])[:, :, 0]
        cx, cy = cx + step[:, 0], cy + step[:, 1]
        r = np.clip(r + step[:, 2], r_min, r_max)
    d = np.hypot(x - cx[groups], y - cy[groups])
    e = d - r[groups]
    rms = np.sqrt(np.bincount(groups, e * e, n_groups) / counts)
    return DiscFit(centres=np.stack([cx, cy], axis=1), radii=r, rms=rms,
                   counts=counts.astype(np.int64))


def old_kf_update(x: np.ndarray, p: np.ndarray, z: np.ndarray,
              var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a = p[:, 0, 0] + var
    b = p[:, 0, 1]
    d = p[:, 1, 1] + var
    det = a * d - b * b
    s_inv = np.stack([np.stack([d, -b], axis=1), np.stack([-b, a], axis=1)], axis=1)
    s_inv /= det[:, None, None]
    gain = p[:, :, :2] @ s_inv  # (K, 4, 2) = P H^T S^-1
    x_new = x + np.einsum("kij,kj->ki", gain, z - x[:, :2])
    p_new = p - gain @ p[:, :2, :]  # K S K^T = K H P
    return x_new, 0.5 * (p_new + p_new.transpose(0, 2, 1))


def old_innovation_costs(x: np.ndarray, p: np.ndarray, z: np.ndarray,
                     var: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    y = z[None, :, :] - x[:, None, :2]  # (T, C, 2)
    s = p[:, None, :2, :2] + var[None, :, None, None] * np.eye(2)
    a, b, d = s[..., 0, 0], s[..., 0, 1], s[..., 1, 1]
    det = a * d - b * b
    yx, yy = y[..., 0], y[..., 1]
    d2 = (d * yx * yx - 2.0 * b * yx * yy + a * yy * yy) / det
    return d2, np.hypot(yx, yy)


def old_segment_table(p: np.ndarray, v: np.ndarray, r: float) -> np.ndarray:
    px, py, vx, vy = p[:, 0], p[:, 1], v[:, 0], v[:, 1]
    return np.stack([px, py, vx, vy, vx * vx + vy * vy, px * vx + py * vy,
                     px * px + py * py - r * r], axis=1)


def old_swept_pairs(
    cos_t: np.ndarray, sin_t: np.ndarray, tab: np.ndarray, r: float, horizon: float
) -> np.ndarray:
    px, py, vx, vy, w, pv, b = tab.T
    a = px * cos_t + py * sin_t + r
    c = vx * cos_t + vy * sin_t
    disc = a * a - 2.0 * c * a * (pv / w) + c * c * (b / w)
    s = np.sqrt(np.maximum(disc, 0.0))
    q = -(a + np.copysign(s, a))
    # dividing by inf gives tau = 0, a harmless candidate (cheaper than np.divide with where=)
    # A divisor below 1e-150 means a root far outside [0, T] or a degenerate one; tau = 0
    # stands in (the ends are covered by the static product) and nothing overflows.
    tau1 = q / np.where(np.abs(c) > 1e-150, c, np.inf)
    wq = w * q
    tau2 = (2.0 * pv * a - c * b) / np.where(np.abs(wq) > 1e-150, wq, np.inf)
    t1 = np.minimum(np.maximum(tau1, 0.0), horizon)
    t2 = np.minimum(np.maximum(tau2, 0.0), horizon)
    h1 = (a + c * t1) / (b + t1 * (2.0 * pv + t1 * w))
    h2 = (a + c * t2) / (b + t2 * (2.0 * pv + t2 * w))
    return 2.0 * np.maximum(h1, h2)


# ---- tests -------------------------------------------------------------------------------

seeds = st.integers(0, 2**32 - 1)


@settings(max_examples=150, deadline=None)
@given(seeds, st.lists(st.integers(1, 30), min_size=1, max_size=10), st.integers(1, 4))
def test_fit_discs_matches_old(seed: int, sizes: list[int], iterations: int) -> None:
    rng = np.random.default_rng(seed)
    c = len(sizes)
    groups = np.repeat(np.arange(c), sizes)
    centre = rng.uniform(-4.0, 4.0, (c, 2))
    radius = rng.uniform(0.05, 0.4, c)
    phase = rng.uniform(-np.pi, np.pi, groups.shape[0])
    pts = centre[groups] + radius[groups, None] * np.stack([np.cos(phase), np.sin(phase)], 1)
    pts += rng.normal(0.0, rng.choice([0.0, 0.01, 0.1]), pts.shape)
    r_ref = rng.uniform(0.05, 0.35, c)
    weight = np.where(rng.random(c) < 0.5, 0.01, 1e4)
    r_init = rng.uniform(0.0, 0.6, c)
    args = (pts, groups, c, r_ref, weight, r_init, 0.05, 0.35, iterations)
    old, new = old_fit_discs(*args), fit_discs(*args)
    for f in ("centres", "radii", "rms", "counts"):
        a, b = getattr(old, f), getattr(new, f)
        assert a.shape == b.shape and a.dtype == b.dtype
        assert np.array_equal(a, b, equal_nan=True), f


@settings(max_examples=150, deadline=None)
@given(seeds, st.integers(0, 9), st.integers(0, 9), st.booleans())
def test_tracker_kernels_match_old(seed: int, t: int, c: int, zero_xy: bool) -> None:
    rng = np.random.default_rng(seed)
    x = rng.normal(0.0, 3.0, (t, 4))
    a = rng.normal(0.0, 1.0, (t, 4, 4))
    p = a @ a.transpose(0, 2, 1) + 1e-3 * np.eye(4)
    if zero_xy:  # fresh tracks: no position correlation (and the sign of that zero)
        p[:, 0, 1] = p[:, 1, 0] = -0.0
    z = rng.normal(0.0, 3.0, (c, 2))
    var = rng.uniform(1e-4, 0.01, c)
    for o, n in zip(old_innovation_costs(x, p, z, var), innovation_costs(x, p, z, var),
                    strict=True):
        assert o.shape == n.shape and np.array_equal(o, n)
    zk, vk = rng.normal(0.0, 3.0, (t, 2)), rng.uniform(1e-4, 0.01, t)
    for o, n in zip(old_kf_update(x, p, zk, vk), kf_update(x, p, zk, vk), strict=True):
        assert np.array_equal(o, n)


@settings(max_examples=150, deadline=None)
@given(seeds, st.integers(1, 60), st.sampled_from([0.0, 1e-160, 1e-6, 1.0]))
def test_swept_pairs_match_old(seed: int, k: int, tiny: float) -> None:
    rng = np.random.default_rng(seed)
    p = rng.uniform(-3.0, 3.0, (k, 2))
    v = rng.normal(0.0, 1.0, (k, 2))
    v[rng.random(k) < 0.3] *= tiny  # near-zero and degenerate sweeps
    theta = rng.uniform(-np.pi, np.pi, k)
    cos_t, sin_t = np.cos(theta), np.sin(theta)
    with np.errstate(all="ignore"):
        old = old_swept_pairs(cos_t, sin_t, old_segment_table(p, v, 0.13), 0.13, 0.25)
        new = swept_h(cos_t, sin_t, p, v, 0.13, 0.25)
        pairs = rng.integers(0, k, 3 * k)  # the per-pair gather compute_D does
        old_g = old_swept_pairs(cos_t[pairs], sin_t[pairs], old_segment_table(p, v, 0.13)[pairs],
                                0.13, 0.25)
        new_g = _swept_pairs(cos_t[pairs], sin_t[pairs], _segment_table(p, v, 0.13)[:, pairs],
                             0.13, 0.25)
    assert np.array_equal(old, new, equal_nan=True)
    assert np.array_equal(old_g, new_g, equal_nan=True)


@settings(max_examples=60, deadline=None)
@given(st.integers(1, 720), st.floats(-7.0, 7.0), st.floats(-0.1, 0.1), seeds)
def test_cached_beam_basis_is_the_direction_basis(n: int, angle_min: float, step: float,
                                                  seed: int) -> None:
    scan = ScanInput(ranges=np.ones(n), angle_min=angle_min, angle_increment=step)
    bearing = float(np.random.default_rng(seed).uniform(-np.pi, np.pi))
    directions = np.append(scan.angles(), bearing)
    basis = np.concatenate([scan.basis(), direction_basis(directions[-1:])])
    assert np.array_equal(basis, direction_basis(directions))
    d = np.random.default_rng(seed).uniform(0.0, 3.0, n + 1)
    goal = np.array([np.cos(bearing), np.sin(bearing)]) * 2.0
    assert closest_on_rays(directions, d, goal, basis=basis) == closest_on_rays(directions, d,
                                                                                goal)


@settings(max_examples=100, deadline=None)
@given(seeds, st.integers(1, 8), st.integers(1, 8))
def test_hungarian_solver_is_scipys(seed: int, t: int, c: int) -> None:
    cost = np.random.default_rng(seed).uniform(0.0, 20.0, (t, c))
    cost[cost > 15.0] = 1e9  # gated-out pairs, as associate() sets them
    for a, b in zip(linear_sum_assignment(cost), scipy.optimize.linear_sum_assignment(cost),
                    strict=True):
        assert np.array_equal(a, b)


def test_tracker_import_does_not_load_scipy_optimize() -> None:
    code = ("import sys, agent.perception.tracker as t; "
            "t.linear_sum_assignment([[1.0]]); print('scipy.optimize' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True, timeout=60)
    assert out.stdout.strip() == "False"


@settings(max_examples=500, deadline=None)
@given(st.one_of(st.floats(-1e6, 1e6, allow_nan=False),
                 st.sampled_from([0.0, -0.0, math.pi, -math.pi, 2 * math.pi, -2 * math.pi,
                                  3 * math.pi, 1e-300, -1e-300, 7.0 * math.pi / 2])))
def test_scalar_wrap_is_the_array_wrap_bit_for_bit(a: float) -> None:
    assert np.array([_wrap_scalar(a)]).tobytes() == np.asarray(wrap_angle(a)).reshape(1).tobytes()
