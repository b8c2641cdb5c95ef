"""What sim_world takes from the bus: robots' and people's commands, e-stops (and plans,
handed to the node). Every command is checked before it drives a body; a dropped one is
counted by ``<input>/<reason>`` and logged at a limited rate.
"""

from __future__ import annotations

import logging
from collections import Counter
from collections.abc import Callable

from schemas.bus import RateLimitedLog, Received
from schemas.keys import KeySpace
from schemas.messages import EStop, PlanInfo, Twist2D
from sim_world.errors import SimError, UnknownBodyError
from sim_world.monitor.scan_answers import ScanAnswers
from sim_world.people.membership import People
from sim_world.world import World

__all__ = ["ABSURD_COMMAND_FACTOR", "CommandGate"]

_log = logging.getLogger("insetnav.sim")

#: a command beyond this multiple of a body's v_max or w_max is garbage, not a request to
#: go flat out: it is dropped (counted as ``out_of_range``) instead of clipped to the limit
ABSURD_COMMAND_FACTOR = 10.0


class CommandGate:
    """Commands into the world: e-stop-gated, checked, counted; answers noted for lockstep
    and, given ``answers``, every robot command for the end-to-end scan answers."""

    def __init__(self, world: World, keys: KeySpace, people: People, lockstep: bool,
                 on_plan: Callable[[str, PlanInfo], None],
                 answers: ScanAnswers | None = None) -> None:
        self.world = world
        # every robot command taken from the bus, with the sim time it was taken at
        self._answers = answers
        self.keys = keys
        self.people = people
        self.lockstep = lockstep
        self._on_plan = on_plan
        self.estopped = False
        self.robot_estops: set[str] = set()
        self.rejected: Counter[str] = Counter()  # our own reasons; decoding's are in the inbox
        self._reject_log = RateLimitedLog(_log)
        #: per robot, the pose stamp its newest command answered (lockstep diagnostics)
        self.last_answer: dict[str, float | None] = {}

    def apply(self, items: list[Received], answers_for: float | None) -> set[str]:
        """Apply commands and e-stops, hand plans on; return the robots whose command
        answers ``answers_for`` (lockstep)."""
        answered: set[str] = set()
        for item in items:
            msg = item.msg
            if msg is None:
                continue
            if isinstance(msg, EStop):
                self._on_estop(item, msg)
                continue
            if isinstance(msg, PlanInfo):
                self._on_plan(item.key, msg)
                continue
            if not isinstance(msg, Twist2D):
                continue
            robot = item.name == "cmd_vel"
            body_id = self.keys.robot_id_of(item.key) if robot else item.key.rsplit("/", 2)[-2]
            if body_id is None:
                continue
            if not robot and body_id not in self.people.joined:
                self._reject(f"{item.name}/not_joined", item.key)  # not (or no longer) here
                continue
            if robot:
                self.last_answer[body_id] = msg.answers_stamp
                if self._answers is not None:
                    # before the lockstep filter and the checks: the command reached the
                    # sim now, whichever pose it answers (e-stops only zero what it asks)
                    self._answers.command(body_id, msg.plan_stamp, self.world.t)
            if self.lockstep and robot and msg.answers_stamp != answers_for:
                continue  # only answers to this step's pose count in lockstep
            stopped = robot and (self.estopped or body_id in self.robot_estops)
            v, omega = (0.0, 0.0) if stopped else (msg.v, msg.omega)
            problem = self._command_problem(body_id, robot, msg)
            if problem is not None:
                self._reject(f"{item.name}/{problem}", item.key)
                continue
            try:
                self.world.set_command(body_id, v, omega, msg.stop_by)
            except SimError:
                self._reject(f"{item.name}/refused_by_world", item.key)
                continue
            if item.name == "cmd_vel":
                answered.add(body_id)
        return answered

    def _command_problem(self, body_id: str, robot: bool, msg: Twist2D) -> str | None:
        """Why a decoded command must not drive ``body_id`` (None: it may)."""
        try:
            spec = self.world.spec(body_id)
        except UnknownBodyError:
            return "unknown_body"
        if robot and spec.kind != "robot":
            return "not_a_robot"
        if (abs(msg.v) > ABSURD_COMMAND_FACTOR * spec.v_max
                or abs(msg.omega) > ABSURD_COMMAND_FACTOR * spec.w_max):
            return "out_of_range"
        return None

    def _reject(self, reason: str, key: str) -> None:
        self.rejected[reason] += 1
        self._reject_log.warning(reason, f"rejected a command on {key}: {reason} "
                                         f"({self.rejected[reason]} so far)")

    @property
    def rejected_commands(self) -> int:
        """Every command dropped after decoding, by the node or by the world."""
        return sum(self.rejected.values()) + self.world.rejected_commands

    def _on_estop(self, item: Received, msg: EStop) -> None:
        """Latch an e-stop; engaging one stops the robots it covers now, not at the timeout."""
        if item.name == "estop":
            self.estopped = msg.engaged
            covered = [r for r in self.world.ids if self.world.spec(r).kind == "robot"]
        else:
            rid = self.keys.robot_id_of(item.key)
            if rid is None:
                return
            (self.robot_estops.add if msg.engaged else self.robot_estops.discard)(rid)
            covered = [rid] if rid in self.world.ids else []
        if msg.engaged:
            _log.warning("e-stop engaged for %s: %s", covered, msg.reason)
            for rid in covered:
                self.world.set_command(rid, 0.0, 0.0)
