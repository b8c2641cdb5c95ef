"""The second perception speed-up against the code it replaced, bit for bit.

The ``old_*`` functions are main's code before this pass, verbatim (docstrings dropped):
IEPF with every split on numpy arrays, the beam motion that measured every candidate's
distance to the tracks, the tracker step that counted misses through a ``seen`` mask, and
``np.linalg.solve`` behind the disc fit. Inputs vary with hypothesis, and include ties
(points on a grid, repeated points) where "the first peak" matters; every output must
be identical, not merely close.
"""

from __future__ import annotations

import math

import numpy as np
from agent_test_helpers import ray_cast
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.npkernels import batched_solve, c_einsum
from agent.perception.params import PerceptionParams
from agent.perception.pipeline import BeamMotion, Perception
from agent.perception.segment import (
    _iepf_decide,
    _iepf_leaves,
    runs_of,
)
from agent.perception.tracker import (
    _RADIUS_ALPHA,
    Tracker,
    innovation_costs,
    kf_update,
    linear_sum_assignment,
)

seeds = st.integers(0, 2**32 - 1)

# ---- the old implementation (verbatim) ---------------------------------------------------


def old_iepf_leaves(q, runs, candidate, tol, n_min, l_min2):
    xs, ys = q[:, 0], q[:, 1]
    first, last = runs.starts, runs.starts + runs.sizes - 1
    g = runs.groups
    ax, ay = xs[first], ys[first]
    dx, dy = xs[last] - ax, ys[last] - ay
    cross = np.abs((xs - ax[g]) * dy[g] - (ys - ay[g]) * dx[g])
    peak = np.maximum.reduceat(cross, first)
    pos = np.arange(xs.shape[0])
    at = np.minimum.reduceat(np.where(cross == peak[g], pos, xs.shape[0]), first)
    leaves: list[tuple[int, int]] = []
    stack: list[tuple[int, int]] = []
    for k in candidate.nonzero()[0].tolist():
        a, b = int(first[k]), int(last[k])
        _iepf_decide(a, b, float(dx[k]), float(dy[k]), float(peak[k]), int(at[k]) - a, tol,
                     l_min2, stack, leaves)
    while stack:
        a, b = stack.pop()
        if b - a + 1 < n_min:
            continue
        px, py = float(xs[a]), float(ys[a])
        ux, uy = float(xs[b]) - px, float(ys[b]) - py
        c = np.abs((xs[a:b + 1] - px) * uy - (ys[a:b + 1] - py) * ux)
        m = int(np.argmax(c))
        _iepf_decide(a, b, ux, uy, float(c[m]), m, tol, l_min2, stack, leaves)
    return leaves


def old_associate(d2, dist, gate_chi2, gate_max):
    if d2.size == 0:
        return np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64)
    ok = (d2 <= gate_chi2) & (dist <= gate_max)
    cost = np.where(ok, d2, 1e9)
    rows, cols = linear_sum_assignment(cost)
    keep = ok[rows, cols]
    return rows[keep].astype(np.int64), cols[keep].astype(np.int64)


def old_step(self, stamp, z, var, usable, radii, radius_clear, origin):
    p = self._p
    self.predict(stamp)
    t = self.tracks
    n_c = z.shape[0]
    row_of = np.full(n_c, -1, dtype=np.int64)
    cand = usable.nonzero()[0]
    if len(t) and cand.size:
        d2, dist = innovation_costs(t.x, t.p, z[cand], var[cand])
        rows, cols = old_associate(d2, dist, p.gate_chi2, p.gate_max_m)
        cols = cand[cols]
        if rows.size:
            t.x[rows], t.p[rows] = kf_update(t.x[rows], t.p[rows], z[cols], var[cols])
            clear = radius_clear[cols]
            r_old = t.radius[rows]
            fresh = clear & ~t.radius_known[rows]
            blended = np.where(fresh, radii[cols],
                               (1 - _RADIUS_ALPHA) * r_old + _RADIUS_ALPHA * radii[cols])
            r_new = np.where(clear, blended, r_old)
            away = t.x[rows, :2] - origin
            away /= np.maximum(np.hypot(away[:, 0], away[:, 1]), 1e-9)[:, None]
            t.x[rows, :2] += (r_new - r_old)[:, None] * away
            t.radius[rows] = r_new
            t.radius_known[rows] |= clear
            t.hits[rows] += 1
            t.last_update[rows] = stamp
            row_of[cols] = rows
    seen = np.zeros(len(t), dtype=bool)
    seen[row_of[row_of >= 0]] = True
    t.misses = np.where(seen, 0, t.misses + 1)
    t.confirmed |= t.hits >= p.confirm_hits
    alive = np.where(t.confirmed, stamp - t.last_update <= p.confirmed_max_age_s,
                     t.misses <= p.tentative_max_misses)
    # rows shift when tracks die: remap before births are appended
    if not alive.all():
        new_index = np.cumsum(alive) - 1
        row_of = np.where(row_of >= 0, new_index[np.maximum(row_of, 0)], -1)
        t = t.select(alive)
    born = (usable & (row_of < 0)).nonzero()[0]
    if born.size:
        t = t.append(self._births(stamp, z[born], var[born], radii[born],
                                  radius_clear[born]))
        row_of[born] = len(t) - born.size + np.arange(born.size)
    self.tracks = t
    return row_of


def old_beam_motion(self, out, runs, row_of, usable, z, rot):
    p = self._p
    t = self._tracker.tracks
    n_c = row_of.shape[0]
    unconfirmed = np.zeros(n_c, dtype=bool)
    if len(t):
        # ambiguous shape (e.g. two bodies merged) next to a track: conservative
        gap = np.hypot(z[:, None, 0] - t.x[None, :, 0], z[:, None, 1] - t.x[None, :, 1])
        unconfirmed = (row_of < 0) & ~usable & (gap.min(axis=1)
                                                <= p.gate_max_m + p.body_radius_max)
    tracked = row_of >= 0
    rows = np.where(tracked, row_of, 0)
    if len(t):
        vel = t.x[rows, 2:]
        speed = np.hypot(vel[:, 0], vel[:, 1])
        u = vel / np.where(speed > 0.0, speed, 1.0)[:, None]
        speed_std = np.sqrt(np.maximum(np.einsum("ci,cij,cj->c", u, t.p[rows, 2:, 2:], u),
                                       0.0))
        confirmed = tracked & t.confirmed[rows]
        untrusted = tracked & (~confirmed | (speed > p.max_speed_mps))
        moving = confirmed & ~untrusted & (speed >= p.static_speed_mps)
        unconfirmed |= untrusted
        ids = np.where(tracked, t.ids[rows], -1)
    else:
        vel = np.zeros((n_c, 2))
        speed_std = np.zeros(n_c)
        moving = np.zeros(n_c, dtype=bool)
        ids = np.full(n_c, -1, dtype=np.int64)
    g, beams = runs.groups, runs.order
    out.track_id[beams] = ids[g]
    out.unconfirmed[beams] = unconfirmed[g]
    out.moving[beams] = moving[g]
    out.velocities[beams] = np.where(moving[:, None], vel @ rot, 0.0)[g]  # R^T v
    out.speed_std[beams] = np.where(moving, speed_std, 0.0)[g]
    return out


class _CheckedPerception(Perception):
    """The pipeline, with every beam-motion step also run by the old code on the same
    state (from a fresh static output) and compared."""

    checked = 0

    def _beam_motion(self, out, runs, row_of, usable, z, rot):
        n = out.track_id.shape[0]
        old = old_beam_motion(self, BeamMotion.static(n), runs, row_of, usable, z, rot)
        new = super()._beam_motion(out, runs, row_of, usable, z, rot)
        for f in ("velocities", "speed_std", "track_id", "moving", "unconfirmed"):
            a, b = getattr(new, f), getattr(old, f)
            assert a.dtype == b.dtype and np.array_equal(a, b), f
        self.checked += 1
        return new


# ---- inputs ------------------------------------------------------------------------------


def _polyline(rng: np.random.Generator, n: int, grid: bool) -> np.ndarray:
    """n points along a few straight legs with noise; on a coarse grid (many exact ties in
    the chord distance) when grid."""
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


# ---- tests -------------------------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(seeds, st.lists(st.integers(1, 80), min_size=1, max_size=6), st.booleans(),
       st.sampled_from([0.01, 0.05, 0.2]), st.integers(2, 8))
def test_iepf_matches_old(seed: int, sizes: list[int], grid: bool, tol: float,
                          n_min: int) -> None:
    rng = np.random.default_rng(seed)
    q = np.concatenate([_polyline(rng, s, grid) for s in sizes])
    inside = np.ones(q.shape[0], dtype=bool)
    cont = np.ones(q.shape[0], dtype=bool)
    cont[np.cumsum(sizes)[:-1]] = False
    cont[0] = False
    runs = runs_of(inside, cont)
    candidate = rng.random(len(runs)) < 0.8
    l_min2 = float(rng.choice([0.0, 0.25, 4.0]))
    old = old_iepf_leaves(q, runs, candidate, tol, n_min, l_min2)
    new = _iepf_leaves(q, runs, candidate, tol, n_min, l_min2)
    assert new == old


@settings(max_examples=100, deadline=None)
@given(seeds, st.integers(2, 30))
def test_tracker_step_matches_old(seed: int, scans: int) -> None:
    """Births, matches, misses and deletions over a random sequence of scans."""
    rng = np.random.default_rng(seed)
    params = PerceptionParams()
    new, old = Tracker(params), Tracker(params)
    bodies = rng.uniform(-3.0, 3.0, (rng.integers(1, 8), 2))
    vel = rng.normal(0.0, 0.5, bodies.shape)
    for k in range(scans):
        stamp = 0.1 * k + float(rng.choice([0.0, 0.0, 0.5]))  # sometimes a gap
        seen = rng.random(bodies.shape[0]) < 0.8
        z = (bodies + stamp * vel)[seen] + rng.normal(0.0, 0.02, (int(seen.sum()), 2))
        c = z.shape[0]
        var = np.where(rng.random(c) < 0.3, 0.08, 0.03) ** 2
        usable = rng.random(c) < 0.9
        radii = rng.uniform(0.1, 0.3, c)
        clear = rng.random(c) < 0.5
        origin = rng.normal(0.0, 0.5, 2)
        rows_new = new.step(stamp, z, var, usable, radii, clear, origin)
        rows_old = old_step(old, stamp, z, var, usable, radii, clear, origin)
        assert np.array_equal(rows_new, rows_old)
        for f in ("ids", "x", "p", "radius", "radius_known", "hits", "misses", "last_update",
                  "confirmed"):
            a, b = getattr(new.tracks, f), getattr(old.tracks, f)
            assert a.dtype == b.dtype and np.array_equal(a, b), f


@settings(max_examples=150, deadline=None)
@given(seeds, st.integers(1, 12))
def test_direct_solve_is_numpys(seed: int, n: int) -> None:
    """The fit's LAPACK call without the wrapper: the systems it solves (damped normal
    equations, positive definite), and the same bits as np.linalg.solve."""
    rng = np.random.default_rng(seed)
    j = rng.normal(0.0, 1.0, (n, 3, rng.integers(1, 40)))
    a = j @ j.transpose(0, 2, 1) + np.diag([1e-3, 1e-3, 1e-2])
    b = rng.normal(0.0, 1.0, (n, 3, 1))
    assert np.array_equal(batched_solve(a, b), np.linalg.solve(a, b))


@settings(max_examples=100, deadline=None)
@given(seeds, st.integers(0, 9))
def test_direct_einsum_is_numpys(seed: int, k: int) -> None:
    rng = np.random.default_rng(seed)
    u = rng.normal(0.0, 1.0, (k, 2))
    p = rng.normal(0.0, 1.0, (k, 2, 2))
    basis, lifted = rng.normal(0.0, 1.0, (k + 1, 3)), rng.normal(0.0, 1.0, (3, 2 * k + 1))
    assert np.array_equal(c_einsum("ci,cij,cj->c", u, p, u), np.einsum("ci,cij,cj->c", u, p, u))
    assert np.array_equal(c_einsum("nk,km->nm", basis, lifted),
                          np.einsum("nk,km->nm", basis, lifted))


@settings(max_examples=40, deadline=None)
@given(seeds, st.integers(1, 6), st.sampled_from([0.0, 0.01, 0.03]))
def test_beam_motion_matches_old(seed: int, n_discs: int, noise: float) -> None:
    """Discs walking (some merging, some leaving the room) past a moving robot, 12 scans."""
    rng = np.random.default_rng(seed)
    perception = _CheckedPerception(PerceptionParams())
    angles = -math.pi + (2.0 * math.pi / 360) * np.arange(360)
    walls = [(-4.0, -4.0, 4.0, -4.0), (4.0, -4.0, 4.0, 4.0), (4.0, 4.0, -4.0, 4.0),
             (-4.0, 4.0, -4.0, -4.0)]
    start = rng.uniform(-3.5, 3.5, (n_discs, 2))
    vel = rng.normal(0.0, 1.0, (n_discs, 2))
    radius = rng.uniform(0.1, 0.35, n_discs)
    for k in range(12):
        stamp = 0.1 * k
        centres = start + stamp * vel
        pose = np.array([0.2 * stamp, -0.1 * stamp, 0.3 * stamp])
        discs = [(x, y, r) for (x, y), r in zip(centres.tolist(), radius.tolist(), strict=True)]
        ranges = ray_cast(pose[:2], float(pose[2]), angles, discs, walls, 8.0)
        ranges = ranges + rng.normal(0.0, noise, ranges.shape)
        perception.update(ranges, angles, pose, stamp, 0.16, 8.0)
    assert perception.checked > 0
