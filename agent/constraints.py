"""D(theta_n): the largest safe invariant-set radius along every candidate direction.

NAVIGATOR_MATH section 2. A candidate disc has centre ``d u_n`` and radius d. A point
Q is clear of it, inflated by r, iff ``|Q|^2 - r^2 > 2 d (Q.u_n + r)``. With
``h(Q) = 2 (Q.u_n + r) / (|Q|^2 - r^2)`` (for ``|Q| > r``) that reads ``d < 1/h``
when ``h > 0`` and "always" otherwise, so

    D(theta_n) = 1 / max_m h_nm        (clipped to [0, range_max]).

This reciprocal form is why the computation is fast: ``h`` is linear in
``(cos theta_n, sin theta_n, 1)``, so the whole static rule is one
(N x 3) @ (3 x M) product and one max, with no masking and no division per pair.
A moving point sweeps ``Q(tau) = P + tau v``, ``tau in [0, T]``; its constraint is the
max of h over the segment, attained at an end (both ends join the static product)
or at a critical point, evaluated in closed form only for the (direction, point)
pairs whose provable upper bound could beat the current max.
"""

from __future__ import annotations

import numpy as np

from agent.params import VelocityMode
from agent.scan import MeasurementSet

__all__ = ["compute_D", "direction_basis", "lift_static", "swept_h"]


def direction_basis(directions: np.ndarray) -> np.ndarray:
    """(N, 3) rows ``[cos theta_n, sin theta_n, 1]`` for directions (N,) rad."""
    d = np.asarray(directions, dtype=float)
    return np.stack([np.cos(d), np.sin(d), np.ones_like(d)], axis=1)


def lift_static(points: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """(3, K) lifted points ``[2x/b, 2y/b, 2r/b]``, ``b = |P|^2 - r^2 > 0`` (caller checks).

    ``basis @ lift_static(P, r)`` is h for every (direction, point) pair.
    """
    b = np.einsum("ij,ij->i", points, points) - radii * radii
    inv = 2.0 / b
    return np.stack([points[:, 0] * inv, points[:, 1] * inv, radii * inv])


def swept_h(
    cos_t: np.ndarray,
    sin_t: np.ndarray,
    p: np.ndarray,
    v: np.ndarray,
    r: float,
    horizon: float,
) -> np.ndarray:
    """max of h over the interior critical points of each swept segment, per pair.

    cos_t, sin_t (K,) direction of each pair; p, v (K, 2) point (m) and velocity
    (m/s) of each pair, with ``|v| > 0`` and the segment clear of ``|Q| <= r`` (the
    caller checks). The critical points solve
    ``c w tau^2 + 2 w a tau + 2 (P.v) a - c b = 0`` (``a = P.u + r``, ``c = v.u``,
    ``w = |v|^2``, ``b = |P|^2 - r^2``); the stable form of the roots keeps the
    one that stays finite as ``c -> 0`` accurate. Roots are clamped to [0, T], so
    every value returned is h at a real point of the segment.
    """
    a = p[:, 0] * cos_t + p[:, 1] * sin_t + r
    c = v[:, 0] * cos_t + v[:, 1] * sin_t
    w = np.einsum("ij,ij->i", v, v)
    pv = np.einsum("ij,ij->i", p, v)
    b = np.einsum("ij,ij->i", p, p) - r * r
    disc = a * a - 2.0 * c * a * (pv / w) + c * c * (b / w)
    s = np.sqrt(np.maximum(disc, 0.0))
    q = -(a + np.copysign(s, a))
    tau1 = np.divide(q, c, out=np.zeros_like(q), where=c != 0.0)
    tau2 = np.divide(2.0 * pv * a - c * b, w * q, out=np.zeros_like(q), where=q != 0.0)
    best = np.full_like(a, -np.inf)
    for tau in (tau1, tau2):
        t = np.clip(tau, 0.0, horizon)
        h = 2.0 * (a + c * t) / (b + t * (2.0 * pv + t * w))
        np.maximum(best, h, out=best)
    return best


def _h_matrix(basis: np.ndarray, lifted: np.ndarray) -> np.ndarray:
    """(N, K) h for every pair; einsum, because BLAS dgemm with an inner size of 3 is
    several times slower on the machines we measured."""
    return np.einsum("nk,km->nm", basis, lifted)


def _split(
    ms: MeasurementSet, r: float, horizon: float, mode: VelocityMode, v_max_obstacle: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Static-rule points (K, 2) with radii (K,), swept points (S, 2) with velocities (S, 2)."""
    pts, vel = ms.points, ms.velocities
    worst_r = r + v_max_obstacle * horizon
    speed = np.hypot(vel[:, 0], vel[:, 1])
    moving = ms.moving & ~ms.unconfirmed
    radii = np.full(pts.shape[0], r)
    radii[ms.unconfirmed] = worst_r
    swept = np.zeros(pts.shape[0], dtype=bool)
    # sweeps shorter than a nanometre are static points inflated by their sweep (exact
    # bound, and it keeps |v|^2 away from underflow in the closed form)
    short = speed * horizon <= 1e-9
    if mode == "exact":
        swept = moving & ~short
        radii[moving & short] = r + speed[moving & short] * horizon
        sweep_v = vel
    elif mode == "speed_only":
        radii[moving] = r + speed[moving] * horizon
        sweep_v = vel
    elif mode == "direction_only":
        swept = moving & (speed > 1e-12)  # below that the direction is noise
        radii[moving & ~swept] = worst_r  # direction unknown too: nothing better than worst case
        scale = np.divide(v_max_obstacle, speed, out=np.zeros_like(speed), where=swept)
        sweep_v = vel * scale[:, None]
    else:  # worst_case
        radii[moving] = worst_r
        sweep_v = vel
    keep = ~swept
    return pts[keep], radii[keep], pts[swept], sweep_v[swept]


def compute_D(
    points: MeasurementSet,
    directions: np.ndarray,
    r: float,
    horizon: float,
    mode: VelocityMode,
    v_max_obstacle: float,
    range_max: float,
) -> np.ndarray:
    """D (N,) m for directions (N,) rad (scan frame), clipped to [0, range_max].

    points: measurements in the scan frame; r (m): clearance radius (body plus
    margin); horizon T (s); mode: rule for points on moving bodies (static points
    always use the static rule); v_max_obstacle (m/s) for the modes that need it.
    All zeros when some point is, or will within T be, inside the inflated robot.
    """
    basis = direction_basis(directions)
    n = basis.shape[0]
    zeros = np.zeros(n)
    sp, sr, mp, mv = _split(points, r, horizon, mode, v_max_obstacle)

    if np.any(np.einsum("ij,ij->i", sp, sp) <= sr * sr):
        return zeros
    if mp.shape[0]:
        w = np.einsum("ij,ij->i", mv, mv)
        t_close = np.clip(-np.einsum("ij,ij->i", mp, mv) / w, 0.0, horizon)
        closest = mp + t_close[:, None] * mv
        if np.any(np.einsum("ij,ij->i", closest, closest) <= r * r):
            return zeros
        ends = mp + horizon * mv
        sp = np.concatenate([sp, mp, ends])
        sr = np.concatenate([sr, np.full(2 * mp.shape[0], r)])

    floor = 1.0 / range_max  # h at or below this cannot bring D under range_max
    h_max = np.full(n, floor)
    if sp.shape[0]:
        np.maximum(h_max, _h_matrix(basis, lift_static(sp, sr)).max(axis=1), out=h_max)

    if mp.shape[0]:
        # every point of the segment lies within |v|T/2 of its midpoint, so the static
        # rule at the midpoint with r + |v|T/2 bounds h on the whole segment
        mid = mp + 0.5 * horizon * mv
        rb = r + 0.5 * horizon * np.sqrt(w)
        ok = np.einsum("ij,ij->i", mid, mid) > rb * rb
        bound = np.full((n, mp.shape[0]), np.inf)
        if np.any(ok):
            bound[:, ok] = _h_matrix(basis, lift_static(mid[ok], rb[ok]))
        ni, mi = np.nonzero(bound > h_max[:, None])
        if ni.size:
            h = swept_h(basis[ni, 0], basis[ni, 1], mp[mi], mv[mi], r, horizon)
            np.maximum.at(h_max, ni, h)

    return np.minimum(1.0 / h_max, range_max)
