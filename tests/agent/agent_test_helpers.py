"""Brute-force references for the navigator tests (independent of agent.constraints)."""

from __future__ import annotations

import numpy as np


def ray_cast(origin: np.ndarray, yaw: float, angles: np.ndarray, circles: list[tuple],
             segments: list[tuple], range_max: float) -> np.ndarray:
    """Ranges (B,) from origin along yaw + angles to circles (x, y, r) and segments
    (x1, y1, x2, y2); +inf where nothing is hit within range_max."""
    th = yaw + angles
    ux, uy = np.cos(th), np.sin(th)
    best = np.full(angles.shape, np.inf)
    for cx, cy, rad in circles:
        dx, dy = cx - origin[0], cy - origin[1]
        proj = ux * dx + uy * dy
        disc = proj**2 - (dx * dx + dy * dy - rad * rad)
        ok = disc >= 0
        t = proj - np.sqrt(np.where(ok, disc, 0.0))
        best = np.where(ok & (t > 0) & (t < best), t, best)
    for x1, y1, x2, y2 in segments:
        ex, ey = x2 - x1, y2 - y1
        wx, wy = x1 - origin[0], y1 - origin[1]
        den = ux * ey - uy * ex
        # den ~ 0 (a beam along the wall) may overflow; such pairs are masked out below
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            t = (wx * ey - wy * ex) / den
            s = (wx * uy - wy * ux) / den
        ok = (np.abs(den) > 1e-12) & (t > 0) & (s >= 0) & (s <= 1)
        best = np.where(ok & (t < best), t, best)
    return np.where(best <= range_max, best, np.inf)


def clearance_to_world(p: np.ndarray, circles: list[tuple], segments: list[tuple]) -> float:
    """Distance from point p to the nearest obstacle surface (m)."""
    d = np.inf
    for cx, cy, rad in circles:
        d = min(d, float(np.hypot(p[0] - cx, p[1] - cy)) - rad)
    for x1, y1, x2, y2 in segments:
        a, b = np.array([x1, y1]), np.array([x2, y2])
        t = np.clip(np.dot(p - a, b - a) / np.dot(b - a, b - a), 0.0, 1.0)
        d = min(d, float(np.linalg.norm(p - (a + t * (b - a)))))
    return d


def brute_obstacles(points: np.ndarray, velocities: np.ndarray, moving: np.ndarray,
                    r: float, horizon: float, mode: str, v_obs: float,
                    n_tau: int = 1501) -> tuple[np.ndarray, np.ndarray]:
    """Every obstacle sample Q (K, 2) with its clearance radius (K,), per the mode table:
    static points with r; moving ones swept densely over [0, T] (exact, direction_only)
    or static with an inflated radius (speed_only, worst_case)."""
    qs, rs = [], []
    taus = np.linspace(0.0, horizon, n_tau)
    for p, v, mv in zip(points, velocities, moving, strict=True):
        speed = float(np.hypot(*v))
        if not mv:
            qs.append(p[None])
            rs.append([r])
        elif mode == "exact":
            qs.append(p + taus[:, None] * v)
            rs.append(np.full(n_tau, r))
        elif mode == "speed_only":
            qs.append(p[None])
            rs.append([r + speed * horizon])
        elif mode == "direction_only" and speed > 1e-12:
            qs.append(p + taus[:, None] * (v * v_obs / speed))
            rs.append(np.full(n_tau, r))
        else:
            qs.append(p[None])
            rs.append([r + v_obs * horizon])
    return np.concatenate(qs), np.concatenate(rs)


def disc_clearance(q: np.ndarray, rq: np.ndarray, theta: float, d: float) -> float:
    """min over samples of |Q - d u| - (d + r_q): >= 0 means the disc is free."""
    c = d * np.array([np.cos(theta), np.sin(theta)])
    return float(np.min(np.hypot(q[:, 0] - c[0], q[:, 1] - c[1]) - (d + rq)))
