"""Scan segmentation: range-jump clusters and body candidates (walls: :mod:`.walls`).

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
from schemas.angles import wrap_angle

__all__ = ["Candidates", "Runs", "ScanGeometry", "body_candidates", "break_threshold", "clusters",
           "clusters_in", "is_full_turn", "runs_of", "scan_geometry"]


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
    return _full_turn(np.abs(wrap_angle(np.concatenate([a[1:], a[:1]]) - a)))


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
    dphi = np.abs(wrap_angle(a - _shift(a, -1))) if n else np.zeros(0)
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


def _shift(a: np.ndarray, k: int) -> np.ndarray:
    """out[i] = a[(i + k) mod B] (cheaper than np.roll)."""
    return np.concatenate([a[k:], a[:k]])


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
