"""Lockstep bookkeeping under faults: which answers each agent owes, from what was delivered.

Without faults every frame is answered by every robot's command and every scan by its plan
at once. With lost, late, reordered or glitched messages an agent answers only what reaches
it, so sim_world waits only for answers the wire makes certain. The rules mirror the
receivers' documented ones:

* the mocap bridge drops a frame whose number or stamp does not advance
  (:class:`mocap_bridge.convert.FrameFilter`) and publishes no pose for an occluded body;
  an agent answers every pose it gets with a command stamped ``answers_stamp``;
* an agent drops, unanswered, a scan not newer than the last one it received, and answers
  every other scan with a PlanInfo once it has a pose at or after the scan's stamp
  (planned, or holding when that pose is missing or a glitch: :mod:`agent.runtime`).

Pure: no clock, no I/O.
"""

from __future__ import annotations

from collections.abc import Iterable

from .inject import FrameDelivery

__all__ = ["AnswerLedger"]


class AnswerLedger:
    """Per robot: the newest pose stamp delivered, the newest scan owed a plan, answers seen."""

    def __init__(self) -> None:
        self._frame_number: int | None = None
        self._frame_stamp: float | None = None
        self._pose_stamp: dict[str, float] = {}
        self._scan_stamp: dict[str, float] = {}
        self._owed: dict[str, float] = {}
        self._answered: dict[str, float] = {}

    def frame(self, frame: FrameDelivery, robots: Iterable[str]) -> set[str]:
        """The robots whose command will answer ``frame.stamp`` (empty if it is dropped)."""
        if self._frame_number is not None and (
                frame.frame_number <= self._frame_number or frame.stamp <= self._frame_stamp):
            return set()
        self._frame_number, self._frame_stamp = frame.frame_number, frame.stamp
        wanted = set(robots)
        seen = {name for name, hidden in zip(frame.names, frame.occluded, strict=True)
                if not hidden and name in wanted}
        for rid in seen:
            self._pose_stamp[rid] = frame.stamp
        return seen

    def scan(self, robot_id: str, stamp: float) -> None:
        """A scan of ``robot_id`` stamped ``stamp`` went out."""
        if stamp <= self._scan_stamp.get(robot_id, -1.0):
            return  # dropped by the agent, unanswered
        self._scan_stamp[robot_id] = stamp
        self._owed[robot_id] = stamp  # an older one still owed is superseded (newest-only)

    def plan_answered(self, robot_id: str, stamp: float) -> None:
        if stamp >= self._answered.get(robot_id, -1.0):
            self._answered[robot_id] = stamp
        if self._owed.get(robot_id, float("inf")) <= stamp:
            del self._owed[robot_id]

    def plans_due(self, live: Iterable[str]) -> dict[str, float]:
        """Owed plans of live robots that the delivered poses make certain: robot -> stamp."""
        return {rid: stamp for rid in live
                if (stamp := self._owed.get(rid)) is not None
                and self._pose_stamp.get(rid, -1.0) >= stamp}

    def forget(self, robot_id: str) -> None:
        """The robot's agent went away (or was given up on): it owes nothing."""
        self._owed.pop(robot_id, None)
