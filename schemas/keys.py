"""Zenoh key expressions of the key space, built and parsed in one place.

The key space is described in deploy/docs/contract.md, "Key space".

Ids (robots, humans, process roles) are ``[A-Za-z0-9_-]{1,64}``, so they never contain
``/``, ``*``, ``$`` or ``?`` and cannot widen a key expression. The namespace is one or more
such segments joined by ``/`` (e.g. ``insetnav`` or ``lab/session3``).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Final, Literal, get_args

from schemas.errors import SchemaError

__all__ = ["ANY", "DEFAULT_NAMESPACE", "ROBOT_TOPICS", "KeySpace", "RobotTopic", "validate_id",
           "validate_namespace"]

DEFAULT_NAMESPACE: Final = "insetnav"

RobotTopic = Literal["scan", "pose", "goal", "cmd_vel", "plan", "status", "estop"]
#: the per-robot topics under ``NS/robot/ID/``
ROBOT_TOPICS: Final[frozenset[str]] = frozenset(get_args(RobotTopic))

_ID_RE: Final = re.compile(r"[A-Za-z0-9_-]{1,64}")


#: the id of a key expression that matches every robot (or human, or process) of a kind
ANY: Final = "*"


def validate_id(value: object) -> str:
    """Return ``value`` if it is a valid id (``[A-Za-z0-9_-]{1,64}``), else raise SchemaError."""
    if not isinstance(value, str) or _ID_RE.fullmatch(value) is None:
        raise SchemaError(f"invalid id {value!r}: expected 1-64 characters of [A-Za-z0-9_-]")
    return value


def validate_namespace(value: object) -> str:
    """Return ``value`` if it is ``/``-separated id-like segments, else raise SchemaError."""
    if not isinstance(value, str) or not value or not all(
        _ID_RE.fullmatch(seg) for seg in value.split("/")
    ):
        raise SchemaError(
            f"invalid namespace {value!r}: expected '/'-separated segments of [A-Za-z0-9_-]")
    return value


@dataclass(frozen=True)
class KeySpace:
    """All keys of one session, under namespace ``ns``."""

    ns: str = DEFAULT_NAMESPACE

    def __post_init__(self) -> None:
        validate_namespace(self.ns)

    # -- per robot ------------------------------------------------------------------------
    def robot_prefix(self, robot_id: str) -> str:
        """``NS/robot/ID``: everything an agent may declare lives below this.

        ``robot_id`` may be :data:`ANY` for a key expression over every robot.
        """
        return f"{self.ns}/robot/{robot_id if robot_id == ANY else validate_id(robot_id)}"

    def robot(self, robot_id: str, topic: RobotTopic) -> str:
        """``NS/robot/ID/TOPIC`` for a topic in :data:`ROBOT_TOPICS`."""
        if topic not in ROBOT_TOPICS:
            raise SchemaError(f"unknown robot topic {topic!r}; one of {sorted(ROBOT_TOPICS)}")
        return f"{self.robot_prefix(robot_id)}/{topic}"

    def robot_scan(self, robot_id: str) -> str:
        return self.robot(robot_id, "scan")

    def robot_pose(self, robot_id: str) -> str:
        return self.robot(robot_id, "pose")

    def robot_goal(self, robot_id: str) -> str:
        return self.robot(robot_id, "goal")

    def robot_cmd_vel(self, robot_id: str) -> str:
        return self.robot(robot_id, "cmd_vel")

    def robot_plan(self, robot_id: str) -> str:
        return self.robot(robot_id, "plan")

    def robot_status(self, robot_id: str) -> str:
        return self.robot(robot_id, "status")

    def robot_estop(self, robot_id: str) -> str:
        return self.robot(robot_id, "estop")

    # -- shared ---------------------------------------------------------------------------
    def human_cmd_vel(self, human_id: str) -> str:
        return f"{self.ns}/human/{human_id if human_id == ANY else validate_id(human_id)}/cmd_vel"

    def estop(self) -> str:
        """Fleet-wide emergency stop."""
        return f"{self.ns}/estop"

    def mocap_frame(self) -> str:
        return f"{self.ns}/mocap/frame"

    def sim_state(self) -> str:
        return f"{self.ns}/sim/state"

    def sim_events(self) -> str:
        return f"{self.ns}/sim/events"

    def sim_clock(self) -> str:
        return f"{self.ns}/sim/clock"

    def sim_status(self) -> str:
        """sim_world's ProcessStatus (1 Hz): inputs received and rejected by reason."""
        return f"{self.ns}/sim/status"

    def mocap_status(self) -> str:
        """mocap_bridge's ProcessStatus (1 Hz): frames received, dropped, poses published."""
        return f"{self.ns}/mocap/status"

    def alive(self, role: str, entity_id: str) -> str:
        """Liveliness token key ``NS/alive/ROLE/ID``."""
        entity = entity_id if entity_id == ANY else validate_id(entity_id)
        return f"{self.ns}/alive/{validate_id(role)}/{entity}"

    def alive_all(self) -> str:
        return f"{self.ns}/alive/**"

    # -- parsing --------------------------------------------------------------------------
    def _relative(self, key: str) -> list[str] | None:
        prefix = self.ns + "/"
        if not isinstance(key, str) or not key.startswith(prefix):
            return None
        return key[len(prefix):].split("/")

    def robot_id_of(self, key: str) -> str | None:
        """The ID of a key ``NS/robot/ID`` or ``NS/robot/ID/TOPIC``; None otherwise."""
        parts = self._relative(key)
        if parts is None or len(parts) not in (2, 3) or parts[0] != "robot":
            return None
        if len(parts) == 3 and parts[2] not in ROBOT_TOPICS:
            return None
        return parts[1] if _ID_RE.fullmatch(parts[1]) else None

    def parse_alive(self, key: str) -> tuple[str, str] | None:
        """``(role, id)`` of a liveliness key ``NS/alive/ROLE/ID``; None otherwise."""
        parts = self._relative(key)
        if parts is None or len(parts) != 3 or parts[0] != "alive":
            return None
        role, entity_id = parts[1], parts[2]
        if _ID_RE.fullmatch(role) and _ID_RE.fullmatch(entity_id):
            return role, entity_id
        return None
