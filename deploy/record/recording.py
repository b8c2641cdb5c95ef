"""A recording (``run.mcap`` of ``insetnav record``) read back: what the report and its figures
use, in stamp order. Shared by :mod:`deploy.record.report` and :mod:`deploy.record.figures`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Final

import numpy as np
from pydantic import ValidationError

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

from deploy.errors import ReportError
from schemas.messages import AgentStatus, Goal, Message, PlanInfo, SimEvent, WorldState
from schemas.scenario import Scenario, scenario_from_mapping
from sim_world.geometry import StaticMap, make_static_map

__all__ = ["Recording", "load_recording", "static_map_of"]

_SCENARIO_ATTACHMENT: Final = "scenario.toml"  # deploy.record.recorder.SCENARIO_ATTACHMENT
_WANTED: Final[dict[str, type[Message]]] = {
    m.TYPE_TAG: m for m in (WorldState, PlanInfo, Goal, AgentStatus, SimEvent)}


@dataclass
class Recording:
    """What the report needs from a recording, in stamp order."""

    scenario: Scenario | None
    states: list[WorldState] = field(default_factory=list)
    plans: dict[str, list[PlanInfo]] = field(default_factory=dict)
    goals: dict[str, Goal] = field(default_factory=dict)  # the last per robot
    statuses: dict[str, AgentStatus] = field(default_factory=dict)  # the last per robot
    events: list[SimEvent] = field(default_factory=list)


def _robot_of(topic: str) -> str | None:
    parts = topic.strip("/").split("/")
    return parts[-2] if len(parts) >= 3 and parts[-3] == "robot" else None


def _scenario_from_bytes(data: bytes, source: str) -> Scenario:
    try:
        return scenario_from_mapping(tomllib.loads(data.decode("utf-8")), source=source)
    except (UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise ReportError(f"{source}: {err}") from None


def load_recording(mcap_path: Path, scenario_file: Path | None = None) -> Recording:
    """Read the messages the report needs from an MCAP file of ``insetnav record``."""
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    try:
        with mcap_path.open("rb") as f:
            reader = make_reader(f)
            scenario = None
            for att in reader.iter_attachments():
                if att.name == _SCENARIO_ATTACHMENT:
                    scenario = _scenario_from_bytes(att.data, f"{mcap_path}:{att.name}")
            if scenario is None and scenario_file is not None and scenario_file.is_file():
                scenario = _scenario_from_bytes(scenario_file.read_bytes(), str(scenario_file))
            rec = Recording(scenario)
            summary = reader.get_summary()
            topics = None if summary is None else [
                c.topic for c in summary.channels.values() if c.message_encoding == "json"
                and summary.schemas[c.schema_id].name in _WANTED]
            for schema, channel, message in reader.iter_messages(topics=topics,
                                                                 log_time_order=True):
                model = _WANTED.get(schema.name) if schema is not None else None
                if model is None or channel.message_encoding != "json":
                    continue
                msg = model.model_validate_json(message.data, strict=False)
                _add(rec, channel.topic, msg)
    except (OSError, McapError, ValidationError, ValueError) as err:
        raise ReportError(f"{mcap_path}: {err}") from None
    rec.states.sort(key=lambda s: s.stamp)
    return rec


def _add(rec: Recording, topic: str, msg: Message) -> None:
    robot = _robot_of(topic)
    if isinstance(msg, WorldState):
        rec.states.append(msg)
    elif isinstance(msg, SimEvent):
        rec.events.append(msg)
    elif robot is None:
        return
    elif isinstance(msg, PlanInfo):
        rec.plans.setdefault(robot, []).append(msg)
    elif isinstance(msg, Goal):
        rec.goals[robot] = msg
    elif isinstance(msg, AgentStatus):
        rec.statuses[robot] = msg


def static_map_of(rec: Recording) -> StaticMap:
    """The scenario's static map; without a scenario, an empty one around the bodies."""
    if rec.scenario is not None:
        w = rec.scenario.world
        return make_static_map(w.bounds, w.walls, w.circles().tolist(), w.segments().tolist())
    xy = np.array([(b.x, b.y) for s in rec.states for b in s.bodies]).reshape(-1, 2)
    lo = xy.min(axis=0) - 1.0 if xy.size else np.array([-1.0, -1.0])
    hi = xy.max(axis=0) + 1.0 if xy.size else np.array([1.0, 1.0])
    return make_static_map((lo[0], lo[1], hi[0], hi[1]), False, [], [])
