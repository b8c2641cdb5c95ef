"""What an agent reports: the PlanInfo of every scan it answers, and its AgentStatus with
the counters and timings behind it (pure)."""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass

import numpy as np

from agent.planner import PlanResult
from schemas.messages import AgentStatus, PlanInfo

__all__ = ["RuntimeStats", "agent_status", "holding_info", "plan_info"]

#: recent timings kept for the medians and 99th percentiles of AgentStatus
_KEPT = 2000


def _percentile(values: deque[float], q: float) -> float:
    return float(np.percentile(np.fromiter(values, float), q)) if values else 0.0


@dataclass
class RuntimeStats:
    """Counters and recent timings reported in AgentStatus."""

    plans: int = 0
    deadline_misses: int = 0
    #: commands slowed by the braking ramp of an expiring certificate
    braking_commands: int = 0
    #: plans whose disc the robot had left by more than the margin at its first pose after
    outside_disc_at_adoption: int = 0

    def __post_init__(self) -> None:
        self.compute_ms: deque[float] = deque(maxlen=_KEPT)
        self.latency_ms: deque[float] = deque(maxlen=_KEPT)


def agent_status(stats: RuntimeStats, *, stamp: float, robot_id: str, state: str,
                 goal: tuple[float, float] | None, distance_to_goal: float | None,
                 speed: float, rejected: Counter[str],
                 stops_towards_people: int) -> AgentStatus:
    """The AgentStatus of a robot: its state and goal, the last command's ``speed`` (m/s),
    the counters and timing percentiles of ``stats`` (ms), the rejected inputs by reason and
    the policy's count of commands its people rule stopped."""
    return AgentStatus(
        stamp=stamp, robot_id=robot_id, state=state,
        goal_x=None if goal is None else goal[0], goal_y=None if goal is None else goal[1],
        distance_to_goal=distance_to_goal, speed=speed, plans=stats.plans,
        compute_ms_median=_percentile(stats.compute_ms, 50),
        compute_ms_p99=_percentile(stats.compute_ms, 99),
        latency_ms_median=_percentile(stats.latency_ms, 50),
        latency_ms_p99=_percentile(stats.latency_ms, 99),
        deadline_misses=stats.deadline_misses,
        outside_disc_at_adoption=stats.outside_disc_at_adoption,
        braking_commands=stats.braking_commands,
        stops_towards_people=stops_towards_people,
        rejected=dict(rejected),
    )


def holding_info(seq: int, stamp: float, pose: np.ndarray) -> PlanInfo:
    """The PlanInfo of a scan answered by holding: no disc, W = the robot's position."""
    empty = np.zeros(0, dtype=np.float32)
    return PlanInfo(
        stamp=stamp, seq=seq, pose_x=float(pose[0]), pose_y=float(pose[1]),
        pose_yaw=float(pose[2]), waypoint_x=float(pose[0]), waypoint_y=float(pose[1]),
        radius=0.0, mode="forward", status="holding", directions=empty, D=empty,
        compute_ms=0.0,
    )


def plan_info(seq: int, stamp: float, pose: np.ndarray, result: PlanResult, compute_ms: float,
              waypoint: tuple[float, float] | None, n_moving: int) -> PlanInfo:
    """The PlanInfo of a plan: pose (3,) at the scan stamp, W (world, m; None: the robot's
    position), the planner's result, its compute time (ms) and the moving beams."""
    wx, wy = (float(pose[0]), float(pose[1])) if waypoint is None else waypoint
    return PlanInfo(
        stamp=stamp, seq=seq, pose_x=float(pose[0]), pose_y=float(pose[1]),
        pose_yaw=float(pose[2]), waypoint_x=wx, waypoint_y=wy,
        radius=float(result.radius), mode=result.mode, status=result.status,
        directions=result.directions.astype(np.float32),
        D=result.D.astype(np.float32), compute_ms=compute_ms, n_moving=n_moving,
    )
