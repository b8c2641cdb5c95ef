"""Mocap glitches: a pose farther from the last than the robot can drive (pure, no clock).

Labels swapped or a marker jumped: such a pose is dropped and answered with a stop. A jump
that persists for longer than ``pose_timeout_s`` is the robot's real place (it was carried,
or tracking re-acquired it): the caller starts its pose history over there and drops its
plan, so the robot moves again only on a scan taken from there.
"""

from __future__ import annotations

import math
from typing import Literal

from agent.params import NavigatorParams

__all__ = ["JumpDetector", "JumpVerdict"]

#: ``ok``: plausible (or not judged: the first pose, or one out of order); ``implausible``:
#: a glitch, dropped; ``relocalised``: a jump that lasted, the robot's real place
JumpVerdict = Literal["ok", "implausible", "relocalised"]


class JumpDetector:
    """Judges each pose against the newest accepted one (``v_max dt + pose_jump_m``)."""

    def __init__(self, params: NavigatorParams) -> None:
        self._v_max = params.v_max
        self._jump_m = params.pose_jump_m
        self._persist_s = params.pose_timeout_s
        self._since: float | None = None  # stamp of the first pose of a pending jump
        #: stamp (s) of the newest pose judged a jump (None: none yet)
        self.glitch_stamp: float | None = None

    def judge(self, stamp: float, x: float, y: float, last_stamp: float | None,
              last_xy: tuple[float, float] | None) -> JumpVerdict:
        """The verdict on a pose (stamp s, x, y m) given the newest accepted one."""
        if last_stamp is None or last_xy is None or stamp <= last_stamp:
            return "ok"  # the first pose, or out of order (refused by the pose buffer)
        jump = math.hypot(x - last_xy[0], y - last_xy[1])
        if jump <= self._v_max * (stamp - last_stamp) + self._jump_m:
            self._since = None
            return "ok"
        if self._since is None:
            self._since = stamp
        self.glitch_stamp = stamp
        if stamp - self._since <= self._persist_s:
            return "implausible"
        self._since = None
        return "relocalised"
