"""The pruned LiDAR path: which (robot, beam, primitive) triples to evaluate, and the kernels.

Split from :mod:`sim_world.lidar.cast`, which keeps the sensor model, the public entry points
and the brute-force :func:`~sim_world.lidar.cast.cast_scans_dense`. :class:`ScanGeometry`
holds what depends only on the beam layout and the map (beam angles, segment edges and
lengths, the map's coordinate scale); the (robot, primitive) pairs within reach and the runs
of beams their angular intervals cover are worked out as arrays (:func:`_vector_runs`: discs
and segments expanded in one pass, per-pair values gathered with one ``take`` per kind), and
only those triples go through the elementwise kernels.

The kernels are the dense path's, on the same operands, so every range equals the dense
path's (tests/sim_world/test_sim_perf_lidar.py); only the sign of a zero range may differ,
as the minimum is taken in another order. The triples reach ``np.minimum.at`` in a fixed
order (discs, segments off their line, segments through the sensor; each pair's run, then
each pair's wrapped piece), so a scan's bytes do not depend on the call.
"""

from __future__ import annotations

import math

import numpy as np

from sim_world.lidar.spec import ScanGeometry

__all__ = ["crossing_t", "disc_t", "pruned_ranges", "segment_t"]

# kernel of a group of triples: disc_t on [relx, rely, c]; crossing_t on [ax, ay, ex, ey,
# elen, cross(a, e)] (sensor off the segment's line); segment_t on the first five
DISC, CROSSING, COLLINEAR = 0, 1, 2
#: (kernel, first triple, end triple, per-triple values (k, T)), in minimum.at order
Group = tuple[int, int, int, np.ndarray]

_TWO_PI = 2.0 * math.pi
# |cross(direction, edge)| below this (relative to the edge length) means ray || segment
_PARALLEL_EPS = 1e-12
# a sensor closer than this (times the world's coordinate scale) to a primitive (disc
# surface, segment line) has every beam intersected: its angular interval is ill-conditioned
_NEAR_REL = 1e-6


def pruned_ranges(p: np.ndarray, d: np.ndarray, idx: np.ndarray, geo: ScanGeometry) -> np.ndarray:
    """(R, B) float64 true ranges (inf: no return) of checked poses, discs, self indices."""
    n_r, beams = p.shape[0], geo.beams
    theta = p[:, 2:3] + geo.angles[None, :]
    dirs = np.empty((2, n_r * beams))
    np.cos(theta, out=dirs[0].reshape(n_r, beams))
    np.sin(theta, out=dirs[1].reshape(n_r, beams))
    out = np.empty(n_r * beams)
    out.fill(np.inf)
    if n_r == 0:
        return out.reshape(0, beams)
    scale = 1.0 + max(float(np.abs(np.concatenate([p[:, :2], d[:, :2]])).max()), geo.map_abs)
    tol = _NEAR_REL * scale
    reach = geo.cutoff + tol
    rounds = np.vstack([d, geo.circles]) if geo.circles.shape[0] else d
    if rounds.shape[0] + geo.sx.shape[0] == 0:
        return out.reshape(n_r, beams)
    flat, groups = _vector_runs(p, rounds, idx, geo, reach, tol)
    dd = np.take(dirs, flat, axis=1)  # not dirs[:, flat]: that is several times slower
    ts = []
    for kind, t0, t1, v in groups:
        dx, dy = dd[0, t0:t1], dd[1, t0:t1]
        if kind == DISC:
            ts.append(disc_t(dx, dy, v[0], v[1], v[2]))
        elif kind == CROSSING:
            ts.append(crossing_t(dx, dy, *v))
        else:
            ts.append(segment_t(dx, dy, *v[:5]))
    if ts:
        np.minimum.at(out, flat, ts[0] if len(ts) == 1 else np.concatenate(ts))
    return out.reshape(n_r, beams)


def _vector_runs(
    p: np.ndarray, rounds: np.ndarray, idx: np.ndarray, geo: ScanGeometry, reach: float,
    tol: float,
) -> tuple[np.ndarray, list[Group]]:
    """Flat (robot * B + beam) index of every triple to evaluate, and the groups of triples.

    p (R, 3) poses, rounds (K, 3) discs then map circles, idx (R,) own body (-1: none);
    reach: m, primitives farther than this are skipped; tol: m, closer than this the
    sensor takes every beam.
    """
    # per kind: kernel values (k, P), robot (P,), [yaw, start, width] (3, P), every beam (P,)
    kinds = []
    if rounds.shape[0]:
        kinds.append(_disc_pairs(p, rounds, idx, reach, tol))
    if geo.sx.shape[0]:
        kinds.append(_segment_pairs(p, geo, reach, tol))
    if len(kinds) == 1:
        robot, q, every = kinds[0][1:]
    else:
        robot, q, every = (np.concatenate([k[i] for k in kinds], axis=-1) for i in (1, 2, 3))
    n_d = kinds[0][0].shape[1] if rounds.shape[0] else 0
    spans = [(0, n_d, DISC)] if rounds.shape[0] else []  # pairs of each group, in run order
    segs = None
    if geo.sx.shape[0]:
        near = kinds[-1][3]
        if np.count_nonzero(near):  # segments through the sensor: full kernel, own group
            segs = np.concatenate([np.flatnonzero(~near), np.flatnonzero(near)])
            n_far = segs.size - int(np.count_nonzero(near))
            spans += [(n_d, n_d + n_far, CROSSING), (n_d + n_far, every.size, COLLINEAR)]
        else:
            spans.append((n_d, every.size, CROSSING))
    flat, ends, pair = _beam_runs(q, every, robot, spans, segs, n_d, geo)
    groups: list[Group] = []
    r0 = t0 = 0  # first run, first triple of the group
    for lo, hi, kind in spans:
        r1 = r0 + 2 * (hi - lo)
        t1 = int(ends[r1 - 1]) if r1 else 0
        cn = np.diff(ends[r0:r1], prepend=t0)  # the group's run lengths
        vals, first = (kinds[0][0], 0) if kind == DISC else (kinds[-1][0], n_d)
        groups.append((kind, t0, t1, np.take(vals, pair[r0:r1] - first, axis=1).repeat(cn, axis=1)))
        r0, t0 = r1, t1
    return flat, groups


def _disc_pairs(
    p: np.ndarray, rounds: np.ndarray, idx: np.ndarray, reach: float, tol: float
) -> tuple[np.ndarray, ...]:
    """(robot, disc) pairs within reach: [relx, rely, c] (3, P), robot, [yaw, start, width]
    (3, P), near. A robot's own body (``idx``) is never a candidate."""
    n_k = rounds.shape[0]
    g = np.empty((3, p.shape[0], n_k))
    relx = np.subtract(rounds[None, :, 0], p[:, None, 0], out=g[0])  # (R, K)
    rely = np.subtract(rounds[None, :, 1], p[:, None, 1], out=g[1])
    dist = np.hypot(relx, rely, out=g[2])
    keep = dist - rounds[None, :, 2] <= reach
    rows = (idx >= 0).nonzero()[0]
    keep[rows, idx[rows]] = False
    fk = keep.ravel().nonzero()[0]
    v = np.take(g.reshape(3, -1), fk, axis=1)
    relx, rely, dist = v
    ri, ki = np.divmod(fk, n_k)
    r = rounds[:, 2][ki]
    near = dist <= r + tol  # inside or on the rim: every beam
    half = np.arcsin(np.minimum(r / np.where(near, np.inf, dist), 1.0))
    q = np.empty((3, fk.size))
    q[0] = p[:, 2][ri]
    np.subtract(np.arctan2(rely, relx), half, out=q[1])
    np.multiply(2.0, half, out=q[2])
    c = relx * relx + rely * rely - r**2
    v[2] = c
    return v, ri, q, near


def _segment_pairs(
    p: np.ndarray, geo: ScanGeometry, reach: float, tol: float
) -> tuple[np.ndarray, ...]:
    """(robot, segment) pairs within reach: [ax, ay, ex, ey, elen, cross(a, e)] (6, P),
    robot, [yaw, start, width] (3, P), near: the sensor is on (or by) the segment's line."""
    n_s = geo.sx.shape[0]
    g = np.empty((6, p.shape[0], n_s))
    ax = np.subtract(geo.sx[None, :], p[:, None, 0], out=g[0])  # (R, S)
    ay = np.subtract(geo.sy[None, :], p[:, None, 1], out=g[1])
    ex, ey = geo.ex[None, :], geo.ey[None, :]
    g[2], g[3], g[4] = ex, ey, geo.elen[None, :]
    u = np.maximum(-(ax * ex + ay * ey) / geo.e2[None, :], 0.0)
    np.minimum(u, 1.0, out=u)
    fk = (np.hypot(ax + u * ex, ay + u * ey) <= reach).ravel().nonzero()[0]
    v = np.take(g.reshape(6, -1), fk, axis=1)
    ax, ay, ex, ey, elen, num_t = v
    ri = fk // n_s
    bx, by = ax + ex, ay + ey  # far end from the origin
    np.subtract(ax * ey, ay * ex, out=num_t)  # cross(a, e): per pair, the same for every beam
    near = np.abs(num_t) <= tol * elen
    a1 = np.arctan2(ay, ax)
    sweep = np.arctan2(ax * by - ay * bx, ax * bx + ay * by)  # signed angle end 1 -> end 2
    q = np.empty((3, fk.size))
    q[0] = p[:, 2][ri]
    np.add(a1, sweep, out=q[1])
    np.copyto(q[1], a1, where=sweep >= 0.0)
    np.abs(sweep, out=q[2])
    return v, ri, q, near


def _beam_runs(
    q: np.ndarray,
    every: np.ndarray,
    robot: np.ndarray,
    spans: list[tuple[int, int, int]],
    segs: np.ndarray | None,
    n_d: int,
    geo: ScanGeometry,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Expand angular intervals into runs of (robot, beam) triples.

    Per pair (P,): [yaw, start, width] (rad; interval [start, start + width] in the world
    frame, width < 2 pi), ``every`` (True: all beams), the robot index. Runs come group by
    group (``spans`` of pairs, after the segment pairs are put in the order ``segs`` when
    given): each group's pairs' runs, then their wrapped-around pieces past beam B - 1.
    Returns the flat index robot * B + beam of every beam whose angle lies in the padded
    interval, the cumulative run lengths and the pair of each run.
    """
    n = every.size
    beams = geo.beams
    if geo.single:  # a single beam: no interval arithmetic
        every = np.ones_like(every)
    off = np.mod(q[1] - q[0] - geo.off0, _TWO_PI)  # [0, 2 pi)
    end = off + q[2] + geo.pad2
    lohi = np.empty((2, 2, n))
    lohi[0, 0], lohi[1, 0] = off, end
    np.subtract(off, _TWO_PI, out=lohi[0, 1])
    np.subtract(end, _TWO_PI, out=lohi[1, 1])
    lohi /= geo.inc
    lo, hi = lohi.reshape(2, 2 * n)
    np.ceil(lo, out=lo)
    np.floor(hi, out=hi)
    np.maximum(lo, 0.0, out=lo)
    np.minimum(hi, beams - 1.0, out=hi)
    if np.count_nonzero(every):
        all_idx = every.nonzero()[0]
        lo[all_idx], hi[all_idx] = 0.0, beams - 1.0
        hi[all_idx + n] = -1.0
    ar = np.arange(n)
    if segs is not None:
        ar[n_d:] = segs + n_d
    order = np.concatenate([x for a, b, _ in spans for x in (ar[a:b], ar[a:b] + n)])
    lo, hi = np.take(lohi.reshape(2, 2 * n), order, axis=1)
    counts = np.maximum(hi - lo + 1.0, 0.0).astype(np.int64)
    ends = counts.cumsum()
    total = int(ends[-1]) if ends.size else 0
    pair = order % n
    base = robot[pair] * beams + lo.astype(np.int64) - (ends - counts)
    return base.repeat(counts) + np.arange(total), ends, pair


def disc_t(
    dx: np.ndarray, dy: np.ndarray, relx: np.ndarray, rely: np.ndarray, c: np.ndarray
) -> np.ndarray:
    """Entry distance along unit rays (dx, dy) into discs centred at rel from the origin.

    c = |rel|^2 - r^2 (< 0: origin inside, distance 0); inf where missed. Elementwise,
    broadcasting: the dense and the pruned paths share it, so they agree bit for bit.
    """
    b = dx * relx + dy * rely  # projection of the centre on the ray
    disc = b * b - c
    hit = (disc >= 0.0) & (b >= 0.0)
    t = b - np.sqrt(np.where(hit, disc, 0.0))
    return np.where(c <= 0.0, 0.0, np.where(hit, np.maximum(t, 0.0), np.inf))


def segment_t(
    dx: np.ndarray,
    dy: np.ndarray,
    ax: np.ndarray,
    ay: np.ndarray,
    ex: np.ndarray,
    ey: np.ndarray,
    elen: np.ndarray,
) -> np.ndarray:
    """Intersection distance of unit rays (dx, dy) with segments a + s e (a from the origin).

    Solves o + t d = a + s e by Cramer's rule; a ray collinear with a segment hits the
    nearer end (or 0 when the origin lies on it); inf where missed. Elementwise.
    """
    denom = dx * ey - dy * ex  # cross(d, e)
    num_t = ax * ey - ay * ex  # cross(a, e)
    num_s = ax * dy - ay * dx  # cross(a, d)
    parallel = np.abs(denom) <= _PARALLEL_EPS * elen
    safe = np.where(parallel, 1.0, denom)
    t = num_t / safe
    s = num_s / safe
    crossing = ~parallel & (t >= 0.0) & (s >= 0.0) & (s <= 1.0)
    t_cross = np.where(crossing, t, np.inf)
    # collinear: origin on the segment's line; distances to both ends along the ray
    collinear = parallel & (np.abs(num_s) <= 1e-9 * np.maximum(elen, 1.0))
    t1 = dx * ax + dy * ay
    t2 = t1 + dx * ex + dy * ey
    t_col = np.where(
        t1 * t2 <= 0.0, 0.0, np.where((t1 > 0.0) & (t2 > 0.0), np.minimum(t1, t2), np.inf)
    )
    return np.where(collinear, t_col, t_cross)


def crossing_t(
    dx: np.ndarray,
    dy: np.ndarray,
    ax: np.ndarray,
    ay: np.ndarray,
    ex: np.ndarray,
    ey: np.ndarray,
    elen: np.ndarray,
    num_t: np.ndarray,
) -> np.ndarray:
    """:func:`segment_t` for a sensor off the segment's line by more than ``_NEAR_REL``.

    There ``collinear`` is always False (it needs the sensor within 1e-9 of the line), so
    this is the crossing branch alone, with cross(a, e) precomputed per pair: same bits
    (where a ray is not parallel, ``safe`` is ``denom``, so dividing by ``denom`` is equal).
    ``num_t`` is overwritten.
    """
    denom = dx * ey
    denom -= dy * ex
    num_s = ax * dy
    num_s -= ay * dx
    crossing = np.abs(denom) > _PARALLEL_EPS * elen
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        t = np.divide(num_t, denom, out=num_t)
        s = np.divide(num_s, denom, out=num_s)
    crossing &= t >= 0.0
    crossing &= s >= 0.0
    crossing &= s <= 1.0
    t[~crossing] = np.inf
    return t
