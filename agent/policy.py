"""The choice of navigation policy: the paper's invariant-set navigator, the decoupled
baseline, ORCA or DWA, all behind the same small interface the runtime drives."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from agent.baselines.dwa import DwaNavigator
from agent.decoupled import DecoupledNavigator
from agent.navigator import Navigator
from agent.params import NavigatorParams
from agent.planner import PlanResult
from agent.scan import ScanInput

__all__ = ["NavigationPolicy", "make_navigator"]


class NavigationPolicy(Protocol):
    """What :class:`agent.runtime.AgentRuntime` needs from a navigator."""

    #: commands whose speed the policy set to 0 because they drove towards a person in
    #: reach (agent/lookahead.py); the baselines have no such rule and keep 0
    stops_towards_people: int

    @property
    def waypoint_world(self) -> np.ndarray | None: ...

    def set_goal(self, goal_xy: np.ndarray) -> None: ...

    def hold(self) -> None: ...

    def arrived(self, pose: np.ndarray) -> bool: ...

    def on_scan(self, scan: ScanInput, pose_at_stamp: np.ndarray,
                stamp: float) -> PlanResult | None: ...

    def on_pose(self, pose: np.ndarray, stamp: float | None = None) -> tuple[float, float]: ...


def make_navigator(params: NavigatorParams) -> NavigationPolicy:
    """The navigator for ``params.policy``."""
    if params.policy == "decoupled":
        return DecoupledNavigator(params)
    if params.policy == "orca":
        # imported here: the RVO2 bindings are an optional extra (insetnav[orca])
        from agent.baselines.orca import OrcaNavigator

        return OrcaNavigator(params)
    if params.policy == "dwa":
        return DwaNavigator(params)
    return Navigator(params)
