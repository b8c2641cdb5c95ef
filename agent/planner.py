"""One planning instance: D for every direction, then the waypoint W (paper Algorithm 1).

Pure apart from the stall detector's memory (the best distance to the goal seen
and when). Everything is in the scan frame at the scan's stamp.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agent.constraints import compute_D
from agent.controller import choose_reverse
from agent.errors import InvalidGoalError
from agent.params import NavigatorParams
from agent.scan import ScanInput, measurement_points
from agent.waypoint import closest_on_rays, side_step

__all__ = ["STATUSES", "PlanResult", "Planner", "validate_goal"]

#: every value of PlanResult.status
STATUSES = ("ok", "latched", "holding", "margin_relaxed", "stalled")

_ORIGIN_POSE = np.zeros(3)
#: longest move (m) the stall fallback takes in one planning instance
_SIDE_STEP_M = 0.5


@dataclass(frozen=True)
class PlanResult:
    """Outcome of one planning instance, in the scan frame.

    directions (N,) rad: the beam angles followed by the exact goal bearing; D (N,) m
    in the same order; waypoint (2,) m; radius R0 = |waypoint| (m); status one of
    :data:`STATUSES`; reverse: the direction latched for this waypoint.
    """

    directions: np.ndarray
    D: np.ndarray
    waypoint: np.ndarray
    radius: float
    status: str
    reverse: bool

    @property
    def mode(self) -> str:
        """``"reverse"`` or ``"forward"``."""
        return "reverse" if self.reverse else "forward"


def validate_goal(goal: np.ndarray) -> np.ndarray:
    """The goal as a finite float (2,) array, or :class:`InvalidGoalError`."""
    try:
        g = np.asarray(goal, dtype=float)
    except (TypeError, ValueError) as err:
        raise InvalidGoalError(f"goal is not numeric: {err}") from None
    if g.shape != (2,):
        raise InvalidGoalError(f"goal must have shape (2,), got {g.shape}")
    if not (math.isfinite(g[0]) and math.isfinite(g[1])):
        raise InvalidGoalError(f"goal must be finite, got {g.tolist()}")
    return g


class Planner:
    """Computes D and W per scan; remembers only the stall detector's progress."""

    def __init__(self, params: NavigatorParams) -> None:
        self._p = params
        self._best: float | None = None  # smallest |W - T| (m) since the last progress
        self._best_stamp = 0.0  # scan stamp (s) at which it was reached
        self._stall_since: float | None = None  # stamp the side-biased rule took over

    def reset(self) -> None:
        """Forget stall progress (new goal)."""
        self._best = None
        self._stall_since = None

    def plan(self, scan: ScanInput, goal: np.ndarray, stamp: float) -> PlanResult:
        """Plan on one scan; goal (2,) m in the scan frame, stamp (s) of the scan.

        Raises InvalidScanError / InvalidGoalError; never returns NaN.
        """
        p = self._p
        g = validate_goal(goal)
        ms = measurement_points(scan, p)
        bearing = math.atan2(g[1], g[0])
        directions = np.append(scan.angles(), bearing)
        goal_idx = directions.shape[0] - 1

        def d_for(radius: float) -> np.ndarray:
            return compute_D(
                ms, directions, radius, p.horizon, p.velocity_mode, p.v_max_obstacle, p.range_max
            )

        status = "ok"
        # Never plan an obstacle into the LiDAR's blind zone: a reading below range_min
        # is only known to be "at range_min or closer", so once inside it the robot
        # would creep on an optimistic range. The margin-free retry still uses r_body.
        D = d_for(max(p.r_inflated, p.range_min))
        if not D.max() > 0.0:
            D = d_for(p.r_body)
            status = "margin_relaxed"
        if not D.max() > 0.0:
            self._stall_since = None
            return PlanResult(directions, D, np.zeros(2), 0.0, "holding", False)

        goal_norm = float(math.hypot(g[0], g[1]))
        if D[goal_idx] >= goal_norm:
            # exact latch: W = T itself, not s*u with its rounding
            waypoint, dist = g.copy(), 0.0
            status = "latched" if status == "ok" else status
        else:
            n, s, dist = closest_on_rays(directions, D, g)
            waypoint = s * np.array([math.cos(directions[n]), math.sin(directions[n])])

        if self._stalled(dist, stamp):
            step = side_step(directions, D, bearing, _SIDE_STEP_M)
            if step is not None:
                n, s = step
                waypoint = s * np.array([math.cos(directions[n]), math.sin(directions[n])])
                status = "stalled"

        reverse = choose_reverse(_ORIGIN_POSE, waypoint, p.forward_only)
        radius = float(math.hypot(waypoint[0], waypoint[1]))
        return PlanResult(directions, D, waypoint, radius, status, reverse)

    def _stalled(self, dist: float, stamp: float) -> bool:
        """Update the stall detector with the greedy |W - T|; True while the fallback is on."""
        p = self._p
        if self._best is None or stamp < self._best_stamp or dist < self._best - p.stall_progress_m:
            self._best, self._best_stamp, self._stall_since = dist, stamp, None
            return False
        if dist == 0.0:
            return False
        if self._stall_since is None:
            if stamp - self._best_stamp < p.stall_time_s:
                return False
            self._stall_since = stamp
        if stamp - self._stall_since >= p.stall_time_s:
            # the fallback had its turn without progress: give the greedy rule another
            self._best, self._best_stamp, self._stall_since = dist, stamp, None
            return False
        return True
