"""The plain data of the contract monitor (:mod:`sim_world.monitor.contract`): what a plan must
provide, the violation records, and the JSON form of a summary's events.

Split from the monitor so that its step loop reads on its own; nothing here holds state.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import asdict, dataclass
from typing import Literal, Protocol

__all__ = ["KINDS", "MAX_LISTED_EVENTS", "MODES", "STATUSES", "ContractEvent", "PlanLike",
           "PlanRecord", "ViolationKind", "all_finite", "event_dict", "finite"]

ViolationKind = Literal["left_set", "body_entered", "static_overlap", "moved_while_holding"]
KINDS: tuple[ViolationKind, ...] = (
    "left_set", "body_entered", "static_overlap", "moved_while_holding")
#: events listed in :meth:`ContractMonitor.summary` (counts are always complete)
MAX_LISTED_EVENTS = 100
STATUSES = frozenset({"ok", "latched", "holding", "margin_relaxed", "stalled", "escape",
                      "dodge"})
MODES = frozenset({"forward", "reverse"})


class PlanLike(Protocol):
    """What the monitor reads from a plan; ``schemas.messages.PlanInfo`` satisfies it."""

    @property
    def stamp(self) -> float: ...
    @property
    def seq(self) -> int: ...
    @property
    def waypoint_x(self) -> float: ...
    @property
    def waypoint_y(self) -> float: ...
    @property
    def radius(self) -> float: ...
    @property
    def mode(self) -> str: ...
    @property
    def status(self) -> str: ...


@dataclass(frozen=True)
class ContractEvent:
    """One violation of one plan. Lengths m (depth > 0 is how far past the boundary), times s.

    ``other_id`` is the intruding body for ``body_entered``, None otherwise. ``t_adopt`` is the
    caller's adoption time, ``plan_stamp`` the scan stamp the plan answered.
    """

    robot_id: str
    kind: ViolationKind
    other_id: str | None
    depth_m: float
    t_worst: float
    first_depth_m: float
    t_first: float
    plan_seq: int
    plan_stamp: float
    t_adopt: float
    mode: str
    status: str
    waypoint: tuple[float, float]
    radius_m: float


@dataclass(slots=True)
class PlanRecord:
    """One accepted plan and where the monitor keeps it (slot -1: none)."""

    robot_id: str
    seq: int
    stamp: float
    w: tuple[float, float]
    radius: float
    mode: str
    status: str
    t_adopt: float
    number: int = -1  # order of acceptance, identifies the plan in event keys
    slot: int = -1
    self_open: bool = False
    body_open: bool = False


def all_finite(xs: tuple[object, ...]) -> bool:
    """Every entry a finite real number (one C loop: this runs for every plan)."""
    try:
        return all(map(math.isfinite, xs))  # type: ignore[arg-type]
    except TypeError:  # a str, None, ...
        return False


def finite(x: object) -> bool:
    """A finite real number (a plain float first: the ABC check is slow on the plan path)."""
    return (type(x) is float or isinstance(x, numbers.Real)) and math.isfinite(x)  # type: ignore[arg-type]


def event_dict(e: ContractEvent) -> dict:
    d = asdict(e)
    d["waypoint"] = list(e.waypoint)
    return d
