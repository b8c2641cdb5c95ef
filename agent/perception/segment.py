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

import numpy as np

from agent.perception.params import PerceptionParams

__all__ = ["Candidates", "body_candidates", "break_threshold", "cluster_labels", "cluster_members",
           "is_full_turn", "locally_straight", "structure_mask"]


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


def cluster_labels(ranges: np.ndarray, angles: np.ndarray, range_min: float,
                   range_max: float, params: PerceptionParams) -> tuple[np.ndarray, np.ndarray]:
    """Cluster id per beam (B,) int (-1: not clustered) and the good-return mask (B,) bool.

    ranges (B,) m REP-117, angles (B,) rad. Cluster ids are 0..C-1 in order of their
    first beam; a cluster across the seam of a full turn keeps the id of its tail.
    """
    r = np.asarray(ranges, dtype=np.float64)
    n = r.shape[0]
    with np.errstate(invalid="ignore"):
        good = np.isfinite(r) & (r >= range_min) & (r <= range_max)
    if n == 0:
        return np.zeros(0, dtype=np.int64), good
    rg = np.where(good, r, 0.0)
    nxt = np.concatenate([rg[1:], rg[:1]])
    dphi = np.abs(_wrap(np.concatenate([angles[1:], angles[:1]]) - angles))
    thr = break_threshold(np.minimum(rg, nxt), dphi, params)
    link = good & np.concatenate([good[1:], good[:1]]) & (np.abs(nxt - rg) <= thr)
    if not _full_turn(dphi):
        link[-1] = False
    if n == 1:
        link[:] = False
    start = good & ~np.concatenate([link[-1:], link[:-1]])
    if not start.any():
        return np.where(good, 0, -1).astype(np.int64), good
    ids = np.cumsum(start) - 1
    first = int(np.argmax(start))
    ids[:first] = ids[-1]  # beams before the first start are the seam-crossing tail
    return np.where(good, ids, -1).astype(np.int64), good


def cluster_members(labels: np.ndarray) -> list[np.ndarray]:
    """Beam indices of every cluster, in scan order along the cluster (seam handled)."""
    n = labels.shape[0]
    count = int(labels.max()) + 1 if n and labels.max() >= 0 else 0
    sizes = np.bincount(labels[labels >= 0], minlength=count)
    prev = np.concatenate([labels[-1:], labels[:-1]])
    starts = np.flatnonzero((labels >= 0) & (prev != labels))
    out: list[np.ndarray] = [np.zeros(0, dtype=np.int64)] * count
    if starts.size == 0 and count == 1:  # a ring with no break at all
        return [np.arange(n)]
    for s in starts.tolist():
        c = int(labels[s])
        out[c] = (s + np.arange(sizes[c])) % n
    return out


def _iepf_leaves(pts: np.ndarray, tol: float, n_min: int, l_min2: float) -> list[tuple[int, int]]:
    """Iterative end-point fit: (first, last) index pairs of runs straight within tol that
    could be walls (at least n_min points, chord^2 at least l_min2); shorter runs are not
    split further, since no part of them can be a wall."""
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


def _shift(a: np.ndarray, k: int) -> np.ndarray:
    """out[i] = a[(i + k) mod B] (cheaper than np.roll)."""
    return np.concatenate([a[k:], a[:k]])


def locally_straight(points: np.ndarray, labels: np.ndarray, tol: float,
                     full_turn: bool) -> np.ndarray:
    """(B,) bool: beams covered by a window of 5 beams of one cluster whose three inner
    points lie within tol of the chord between its outer two (a cheap filter: only
    such runs can hold a wall, and IEPF then checks each run as a whole)."""
    x, y = points[:, 0], points[:, 1]
    ax, ay = _shift(x, -2), _shift(y, -2)
    dx, dy = _shift(x, 2) - ax, _shift(y, 2) - ay
    lim = tol * np.hypot(dx, dy)
    ok = (labels >= 0) & (_shift(labels, -2) == labels) & (_shift(labels, 2) == labels)
    for k in (-1, 0, 1):
        px, py = (_shift(x, k), _shift(y, k)) if k else (x, y)
        ok &= np.abs((px - ax) * dy - (py - ay) * dx) <= lim
    if not full_turn:
        ok[:2] = ok[-2:] = False
    return ok | _shift(ok, 1) | _shift(ok, -1) | _shift(ok, 2) | _shift(ok, -2)


def structure_mask(points: np.ndarray, good: np.ndarray, labels: np.ndarray,
                   members: list[np.ndarray], full_turn: bool, beam_spacing: float,
                   params: PerceptionParams) -> tuple[np.ndarray, np.ndarray]:
    """(B,) bool beams on walls (static structure), and (B,) bool beams that lie on the
    infinite line of a wall (within line_tol_m; a superset, see :func:`body_candidates`).

    points (B, 2) m in the sensor frame; good (B,) clustered returns; labels and
    members from :func:`cluster_labels` / :func:`cluster_members`. A wall is a straight
    run (within line_tol_m, by iterative end-point fit) of at least line_min_beams
    beams and line_min_length_m. Other good beams on the line of a wall (within
    line_tol_m) join it when they continue it (within line_min_length_m plus four beam
    steps along the wall of its ends: corners, wall ends cut by a break) or when the
    beam grazes the line at less than 1.5 break_lambda (the far part of a wall seen
    edge-on breaks into pieces). beam_spacing (rad) is the mean angle between beams.
    """
    mask = np.zeros(points.shape[0], dtype=bool)
    n_min, l_min2, tol = params.line_min_beams, params.line_min_length_m ** 2, params.line_tol_m
    straight = locally_straight(points, labels, tol, full_turn)
    lines: list[int] = []
    for idx in members:
        if idx.shape[0] < n_min:
            continue
        # a cluster smaller than a wall could be holds no wall (most bodies stop here)
        box = points[idx].max(axis=0) - points[idx].min(axis=0)
        if float(box @ box) < l_min2:
            continue
        flags = straight[idx]
        if not flags.any():
            continue
        edges = np.flatnonzero(np.diff(np.concatenate([[0], flags.astype(np.int8), [0]])))
        for s0, s1 in zip(edges[0::2].tolist(), edges[1::2].tolist(), strict=True):
            if s1 - s0 < n_min:
                continue
            run = idx[s0:s1]
            pts = points[run]
            for a, b in _iepf_leaves(pts, tol, n_min, l_min2):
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


@dataclass(frozen=True)
class Candidates:
    """Body candidates: runs of clustered, non-structure beams.

    beams: list of (k,) beam indices in scan order; occluded (C, 2) bool: whether the
    first / last edge may be hidden (the neighbouring beam is closer, invalid,
    too-close or outside a partial field of view), so the visible arc may be partial.
    """

    beams: list[np.ndarray]
    occluded: np.ndarray


def body_candidates(ranges: np.ndarray, labels: np.ndarray, members: list[np.ndarray],
                    structure: np.ndarray, on_line: np.ndarray, full_turn: bool,
                    range_max: float, params: PerceptionParams) -> Candidates:
    """Split every cluster into runs of non-structure beams and flag their edges.

    A run whose every beam lies on the line of some wall is a piece of wall cut off by
    shadows or breaks, not a body, and is dropped (a disc cannot put two or more beams
    within line_tol_m of a line unless it touches that line).
    """
    n = ranges.shape[0]
    r = np.asarray(ranges, dtype=np.float64)
    runs: list[np.ndarray] = []
    for idx in members:
        free = ~structure[idx]
        if not free.any():
            continue
        if free.all():
            pieces = [idx]
        else:
            edges = np.flatnonzero(np.diff(np.concatenate([[0], free.astype(np.int8), [0]])))
            pieces = [idx[a:b] for a, b in zip(edges[0::2], edges[1::2], strict=True)]
        runs.extend(run for run in pieces if not on_line[run].all())
    occluded = np.ones((len(runs), 2), dtype=bool)
    gap = params.break_min_m
    for k, run in enumerate(runs):
        for side, (edge, nb) in enumerate(((run[0], run[0] - 1), (run[-1], run[-1] + 1))):
            if not full_turn and (nb < 0 or nb >= n):
                continue  # edge of a partial field of view: unknown beyond
            nb %= n
            rn = r[nb]
            # clear silhouette: nothing in front of the edge (no return, or farther)
            if rn == np.inf or (np.isfinite(rn) and (rn > range_max or rn > r[edge] + gap)):
                occluded[k, side] = False
    return Candidates(beams=runs, occluded=occluded)
