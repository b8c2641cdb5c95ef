"""Brute-force references for the navigator tests (independent of agent.constraints)."""

from __future__ import annotations

import numpy as np

from agent.scan import ScanInput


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


def drive_both_and_compare(reference, candidate, circles: list[tuple], segments: list[tuple],
                           goal: np.ndarray, start: np.ndarray) -> None:
    """Drive two navigators on the same scans (120 beams ray-cast at 5 Hz from the
    reference's robot, integrated at 100 Hz) until the reference arrives; assert every
    plan (status, latch, radius, directions, D, W) and command is the same bit for bit, and
    that both arrive."""
    reference.set_goal(goal)
    candidate.set_goal(goal)
    pose = np.array(start, dtype=float)
    angles = -np.pi + 2 * np.pi / 120 * np.arange(120)
    for step in range(12_000):
        if reference.arrived(pose):
            break
        if step % 20 == 0:
            ranges = ray_cast(pose[:2], pose[2], angles, circles, segments, 8.0)
            scan = ScanInput(ranges, float(angles[0]), 2 * np.pi / 120)
            a = reference.on_scan(scan, pose.copy(), step * 0.01)
            b = candidate.on_scan(scan, pose.copy(), step * 0.01)
            assert a is not None and b is not None
            assert a.status == b.status and a.reverse == b.reverse and a.radius == b.radius
            for field in ("directions", "D", "waypoint"):
                assert np.array_equal(getattr(a, field), getattr(b, field))
            assert np.array_equal(reference.waypoint_world, candidate.waypoint_world)
        v, om = reference.on_pose(pose)
        assert (v, om) == candidate.on_pose(pose)
        pose = pose + 0.01 * np.array([v * np.cos(pose[2]), v * np.sin(pose[2]), om])
    assert reference.arrived(pose) and candidate.arrived(pose)
