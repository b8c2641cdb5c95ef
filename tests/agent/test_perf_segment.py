"""The faster segmentation against the code it replaced, bit for bit.

The ``old_*`` functions below are agent/perception/segment.py as it stood before the
speed-up (verbatim kernels, docstrings dropped). Scans are ray cast in a walled room with
discs, noise and dropped beams, over full turns and partial fields of view, so clusters,
walls (IEPF with its first split computed for all runs at once), wall-line beams and body
candidates are all exercised; every output must be identical, not merely close.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from agent_test_helpers import ray_cast
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.perception.params import PerceptionParams
from agent.perception.segment import (
    Candidates,
    body_candidates,
    clusters,
    clusters_in,
    locally_straight,
    runs_of,
    scan_geometry,
    structure_mask,
)

P = PerceptionParams()
RMIN, RMAX = 0.16, 8.0

# ---- the old implementation (verbatim) ---------------------------------------------------


def old_wrap(a: np.ndarray) -> np.ndarray:
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


def old_full_turn(dphi: np.ndarray) -> bool:
    n = dphi.shape[0]
    if n < 3:
        return False
    inner = float(dphi[:-1].sum())
    return float(dphi[-1]) <= 1.5 * inner / (n - 1) and inner + float(dphi[-1]) > 6.0


def old_break_threshold(rho: np.ndarray, dphi: np.ndarray, params: PerceptionParams) -> np.ndarray:
    lam = params.break_lambda
    room = lam - dphi
    safe = np.where(room > 1e-9, room, 1.0)
    adaptive = np.where(room > 1e-9, rho * np.sin(dphi) / np.sin(safe), 0.0)
    return np.maximum(adaptive + 3.0 * params.range_noise_std, params.break_min_m)


@dataclass(frozen=True)
class OldRuns:

    order: np.ndarray
    starts: np.ndarray
    sizes: np.ndarray

    def __len__(self) -> int:
        return int(self.sizes.shape[0])

    @property
    def first(self) -> np.ndarray:
        return self.order[self.starts]

    @property
    def last(self) -> np.ndarray:
        return self.order[self.starts + self.sizes - 1]

    @property
    def groups(self) -> np.ndarray:
        return np.repeat(np.arange(len(self)), self.sizes)

    def split(self) -> list[np.ndarray]:
        return np.split(self.order, self.starts[1:]) if len(self) else []

    def labels(self, n: int) -> np.ndarray:
        out = np.full(n, -1, dtype=np.int64)
        out[self.order] = self.groups
        return out

    def select(self, keep: np.ndarray) -> OldRuns:
        sizes = self.sizes[keep]
        order = self.order[np.repeat(keep, self.sizes)]
        starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int64)
        return OldRuns(order, starts, sizes)


def old_runs_of(inside: np.ndarray, cont: np.ndarray) -> OldRuns:
    n = inside.shape[0]
    start = inside & ~cont
    s = np.flatnonzero(start)
    if s.size == 0:
        if n and inside.all():  # a closed ring without a single break
            return OldRuns(np.arange(n), np.zeros(1, np.int64), np.array([n]))
        return OldRuns(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64))
    # rotate to the first start: a run across the seam becomes contiguous at the end
    idx = np.concatenate([np.arange(s[0], n), np.arange(0, s[0])])
    order = idx[inside[idx]]
    starts = np.flatnonzero(start[order])
    sizes = np.diff(np.append(starts, order.shape[0]))
    return OldRuns(order, starts, sizes)


def old_clusters(ranges: np.ndarray, angles: np.ndarray, range_min: float, range_max: float,
             params: PerceptionParams) -> tuple[OldRuns, np.ndarray, np.ndarray, bool]:
    r = np.asarray(ranges, dtype=np.float64)
    n = r.shape[0]
    with np.errstate(invalid="ignore"):
        good = np.isfinite(r) & (r >= range_min) & (r <= range_max)
    if n == 0:
        return old_runs_of(good, good), good, good.copy(), False
    rg = np.where(good, r, 0.0)
    prev = np.concatenate([rg[-1:], rg[:-1]])
    a = np.asarray(angles, dtype=np.float64)
    dphi = np.abs(old_wrap(a - np.concatenate([a[-1:], a[:-1]])))  # dphi[0] closes the circle
    full = old_full_turn(np.concatenate([dphi[1:], dphi[:1]]))
    thr = old_break_threshold(np.minimum(rg, prev), dphi, params)
    link = good & np.concatenate([good[-1:], good[:-1]]) & (np.abs(rg - prev) <= thr)
    if not full or n == 1:
        link[0] = False
    return old_runs_of(good, link), good, link, full


def old_iepf_leaves(pts: np.ndarray, tol: float, n_min: int,
                    l_min2: float) -> list[tuple[int, int]]:
    leaves: list[tuple[int, int]] = []
    stack = [(0, pts.shape[0] - 1)]
    xs, ys = pts[:, 0], pts[:, 1]
    while stack:
        a, b = stack.pop()
        if b - a + 1 < n_min:
            continue
        ax, ay = float(xs[a]), float(ys[a])
        dx, dy = float(xs[b]) - ax, float(ys[b]) - ay
        length = math.hypot(dx, dy)
        if length == 0.0:  # a closed loop: split in the middle
            if b - a >= 2:
                stack.extend(((a + (b - a) // 2, b), (a, a + (b - a) // 2)))
            continue
        # distance to the chord times its length; the split point is where it peaks
        cross = np.abs((xs[a:b + 1] - ax) * dy - (ys[a:b + 1] - ay) * dx)
        m = int(np.argmax(cross))
        if float(cross[m]) > tol * length:
            stack.append((a + m, b))
            stack.append((a, a + m))
        elif length * length >= l_min2:
            leaves.append((a, b))
    return leaves


def old_shift(a: np.ndarray, k: int) -> np.ndarray:
    return np.concatenate([a[k:], a[:k]])


def old_locally_straight(points: np.ndarray, labels: np.ndarray, tol: float,
                     full_turn: bool) -> np.ndarray:
    x, y = points[:, 0], points[:, 1]
    ax, ay = old_shift(x, -2), old_shift(y, -2)
    dx, dy = old_shift(x, 2) - ax, old_shift(y, 2) - ay
    lim = tol * np.hypot(dx, dy)
    ok = (labels >= 0) & (old_shift(labels, -2) == labels) & (old_shift(labels, 2) == labels)
    for k in (-1, 0, 1):
        px, py = (old_shift(x, k), old_shift(y, k)) if k else (x, y)
        ok &= np.abs((px - ax) * dy - (py - ay) * dx) <= lim
    if not full_turn:
        ok[:2] = ok[-2:] = False
    return ok | old_shift(ok, 1) | old_shift(ok, -1) | old_shift(ok, 2) | old_shift(ok, -2)


def old_structure_mask(points: np.ndarray, good: np.ndarray, cl: OldRuns, link: np.ndarray,
                   full_turn: bool, beam_spacing: float,
                   params: PerceptionParams) -> tuple[np.ndarray, np.ndarray]:
    n = points.shape[0]
    mask = np.zeros(n, dtype=bool)
    n_min, l_min2, tol = params.line_min_beams, params.line_min_length_m ** 2, params.line_tol_m
    straight = old_locally_straight(points, cl.labels(n), tol, full_turn)
    st = old_runs_of(straight, link & straight & np.concatenate([straight[-1:], straight[:-1]]))
    long_enough = st.sizes >= n_min
    if long_enough.any():
        # bounding box, not chord: a run around the robot can end next to where it began
        q = points[st.order]
        box = (np.maximum.reduceat(q, st.starts) - np.minimum.reduceat(q, st.starts))
        long_enough &= (box * box).sum(axis=1) >= l_min2
    lines: list[int] = []
    for k in np.flatnonzero(long_enough).tolist():
        run = st.order[st.starts[k]:st.starts[k] + st.sizes[k]]
        for a, b in old_iepf_leaves(points[run], tol, n_min, l_min2):
            mask[run[a:b + 1]] = True
            lines.append(run[a])
            lines.append(run[b])
    rest = np.flatnonzero(good & ~mask)
    on_line = mask.copy()
    if not lines or rest.size == 0:
        return mask, on_line
    ends = points[lines]  # (2L, 2): first and last beam of every wall
    p0 = ends[0::2]
    seg = ends[1::2] - p0
    length = np.hypot(seg[:, 0], seg[:, 1])
    d = seg / length[:, None]
    q = points[rest]
    rel = q[:, None, :] - p0[None, :, :]  # (K, L, 2)
    off = np.abs(rel[..., 0] * d[None, :, 1] - rel[..., 1] * d[None, :, 0])
    along = rel[..., 0] * d[None, :, 0] + rel[..., 1] * d[None, :, 1]
    rho = np.hypot(q[:, 0], q[:, 1])[:, None]
    cross = np.abs(q[:, 0, None] * d[None, :, 1] - q[:, 1, None] * d[None, :, 0])  # rho |sin|
    grazing = cross < math.sin(min(1.5 * params.break_lambda, 0.5 * math.pi)) * rho
    # one beam step along the wall at this point: rho dphi / |sin(incidence)|
    step = rho * rho * beam_spacing / np.maximum(cross, 1e-9)
    ext = params.line_min_length_m + 4.0 * step
    near_end = (along >= -ext) & (along <= length[None, :] + ext)
    on_any = off <= tol
    mask[rest[(on_any & (near_end | grazing)).any(axis=1)]] = True
    on_line[rest[on_any.any(axis=1)]] = True
    return mask, on_line


def old_body_candidates(ranges: np.ndarray, good: np.ndarray, link: np.ndarray,
                    structure: np.ndarray, on_line: np.ndarray, full_turn: bool,
                    range_max: float, params: PerceptionParams) -> Candidates:
    n = ranges.shape[0]
    r = np.asarray(ranges, dtype=np.float64)
    free = good & ~structure
    runs = old_runs_of(free, link & free & np.concatenate([free[-1:], free[:-1]]))
    if len(runs):
        runs = runs.select(~np.logical_and.reduceat(on_line[runs.order], runs.starts))
    edges = np.stack([runs.first, runs.last], axis=1)  # (C, 2)
    nb = edges + np.array([-1, 1])
    outside = (nb < 0) | (nb >= n)
    rn = r[nb % n] if n else np.zeros_like(edges, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        # clear silhouette: nothing in front of the edge (no return, or farther)
        clear = (rn == np.inf) | (np.isfinite(rn) & ((rn > range_max)
                                                      | (rn > r[edges] + params.break_min_m)))
    if not full_turn:
        clear &= ~outside  # edge of a partial field of view: unknown beyond
    return Candidates(runs=runs, occluded=~clear)


# ---- tests -------------------------------------------------------------------------------


def _same_runs(a, b) -> None:
    assert np.array_equal(a.order, b.order) and a.order.dtype == b.order.dtype
    assert np.array_equal(a.starts, b.starts) and np.array_equal(a.sizes, b.sizes)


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
    rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
    ranges = ranges + rng.normal(0.0, data.draw(st.sampled_from([0.0, 0.005, 0.01, 0.03])), n)
    specials = rng.random(n) < data.draw(st.sampled_from([0.0, 0.02, 0.1]))
    ranges[specials] = rng.choice([math.nan, math.inf, -math.inf, 0.05, 9.0], specials.sum())
    return ranges, angles, full


@settings(max_examples=150, deadline=None)
@given(st.data())
def test_segmentation_matches_old_bit_for_bit(data: st.DataObject) -> None:
    ranges, angles, _ = _scan(data)
    n = ranges.shape[0]
    old = old_clusters(ranges, angles, RMIN, RMAX, P)
    new = clusters(ranges, angles, RMIN, RMAX, P)
    geometry = scan_geometry(angles, P)
    fast = clusters_in(ranges, geometry, RMIN, RMAX, P)
    assert old[3] == new[3] == geometry.full_turn
    for cl in (new[0], fast[0]):
        _same_runs(old[0], cl)
    for k in (1, 2):
        assert np.array_equal(old[k], new[k]) and np.array_equal(old[k], fast[k])
    cl, good, link, full = new
    rg = np.where(good, ranges, 0.0)
    assert np.array_equal(fast[3], rg)
    pts = np.stack([rg * np.cos(angles), rg * np.sin(angles)], axis=1)
    assert np.array_equal(rg[:, None] * geometry.unit, pts)
    spacing = abs(math.remainder(float(angles[1] - angles[0]), 2.0 * math.pi))
    assert geometry.spacing == spacing
    labels = cl.labels(n)
    assert np.array_equal(old_locally_straight(pts, labels, P.line_tol_m, full),
                          locally_straight(pts, labels, P.line_tol_m, full))
    o_mask, o_line = old_structure_mask(pts, good, old[0], link, full, spacing, P)
    mask, line = structure_mask(pts, good, cl, link, full, spacing, P)
    assert np.array_equal(o_mask, mask) and np.array_equal(o_line, line)
    c = body_candidates(ranges, good, link, mask, line, full, RMAX, P)
    try:
        o_c = old_body_candidates(ranges, good, link, mask, line, full, RMAX, P)
    except IndexError:
        # the old Runs.select left one start behind when it dropped every run (a scan of
        # nothing but walls) and crashed there; the new one returns no candidates
        assert len(c.runs) == 0 and c.occluded.shape == (0, 2)
        return
    _same_runs(o_c.runs, c.runs)
    assert np.array_equal(o_c.occluded, c.occluded)
    assert np.array_equal(o_c.runs.groups, c.runs.groups)
    assert np.array_equal(o_c.runs.first, c.runs.first)
    assert np.array_equal(o_c.runs.last, c.runs.last)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.booleans(), min_size=1, max_size=40), st.lists(st.booleans(), min_size=40,
       max_size=40), st.integers(0, 3))
def test_runs_and_windows_match_old_on_tiny_scans(inside: list[bool], cont: list[bool],
                                                  seed: int) -> None:
    n = len(inside)
    a, c = np.array(inside), np.array(cont[:n])
    _same_runs(old_runs_of(a, c), runs_of(a, c))
    rng = np.random.default_rng(seed)
    pts = rng.normal(0.0, 1.0, (n, 2))
    labels = rng.integers(-1, 2, n)
    for full in (False, True):
        assert np.array_equal(old_locally_straight(pts, labels, 0.5, full),
                              locally_straight(pts, labels, 0.5, full))
