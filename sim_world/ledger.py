"""Lockstep bookkeeping under faults: which answers each agent owes, from what was delivered.

Without faults every frame is answered by every robot's command and every scan by its plan
at once. With lost, late, reordered or glitched messages an agent answers only what reaches
it, so sim_world waits only for answers the wire makes certain. The rules mirror the
receivers' documented ones:

* the mocap bridge drops a frame whose number or stamp does not advance
  (:class:`mocap_bridge.convert.FrameFilter`) and publishes no pose for an occluded body;
  an agent answers every pose it gets with a command stamped ``answers_stamp``;
* an agent drops, unanswered, a scan not newer than the last one it received, keeps only
  the newest-arrived of the scans it has not read yet, and answers the scan it keeps with a
  PlanInfo once it has a pose at or after the scan's stamp (planned, or holding when that
  pose is missing or a glitch: :mod:`agent.runtime`).

Pure: no clock, no I/O.
"""

from __future__ import annotations

from collections.abc import Iterable

from sim_world.inject import FrameDelivery, ScanDelivery

__all__ = ["AnswerLedger"]

_MAX_WAITING = 4


class AnswerLedger:
    """Per robot: the newest pose stamp delivered, the newest scan owed a plan, answers seen."""

    def __init__(self) -> None:
        self._frame_number: int | None = None
        self._frame_stamp: float | None = None
        self._pose_stamp: dict[str, float] = {}
        self._owed: dict[str, tuple[float, float]] = {}  # stamps of the scans owed a plan
        self._answered: dict[str, float] = {}
        self._waiting: list[ScanDelivery] = []  # scans the wire holds for their pose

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

    def hold(self, scan: ScanDelivery) -> None:
        """A scan released by the fault layer; it goes out once its robot's pose has.

        In lockstep a scan never reaches an agent before the pose at its stamp: otherwise
        whether the agent plans before or after answering that pose would depend on which
        of two messages on two paths arrives first. Per robot at most ``_MAX_WAITING`` scans
        wait (the oldest go: an agent keeps the newest only)."""
        self._waiting.append(scan)
        mine = [s for s in self._waiting if s.robot_id == scan.robot_id]
        if len(mine) > _MAX_WAITING:
            self._waiting.remove(mine[0])

    def ready(self) -> list[ScanDelivery]:
        """The waiting scans whose robot has been sent a pose at or after their stamp."""
        out = [s for s in self._waiting if self._pose_stamp.get(s.robot_id, -1.0) >= s.stamp]
        if out:
            self._waiting = [s for s in self._waiting if s not in out]
        return out

    def scan(self, robot_id: str, stamp: float) -> None:
        """A scan of ``robot_id`` stamped ``stamp`` went out.

        Scans sent while one is still owed may reach the agent in either order, and it
        keeps the newest message of a key only: it answers one of them, any one. So the
        debt is the interval of their stamps, paid by any answer inside it, and certain
        once a pose at or after the newest of them was delivered."""
        owed = self._owed.get(robot_id)
        if owed is None:
            if stamp <= self._answered.get(robot_id, -1.0):
                return  # older than a scan the agent already answered: dropped unanswered
            self._owed[robot_id] = (stamp, stamp)
        else:
            self._owed[robot_id] = (min(owed[0], stamp), max(owed[1], stamp))

    def plan_answered(self, robot_id: str, stamp: float) -> None:
        if stamp >= self._answered.get(robot_id, -1.0):
            self._answered[robot_id] = stamp
        owed = self._owed.get(robot_id)
        if owed is not None and stamp >= owed[0]:
            del self._owed[robot_id]

    def plans_due(self, live: Iterable[str]) -> dict[str, float]:
        """Owed plans of live robots that the delivered poses make certain: robot -> the
        newest scan stamp owed."""
        return {rid: owed[1] for rid in live
                if (owed := self._owed.get(rid)) is not None
                and self._pose_stamp.get(rid, -1.0) >= owed[1]}

    def describe(self, robots: Iterable[str]) -> str:
        """What the ledger knows of ``robots`` (for a warning)."""
        return "; ".join(f"{rid}: owed {self._owed.get(rid)}, pose {self._pose_stamp.get(rid)}, "
                         f"answered {self._answered.get(rid)}" for rid in robots)

    def forget(self, robot_id: str) -> None:
        """The robot's agent went away (or was given up on): it owes nothing."""
        self._owed.pop(robot_id, None)
        self._waiting = [s for s in self._waiting if s.robot_id != robot_id]
