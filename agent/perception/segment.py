"""Scan segmentation: range-jump clusters, straight static structure, body candidates.

Pure functions of one scan. Beams are visited in scan order; a full-turn scan is
circular (its last beam neighbours its first), so a body straddling the seam is one
cluster. Only returns within ``[range_min, range_max]`` join clusters: no-return
(``+inf`` or beyond range_max), too-close (``-inf`` or below range_min) and NaN beams
never do, and they always break a cluster.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from agent.perception.params import PerceptionParams

__all__ = ["Candidates", "Runs", "ScanGeometry", "body_candidates", "break_threshold", "clusters",
           "is_full_turn", "locally_straight", "runs_of", "scan_geometry", "structure_mask"]


def _wrap(a: np.ndarray) -> np.ndarray:
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


def _full_turn(dphi: np.ndarray) -> bool:
    """dphi (B,): |spacing| from each beam to the next, the last one closing the circle.
    Full turn: the closing gap is at most 1.5 mean spacings and the spacings sum to 2 pi."""
    n = dphi.shape[0]
    if n < 3:
        return False
    inner = float(dphi[:-1].sum())
    return float(dphi[-1]) <= 1.5 * inner / (n - 1) and inner + float(dphi[-1]) > 6.0


def is_full_turn(angles: np.ndarray) -> bool:
    """True when the beams angles (B,) rad cover the whole circle, so the last beam
    neighbours the first."""
    a = np.asarray(angles, dtype=np.float64)
    return _full_turn(np.abs(_wrap(np.concatenate([a[1:], a[:1]]) - a)))


def break_threshold(rho: np.ndarray, dphi: np.ndarray, params: PerceptionParams) -> np.ndarray:
    """Largest range difference (m) that still connects two beams dphi (rad) apart at rho (m).

    ``rho sin(dphi) / sin(lambda - dphi) + 3 sigma``, at least ``break_min_m``; beams as
    far apart as lambda or more connect only within the floor.
    """
    lam = params.break_lambda
    room = lam - dphi
    safe = np.where(room > 1e-9, room, 1.0)
    adaptive = np.where(room > 1e-9, rho * np.sin(dphi) / np.sin(safe), 0.0)
    return np.maximum(adaptive + 3.0 * params.range_noise_std, params.break_min_m)


@dataclass(frozen=True)
class ScanGeometry:
    """Everything about a scan that depends only on its beam angles (and the params):
    a LiDAR's beams are the same scan after scan, so this is computed once per layout.

    angles (B,) rad; unit (B, 2) ``[cos, sin]`` of every beam; dphi (B,) |spacing| from
    the previous beam (dphi[0] closes the circle); full_turn; spacing (rad) between the
    first two beams; sin_dphi, sin_room (B,): numerator and denominator factors of
    :func:`break_threshold`; wide (B,) bool or None when empty: beams as far apart as
    break_lambda or more from the previous one (their adaptive term is 0).
    """

    angles: np.ndarray
    unit: np.ndarray
    dphi: np.ndarray
    full_turn: bool
    spacing: float
    sin_dphi: np.ndarray
    sin_room: np.ndarray
    wide: np.ndarray | None

    def break_threshold(self, rho: np.ndarray, params: PerceptionParams) -> np.ndarray:
        """:func:`break_threshold` of rho (B,) m at this layout's dphi, bit for bit."""
        adaptive = rho * self.sin_dphi / self.sin_room
        if self.wide is not None:
            adaptive[self.wide] = 0.0
        return np.maximum(adaptive + 3.0 * params.range_noise_std, params.break_min_m)


def scan_geometry(angles: np.ndarray, params: PerceptionParams) -> ScanGeometry:
    """The :class:`ScanGeometry` of beam angles (B,) rad (finite; the caller checks)."""
    a = np.asarray(angles, dtype=np.float64)
    n = a.shape[0]
    dphi = np.abs(_wrap(a - _shift(a, -1))) if n else np.zeros(0)
    room = params.break_lambda - dphi
    narrow = room > 1e-9
    unit = np.stack([np.cos(a), np.sin(a)], axis=1)
    spacing = abs(math.remainder(float(a[1] - a[0]), 2.0 * math.pi)) if n > 1 else 0.0
    return ScanGeometry(angles=a, unit=unit, dphi=dphi,
                        full_turn=_full_turn(_shift(dphi, 1)) if n else False,
                        spacing=spacing, sin_dphi=np.sin(dphi),
                        sin_room=np.sin(np.where(narrow, room, 1.0)),
                        wide=None if np.count_nonzero(narrow) == n else ~narrow)


@dataclass(frozen=True)
class Runs:
    """Runs of consecutive beams, circular on a full turn.

    order (K,) beam indices, run after run, each run in scan order (a run across the
    seam of a full turn continues from the last beam to the first); starts (R,) offset
    of every run in order; sizes (R,) beams per run (>= 1).
    """

    order: np.ndarray
    starts: np.ndarray
    sizes: np.ndarray

    def __len__(self) -> int:
        return int(self.sizes.shape[0])

    @cached_property
    def first(self) -> np.ndarray:
        """(R,) first beam of every run."""
        return self.order[self.starts]

    @cached_property
    def last(self) -> np.ndarray:
        """(R,) last beam of every run."""
        return self.order[self.starts + self.sizes - 1]

    @cached_property
    def groups(self) -> np.ndarray:
        """(K,) run index of every entry of order."""
        return np.arange(len(self)).repeat(self.sizes)

    def split(self) -> list[np.ndarray]:
        """Beam indices of every run."""
        return np.split(self.order, self.starts[1:]) if len(self) else []

    def labels(self, n: int) -> np.ndarray:
        """(n,) run index of every beam, -1 outside every run."""
        out = np.full(n, -1, dtype=np.int64)
        out[self.order] = self.groups
        return out

    def select(self, keep: np.ndarray) -> Runs:
        """The runs where keep (R,) is true (self when that is all of them)."""
        if np.count_nonzero(keep) == keep.shape[0]:
            return self
        sizes = self.sizes[keep]
        order = self.order[keep.repeat(self.sizes)]
        starts = np.zeros(sizes.shape[0], np.int64)
        np.cumsum(sizes[:-1], out=starts[1:])
        return Runs(order, starts, sizes)


def runs_of(inside: np.ndarray, cont: np.ndarray) -> Runs:
    """Maximal runs of beams where inside (B,) holds; cont (B,) bool says beam i continues
    the run of beam i - 1 (cont[0]: of beam B - 1, for a full turn; caller sets it False
    otherwise). Beams inside with cont False start a run."""
    n = inside.shape[0]
    start = inside & ~cont
    s = start.nonzero()[0]
    if s.size == 0:
        if n and np.count_nonzero(inside) == n:  # a closed ring without a single break
            return Runs(np.arange(n), np.zeros(1, np.int64), np.array([n]))
        return Runs(np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, np.int64))
    # rotate to the first start: a run across the seam becomes contiguous at the end
    order = inside.nonzero()[0]
    if s[0]:
        k = int(order.searchsorted(s[0]))
        order = np.concatenate([order[k:], order[:k]])
    starts = start[order].nonzero()[0]
    sizes = np.empty_like(starts)
    np.subtract(starts[1:], starts[:-1], out=sizes[:-1])
    sizes[-1] = order.shape[0] - starts[-1]
    return Runs(order, starts, sizes)


def clusters(ranges: np.ndarray, angles: np.ndarray, range_min: float, range_max: float,
             params: PerceptionParams) -> tuple[Runs, np.ndarray, np.ndarray, bool]:
    """Clusters of one scan: (runs, good (B,) bool, link (B,) bool, full_turn).

    ranges (B,) m REP-117, angles (B,) rad. good: returns within [range_min, range_max];
    link[i]: beam i joins beam i - 1 (both good, range jump within
    :func:`break_threshold`; link[0] joins the last beam, on a full turn only).
    """
    r = np.asarray(ranges, dtype=np.float64)
    geometry = scan_geometry(angles, params)
    runs, good, link, _ = clusters_in(r, geometry, range_min, range_max, params)
    return runs, good, link, geometry.full_turn


def clusters_in(ranges: np.ndarray, geometry: ScanGeometry, range_min: float,
                range_max: float,
                params: PerceptionParams) -> tuple[Runs, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`clusters` on a precomputed layout: (runs, good, link, rg), rg (B,) the
    ranges of good beams and 0 elsewhere. ranges (B,) float64."""
    r = ranges
    n = r.shape[0]
    with np.errstate(invalid="ignore"):
        good = np.isfinite(r) & (r >= range_min) & (r <= range_max)
    rg = np.where(good, r, 0.0)
    if n == 0:
        return runs_of(good, good), good, good.copy(), rg
    prev = _shift(rg, -1)
    thr = geometry.break_threshold(np.minimum(rg, prev), params)
    link = good & _shift(good, -1) & (np.abs(rg - prev) <= thr)
    if not geometry.full_turn or n == 1:
        link[0] = False
    return runs_of(good, link), good, link, rg


def _iepf_leaves(q: np.ndarray, runs: Runs, candidate: np.ndarray, tol: float, n_min: int,
                 l_min2: float) -> list[tuple[int, int]]:
    """Iterative end-point fit of the candidate (R,) bool runs of points q (K, 2) (runs
    index q: q is the runs' points in order): (first, last) index pairs into q of pieces
    straight within tol that could be walls (at least n_min points, chord^2 at least
    l_min2); shorter pieces are not split further, since no part of them can be a wall.
    A piece is split where its distance to the chord (times the chord) peaks, at the
    first such point; a closed loop (zero chord) in the middle. The first split of every
    run is computed for all runs at once (most runs are one straight wall)."""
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
    fl, ll, dxl, dyl = first.tolist(), last.tolist(), dx.tolist(), dy.tolist()
    pl, al = peak.tolist(), at.tolist()
    for k in candidate.nonzero()[0].tolist():
        a = fl[k]
        _iepf_decide(a, ll[k], dxl[k], dyl[k], pl[k], al[k] - a, tol, l_min2, stack, leaves)
    while stack:
        a, b = stack.pop()
        if b - a + 1 < n_min:
            continue
        px, py = float(xs[a]), float(ys[a])
        ux, uy = float(xs[b]) - px, float(ys[b]) - py
        if b - a < _SCALAR_PIECE:
            m, peak_m = _peak_scalar(xs[a:b + 1].tolist(), ys[a:b + 1].tolist(), px, py, ux, uy)
        else:
            # |(x - px) uy - (y - py) ux|, operation for operation, in two buffers
            c = xs[a:b + 1] - px
            c *= uy
            t = ys[a:b + 1] - py
            t *= ux
            c -= t
            np.abs(c, out=c)
            m = int(c.argmax())
            peak_m = float(c[m])
        _iepf_decide(a, b, ux, uy, peak_m, m, tol, l_min2, stack, leaves)
    return leaves


#: pieces shorter than this many points are split on Python floats: fewer numpy calls
_SCALAR_PIECE = 24


def _peak_scalar(xs: list[float], ys: list[float], px: float, py: float, ux: float,
                 uy: float) -> tuple[int, float]:
    """(first index, value) of the largest ``|(x - px) uy - (y - py) ux|``: the same IEEE
    operations as the array form, so the same bits (for finite points, as wall candidates
    are: they come from good beams)."""
    best_m, best = 0, -1.0
    for m, (x, y) in enumerate(zip(xs, ys, strict=True)):
        c = abs((x - px) * uy - (y - py) * ux)
        if c > best:
            best_m, best = m, c
    return best_m, best


def _iepf_decide(a: int, b: int, dx: float, dy: float, peak: float, m: int, tol: float,
                 l_min2: float, stack: list[tuple[int, int]],
                 leaves: list[tuple[int, int]]) -> None:
    """One IEPF step on the piece a..b with chord (dx, dy), whose largest chord distance
    times chord, peak, is first reached at a + m: split it (onto stack) or keep it."""
    length = math.hypot(dx, dy)
    if length == 0.0:  # a closed loop: split in the middle
        if b - a >= 2:
            stack.extend(((a + (b - a) // 2, b), (a, a + (b - a) // 2)))
    elif peak > tol * length:
        stack.append((a + m, b))
        stack.append((a, a + m))
    elif length * length >= l_min2:
        leaves.append((a, b))


def _shift(a: np.ndarray, k: int) -> np.ndarray:
    """out[i] = a[(i + k) mod B] (cheaper than np.roll)."""
    return np.concatenate([a[k:], a[:k]])


def _ring(a: np.ndarray) -> np.ndarray:
    """a (B, ...) padded circularly by two on each side: out[j] = a[(j - 2) mod B], so
    ``_shift(a, k)`` is the view ``out[2 + k:2 + k + B]`` (B >= 1)."""
    n = a.shape[0]
    if n >= 2:
        return np.concatenate([a[n - 2:], a, a[:2]])
    return a[np.arange(-2, n + 2) % n]


def locally_straight(points: np.ndarray, labels: np.ndarray, tol: float,
                     full_turn: bool) -> np.ndarray:
    """(B,) bool: beams covered by a window of 5 beams of one cluster whose three inner
    points lie within tol of the chord between its outer two (a cheap filter: only
    such runs can hold a wall, and IEPF then checks each run as a whole)."""
    n = labels.shape[0]
    if n == 0:
        return np.zeros(0, dtype=bool)
    xe, ye, le = _ring(points[:, 0]), _ring(points[:, 1]), _ring(labels)
    ax, ay = xe[:n], ye[:n]  # beam i - 2
    dx, dy = xe[4:] - ax, ye[4:] - ay  # to beam i + 2
    lim = tol * np.hypot(dx, dy)
    ok = (labels >= 0) & (le[:n] == labels) & (le[4:] == labels)
    for k in (1, 2, 3):  # beams i - 1, i, i + 1
        ok &= np.abs((xe[k:k + n] - ax) * dy - (ye[k:k + n] - ay) * dx) <= lim
    if not full_turn:
        ok[:2] = ok[-2:] = False
    oe = _ring(ok)
    return oe[:n] | oe[1:n + 1] | oe[2:n + 2] | oe[3:n + 3] | oe[4:]


def structure_mask(points: np.ndarray, good: np.ndarray, cl: Runs, link: np.ndarray,
                   full_turn: bool, beam_spacing: float,
                   params: PerceptionParams) -> tuple[np.ndarray, np.ndarray]:
    """(B,) bool beams on walls (static structure), and (B,) bool beams that lie on the
    infinite line of a wall (within line_tol_m; a superset, see :func:`body_candidates`).

    points (B, 2) m in the sensor frame; good, cl, link from :func:`clusters`. A wall
    is a straight run (within line_tol_m, by iterative end-point fit) of at least
    line_min_beams beams and line_min_length_m. Other good beams on the line of a wall
    (within line_tol_m) join it when they continue it (within line_min_length_m plus four
    beam steps along the wall of its ends: corners, wall ends cut by a break) or when
    the beam grazes the line at less than 1.5 break_lambda (the far part of a wall seen
    edge-on breaks into pieces). beam_spacing (rad) is the mean angle between beams.
    """
    n = points.shape[0]
    mask = np.zeros(n, dtype=bool)
    n_min, l_min2, tol = params.line_min_beams, params.line_min_length_m ** 2, params.line_tol_m
    straight = locally_straight(points, cl.labels(n), tol, full_turn)
    # (runs_of reads cont only where straight holds, so cont need not repeat it)
    st = runs_of(straight, link & np.concatenate([straight[-1:], straight[:-1]]))
    long_enough = st.sizes >= n_min
    walls: list[tuple[int, int]] = []
    if np.count_nonzero(long_enough):
        # bounding box, not chord: a run around the robot can end next to where it began
        q = points[st.order]
        box = (np.maximum.reduceat(q, st.starts) - np.minimum.reduceat(q, st.starts))
        box *= box
        long_enough &= box[:, 0] + box[:, 1] >= l_min2
        if np.count_nonzero(long_enough):
            walls = _iepf_leaves(q, st, long_enough, tol, n_min, l_min2)
    if not walls:
        return mask, mask.copy()
    ends = np.array(walls)  # (L, 2): first and last index into q of every wall
    # beams of the walls at once: +1 at the first index of every wall, -1 past its last
    bins = q.shape[0] + 1
    cover = (np.bincount(ends[:, 0], minlength=bins)
             - np.bincount(ends[:, 1] + 1, minlength=bins))
    mask[st.order[cover.cumsum()[:-1] > 0]] = True
    rest = (good & ~mask).nonzero()[0]
    on_line = mask.copy()
    if rest.size == 0:
        return mask, on_line
    p0 = q[ends[:, 0]]
    seg = q[ends[:, 1]] - p0
    length = np.hypot(seg[:, 0], seg[:, 1])
    d = seg / length[:, None]
    q = points[rest]
    rel = q[:, None, :] - p0[None, :, :]  # (K, L, 2)
    on_any = np.abs(rel[..., 0] * d[None, :, 1] - rel[..., 1] * d[None, :, 0]) <= tol
    hit = np.logical_or.reduce(on_any, axis=1)
    on_line[rest[hit]] = True
    # the rest of the test only for the beams on some wall's line (usually few)
    lined = hit.nonzero()[0]
    if lined.size == 0:
        return mask, on_line
    q, rel, on_any = q[lined], rel[lined], on_any[lined]
    along = rel[..., 0] * d[None, :, 0] + rel[..., 1] * d[None, :, 1]
    rho = np.hypot(q[:, 0], q[:, 1])[:, None]
    cross = np.abs(q[:, 0, None] * d[None, :, 1] - q[:, 1, None] * d[None, :, 0])  # rho |sin|
    grazing = cross < math.sin(min(1.5 * params.break_lambda, 0.5 * math.pi)) * rho
    # one beam step along the wall at this point: rho dphi / |sin(incidence)|
    step = rho * rho * beam_spacing / np.maximum(cross, 1e-9)
    ext = params.line_min_length_m + 4.0 * step
    near_end = (along >= -ext) & (along <= length[None, :] + ext)
    mask[rest[lined[np.logical_or.reduce(on_any & (near_end | grazing), axis=1)]]] = True
    return mask, on_line


#: from the first / last beam of a run to the beam beyond it
_OUTWARD = np.array([-1, 1])


@dataclass(frozen=True)
class Candidates:
    """Body candidates: runs of clustered, non-structure beams.

    runs: the candidates' beams; occluded (C, 2) bool: whether the first / last edge may
    be hidden (the neighbouring beam is closer, invalid, too-close or outside a partial
    field of view), so the visible arc may be partial.
    """

    runs: Runs
    occluded: np.ndarray

    @property
    def beams(self) -> list[np.ndarray]:
        return self.runs.split()


def body_candidates(ranges: np.ndarray, good: np.ndarray, link: np.ndarray,
                    structure: np.ndarray, on_line: np.ndarray, full_turn: bool,
                    range_max: float, params: PerceptionParams) -> Candidates:
    """Split every cluster into runs of non-structure beams and flag their edges.

    A run whose every beam lies on the line of some wall is a piece of wall cut off by
    shadows or breaks, not a body, and is dropped (a disc cannot put two or more beams
    within line_tol_m of a line unless it touches that line).
    """
    n = ranges.shape[0]
    r = np.asarray(ranges, dtype=np.float64)
    free = good & ~structure
    # (runs_of reads cont only where free holds, so cont need not repeat it)
    runs = runs_of(free, link & np.concatenate([free[-1:], free[:-1]]))
    if len(runs):
        runs = runs.select(~np.logical_and.reduceat(on_line[runs.order], runs.starts))
    edges = np.empty((len(runs), 2), dtype=runs.order.dtype)  # (C, 2)
    edges[:, 0] = runs.first
    edges[:, 1] = runs.last
    nb = edges + _OUTWARD
    outside = (nb < 0) | (nb >= n)
    rn = r[nb % n] if n else np.zeros_like(edges, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        # clear silhouette: nothing in front of the edge (no return, or farther)
        clear = (rn == np.inf) | (np.isfinite(rn) & ((rn > range_max)
                                                      | (rn > r[edges] + params.break_min_m)))
    if not full_turn:
        clear &= ~outside  # edge of a partial field of view: unknown beyond
    return Candidates(runs=runs, occluded=~clear)
