"""Straight static structure in a scan: walls by iterative end-point fit, and the beams on
their lines (pure). See deploy/docs/perception.md (Method).

A wall is a straight run of clustered beams; a cheap five-beam window filter
(:func:`locally_straight`) picks the runs that can hold one, and IEPF checks each as a whole.
"""

from __future__ import annotations

import math

import numpy as np

from agent.perception.params import PerceptionParams
from agent.perception.segment import Runs, runs_of

__all__ = ["locally_straight", "structure_mask"]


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
    infinite line of a wall (within line_tol_m; a superset, see
    :func:`.segment.body_candidates`).

    points (B, 2) m in the sensor frame; good, cl, link from :func:`.segment.clusters`. A wall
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
