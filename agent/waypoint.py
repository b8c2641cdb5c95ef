"""Waypoint selection on the feasible set (deploy/docs/navigator.md section 4, paper eq. 11-12).

The feasible centres on ray n are ``s u_n, 0 <= s <= D_n``; the closest to the
goal T is ``s* = clamp(T.u_n, 0, D_n)``, and W is the closest of those over n.
"""

from __future__ import annotations

import numpy as np

from schemas.angles import wrap_angle

__all__ = ["closest_on_rays", "right_side_mask", "side_step"]


def closest_on_rays(
    directions: np.ndarray,
    D: np.ndarray,
    goal: np.ndarray,
    allowed: np.ndarray | None = None,
    basis: np.ndarray | None = None,
) -> tuple[int, float, float]:
    """Index n, distance s* along ray n (m) and |T - W| (m) of the best feasible centre.

    directions (N,) rad and D (N,) m in the scan frame, goal (2,) m scan frame;
    allowed (N,) bool restricts the rays (at least one must be allowed); basis (N, 3)
    ``[cos, sin, 1]`` of the directions when the caller has it. Ties go to the lowest
    index.
    """
    if basis is None:
        cos_t, sin_t = np.cos(directions), np.sin(directions)
    else:
        cos_t, sin_t = basis[:, 0], basis[:, 1]
    proj = goal[0] * cos_t + goal[1] * sin_t
    s = np.minimum(np.maximum(proj, 0.0), D)
    # |T - s u|^2 = |T|^2 - 2 s T.u + s^2, clamped at 0 against rounding
    dist2 = np.maximum(float(goal @ goal) - s * (2.0 * proj - s), 0.0)
    if allowed is not None:
        dist2 = np.where(allowed, dist2, np.inf)
    n = int(dist2.argmin())
    return n, float(s[n]), float(np.sqrt(dist2[n]))


def right_side_mask(directions: np.ndarray, goal_bearing: float) -> np.ndarray:
    """(N,) bool: directions strictly to the right of the goal bearing (rel in [-pi, 0)).

    Used by the stall fallback: every robot passing on its own right breaks the
    symmetry of face-to-face encounters without any coordination.
    """
    rel = wrap_angle(directions - goal_bearing)
    return rel < 0.0


def side_step(
    directions: np.ndarray, D: np.ndarray, goal_bearing: float, step: float
) -> tuple[int, float] | None:
    """Stall fallback: the right-side ray with the longest useful move, or None.

    W = s u_n with ``s = min(D_n, step)`` (so W stays in the feasible set), scored
    ``s * (1 + cos(rel_n))``: long moves first, towards the goal where possible,
    backing off to the right (never straight back) when pressed against an obstacle.
    """
    rel = wrap_angle(directions - goal_bearing)
    s = np.minimum(D, step)
    score = np.where(rel < 0.0, s * (1.0 + np.cos(rel)), 0.0)
    n = int(score.argmax())
    if score[n] <= 0.0:
        return None
    return n, float(s[n])
