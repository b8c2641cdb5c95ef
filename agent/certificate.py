"""The certificate clock of one plan: how long it may drive the robot, and how fast (pure).

A plan made on the scan stamped ``t_k`` is certified over ``[t_k, t_k + T']``,
``T' = NavigatorParams.certified_horizon`` (the planning period, the braking time and the
latency allowance): at full speed to about ``t_k + T``, then braking at ``a_max`` to a
standstill. The agent judges it on its pose stamps; the receiver of its commands enforces
the end (``Twist2D.stop_by``) on its own clock, which late or missing poses cannot delay.
"""

from __future__ import annotations

from agent.params import NavigatorParams
from schemas.messages import MAX_STAMP

__all__ = ["braking_limit", "certificate_end", "certified_at"]


def certificate_end(plan_stamp: float, params: NavigatorParams) -> float:
    """``t_k + T'`` (s), the end of the certificate of the plan of the scan ``plan_stamp``;
    capped at the wire's largest stamp."""
    return min(plan_stamp + params.certified_horizon, MAX_STAMP)


def certified_at(plan_stamp: float | None, t: float, params: NavigatorParams) -> bool:
    """True while a command made on a pose stamped ``t`` (s) may drive on the plan of the
    scan ``plan_stamp`` (None: no plan): ``t - t_k < T'``."""
    return plan_stamp is not None and t - plan_stamp < params.certified_horizon


def braking_limit(plan_stamp: float, t: float, pose_interval: float,
                  params: NavigatorParams) -> float:
    """The largest ``|v|`` (m/s) a command on the pose stamped ``t`` may ask:
    ``a_max (t_k + T' - latency_s - t - dt_pose)``, with ``latency_s`` the allowance for a
    command taking effect after the pose it answers and ``dt_pose`` (``pose_interval``, s) the
    time it holds until the next pose. Above ``v_max`` (no cap) during the period; negative
    once the robot must stand."""
    return params.a_max * (plan_stamp + params.certified_horizon - params.latency_s - t
                           - pose_interval)
