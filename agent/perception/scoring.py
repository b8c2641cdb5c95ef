"""Scoring perception against ground truth (pure): which body each beam hit, velocity
error statistics, and whether each planner velocity rule covers the true motion.

Used by ``insetnav bench perception``; nothing here runs on the robot.
"""

from __future__ import annotations

import itertools

import numpy as np

__all__ = ["binned_errors", "mode_coverage", "truth_labels"]


def truth_labels(pose: np.ndarray, ranges: np.ndarray, angles: np.ndarray, centres: np.ndarray,
                 radii: np.ndarray, tol: float) -> np.ndarray:
    """(B,) index of the disc each beam hit (within tol m of the measured range), -1 for
    anything else (static map, no return, invalid).

    pose (3,) world of the sensor; ranges (B,) m measured; angles (B,) rad scan frame;
    centres (K, 2) m world and radii (K,) m of every disc (a disc around the sensor
    itself never matches).
    """
    th = pose[2] + angles
    ux, uy = np.cos(th), np.sin(th)
    rel = centres - pose[:2]  # (K, 2)
    proj = ux[:, None] * rel[None, :, 0] + uy[:, None] * rel[None, :, 1]  # (B, K)
    c = (rel * rel).sum(axis=1) - radii ** 2
    disc = proj * proj - c[None, :]
    hit = (disc >= 0.0) & (proj > 0.0) & (c[None, :] > 0.0)
    t = np.where(hit, proj - np.sqrt(np.where(hit, disc, 0.0)), np.inf)
    measured = np.asarray(ranges, dtype=np.float64)[:, None]
    with np.errstate(invalid="ignore"):
        gap = np.abs(t - measured)  # inf - inf (no hit, no return) is NaN: not close
    best = np.where(gap <= tol, gap, np.inf)
    k = np.argmin(best, axis=1)
    return np.where(np.isfinite(best[np.arange(best.shape[0]), k]), k, -1)


def binned_errors(rows: list[tuple[float, float, np.ndarray, np.ndarray]], col: int,
                  edges: tuple[float, ...]) -> list[dict]:
    """Velocity error statistics of rows (key0, key1, estimate (2,), truth (2,)) m/s,
    binned on key ``col`` by ``edges``: count, RMSE and median / 95th percentile of the
    error norm, mean speed bias (|est| - |true|), mean error vector."""
    out = []
    for lo, hi in itertools.pairwise(edges):
        sel = [r for r in rows if lo <= r[col] < hi]
        if not sel:
            continue
        err = np.array([r[2] - r[3] for r in sel])
        true = np.array([r[3] for r in sel])
        speed = np.hypot(true[:, 0], true[:, 1])
        est_speed = np.hypot(*np.array([r[2] for r in sel]).T)
        norm = np.hypot(err[:, 0], err[:, 1])
        out.append({"lo": lo, "hi": hi, "n": len(sel),
                    "rmse": float(np.sqrt(np.mean(norm ** 2))),
                    "p50": float(np.median(norm)), "p95": float(np.percentile(norm, 95)),
                    "speed_bias": float(np.mean(est_speed - speed)),
                    "mean_err": [float(x) for x in err.mean(axis=0)]})
    return out


def _to_segment(q: np.ndarray, e: np.ndarray) -> float:
    """Distance (m) from point q to the segment from 0 to e."""
    ee = float(e @ e)
    s = min(max(float(q @ e) / ee, 0.0), 1.0) if ee > 0.0 else 0.0
    return float(np.hypot(*(q - s * e)))


def mode_coverage(cover: list[tuple[str, np.ndarray, np.ndarray]], horizon: float, margin: float,
                  vmax: float) -> dict[str, float]:
    """Per velocity mode, the fraction of moving body-scans whose true displacement over
    the planning horizon T lies within the planner margin of the set the rule keeps out
    of the invariant disc (the path starts inside it, so by convexity the whole true path
    then does; the rule is about positions, not when they are reached): exact the
    estimated swept segment, speed_only a
    disc of radius |v| T, direction_only the segment at v_max_obstacle along the
    estimate, worst_case a disc of v_max_obstacle T. Unconfirmed bodies always get the
    worst case, missed ones the static rule, as in the planner. cover: (class "moving" |
    "unconfirmed" | "static", estimated velocity (2,), true velocity (2,)) per body-scan;
    horizon T (s), margin (m), vmax (m/s) of the planner."""
    out: dict[str, float] = {}
    for mode in ("exact", "speed_only", "direction_only", "worst_case"):
        ok = 0
        for kind, est, true in cover:
            d, e = true * horizon, est * horizon
            if kind == "static":
                ok += float(np.hypot(*d)) <= margin
            elif kind == "unconfirmed" or mode == "worst_case":
                ok += float(np.hypot(*d)) <= vmax * horizon + margin
            elif mode == "exact":
                ok += _to_segment(d, e) <= margin
            elif mode == "speed_only":
                ok += float(np.hypot(*d)) <= float(np.hypot(*e)) + margin
            else:
                u = e / max(float(np.hypot(*e)), 1e-12)
                ok += _to_segment(d, vmax * horizon * u) <= margin
        out[mode] = ok / max(len(cover), 1)
    out["static (perception off)"] = sum(float(np.hypot(*(t * horizon))) <= margin
                                         for _, _, t in cover) / max(len(cover), 1)
    return out


