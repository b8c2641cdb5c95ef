"""``insetnav record --out run.mcap``: every message of a session into MCAP, with Foxglove schemas.

What the file holds (topics):

* ``/NS/...``: every message of the key space (deploy/docs/contract.md) on its own key, as
  JSON with a JSON Schema named by the message's ``TYPE_TAG`` (``insetnav/WorldState``, ...).
  Non-finite scan ranges are ``null`` there; the ``/scan/ID`` copy keeps them.
* ``/scene/bodies``, ``/scene/plans``, ``/scene/goals``, ``/scene/static``: foxglove.SceneUpdate
  (discs, heading arrows, ids; invariant sets, waypoints; goals; walls and obstacles).
* ``/tf``: foxglove.FrameTransforms ``world -> ID/base_link -> ID/base_scan`` from the poses.
* ``/scan/ID``: foxglove.LaserScan of each robot in its own frame.

Log times are the message stamps (sim time in simulation), so a lockstep run replays at
sim speed. ``--scenario FILE`` draws its walls and obstacles and is attached to the file,
so that ``insetnav report run.mcap`` can recompute metrics from the file alone.
SIGINT/SIGTERM end the recording cleanly (summary and index written).

:class:`SceneLogger` turns messages into channel writes on a ``foxglove.Context``; the
recorder connects that context to an MCAP writer and ``insetnav viz`` to a WebSocket server.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, Final

import foxglove
import zenoh
from foxglove.channels import FrameTransformsChannel, LaserScanChannel, SceneUpdateChannel
from pydantic.json_schema import GenerateJsonSchema
from pydantic_core import core_schema

from deploy.record import scene
from schemas.bus import Bus, Inbox, open_bus
from schemas.connect import add_connect_args, options_from_args, zenoh_config
from schemas.errors import UsageError
from schemas.keys import KeySpace
from schemas.lifecycle import stop_on_signals
from schemas.messages import (
    AgentStatus,
    Clock,
    EStop,
    Goal,
    LaserScan,
    Message,
    MocapFrame,
    PlanInfo,
    Pose2D,
    SimEvent,
    Twist2D,
    WorldState,
)
from schemas.scenario import Scenario, ScenarioError, WorldConfig, load_scenario

__all__ = ["SCENARIO_ATTACHMENT", "SceneLogger", "bridge", "json_schema", "record", "register",
           "run", "subscribe_all", "subscribe_robot"]

_log = logging.getLogger("insetnav.record")

#: name of the attached scenario file inside a recording
SCENARIO_ATTACHMENT: Final = "scenario.toml"
#: unread samples kept per key before the oldest is dropped (the loop drains every 50 ms)
_BACKLOG: Final = 4096


class _ArraysAsLists(GenerateJsonSchema):
    """JSON Schema for our models: float32 array fields are arrays of numbers (or null)."""

    def function_plain_schema(self, schema: core_schema.PlainValidatorFunctionSchema
                              ) -> dict[str, Any]:
        return {"type": "array", "items": {"type": ["number", "null"]}}


def json_schema(model: type[Message]) -> foxglove.Schema:
    """The JSON Schema of a message model, named by its TYPE_TAG."""
    data = model.model_json_schema(schema_generator=_ArraysAsLists)
    data["title"] = model.TYPE_TAG
    return foxglove.Schema(name=model.TYPE_TAG, encoding="jsonschema",
                           data=json.dumps(data).encode())


class SceneLogger:
    """Logs messages of one session on the channels of a ``foxglove.Context``.

    ``log(key, msg)`` writes the message as JSON on ``/key`` and its scene form on the
    scene topics (:mod:`deploy.record.scene`). ``counts`` is the number of messages per topic.
    """

    def __init__(self, context: foxglove.Context, keys: KeySpace,
                 world: WorldConfig | None = None) -> None:
        self._ctx = context
        self._keys = keys
        self._world = world
        self._raw: dict[str, foxglove.Channel] = {}
        self._schemas: dict[type[Message], foxglove.Schema] = {}
        self._scans: dict[str, LaserScanChannel] = {}
        self._scan_frames: dict[str, str] = {}
        self._bodies = SceneUpdateChannel(scene.BODIES_TOPIC, context=context)
        self._plans = SceneUpdateChannel(scene.PLANS_TOPIC, context=context)
        self._goals = SceneUpdateChannel(scene.GOALS_TOPIC, context=context)
        self._static = SceneUpdateChannel(scene.STATIC_TOPIC, context=context)
        self._tf = FrameTransformsChannel(scene.TF_TOPIC, context=context)
        self._last_goals: dict[str, Goal] = {}
        self.counts: Counter[str] = Counter()

    def _raw_channel(self, key: str, model: type[Message]) -> foxglove.Channel:
        channel = self._raw.get(key)
        if channel is None:
            schema = self._schemas.get(model)
            if schema is None:
                schema = self._schemas[model] = json_schema(model)
            channel = self._raw[key] = foxglove.Channel(
                "/" + key, schema=schema, message_encoding="json", context=self._ctx)
        return channel

    def log(self, key: str, msg: Message) -> None:
        """Record one message received on ``key``."""
        t = scene.log_time_ns(msg.stamp)
        topic = "/" + key
        self._raw_channel(key, type(msg)).log(msg.model_dump_json().encode(), log_time=t)
        self.counts[topic] += 1
        robot = self._keys.robot_id_of(key)
        if isinstance(msg, WorldState):
            self._put(self._bodies, scene.bodies_update(msg), t)
        elif robot is None:
            return
        elif isinstance(msg, PlanInfo):
            self._put(self._plans, scene.plan_update(robot, msg), t)
        elif isinstance(msg, Goal):
            self._last_goals[robot] = msg
            self._put(self._goals, scene.goal_update(robot, msg), t)
        elif isinstance(msg, Pose2D):
            frame = self._scan_frames.get(robot, "base_scan")
            self._put(self._tf, scene.pose_transforms(robot, msg, frame), t)
        elif isinstance(msg, LaserScan):
            self._scan_frames[robot] = msg.frame_id
            channel = self._scans.get(robot)
            if channel is None:
                channel = self._scans[robot] = LaserScanChannel(scene.scan_topic(robot),
                                                                context=self._ctx)
            self._put(channel, scene.scan_message(robot, msg), t)

    def log_static(self, stamp: float) -> None:
        """Walls and obstacles (when a world was given) and the last goal of every robot;
        a live viewer that connects later gets them with the next call."""
        t = scene.log_time_ns(stamp)
        if self._world is not None:
            self._put(self._static, scene.static_update(self._world, stamp), t)
        for robot, goal in self._last_goals.items():
            self._put(self._goals, scene.goal_update(robot, goal), t)

    def _put(self, channel: Any, message: Any, t: int) -> None:
        channel.log(message, log_time=t)
        self.counts[channel.topic()] += 1


def subscribe_all(bus: Bus, inbox: Inbox) -> None:
    """Subscribe ``inbox`` to every key of the key space, keeping every sample."""
    k = bus.keys
    any_robot = "*"
    plain: list[tuple[str, type[Message], str]] = [
        (k.robot_scan(any_robot), LaserScan, "scan"),
        (k.robot_pose(any_robot), Pose2D, "pose"),
        (k.robot_cmd_vel(any_robot), Twist2D, "cmd_vel"),
        (k.robot_plan(any_robot), PlanInfo, "plan"),
        (k.robot_status(any_robot), AgentStatus, "status"),
        (k.human_cmd_vel(any_robot), Twist2D, "human_cmd_vel"),
        (k.mocap_frame(), MocapFrame, "mocap"),
        (k.sim_state(), WorldState, "state"),
        (k.sim_events(), SimEvent, "event"),
        (k.sim_clock(), Clock, "clock"),
    ]
    for key, model, name in plain:
        bus.subscribe(inbox, key, model, name, keep_every=_BACKLOG)
    bus.subscribe(inbox, k.estop(), EStop, "estop", latched=True)


def subscribe_robot(bus: Bus, inbox: Inbox, robot_id: str) -> None:
    """The latched keys of one robot (goal, e-stop), so a late recorder gets their last value.

    Per robot, not one wildcard: a wildcard advanced subscriber's history query returned
    only some of eight latched goals here (zenoh 1.10), per-key ones every time.
    """
    k = bus.keys
    bus.subscribe(inbox, k.robot_goal(robot_id), Goal, "goal", latched=True)
    bus.subscribe(inbox, k.robot_estop(robot_id), EStop, "robot_estop", latched=True)


def bridge(bus: Bus, logger: SceneLogger, stop: threading.Event, *,
           robot_ids: Sequence[str] = (), republish_every_s: float | None = None,
           on_message: Callable[[str, Message], None] | None = None) -> None:
    """Log every message of the session until ``stop``; then take what is still queued.

    Latched keys are subscribed for ``robot_ids`` at once and for any other robot when
    it is first heard of. ``republish_every_s`` repeats the static scene and goals (for
    live viewers that connect later).
    """
    inbox = Inbox()
    subscribe_all(bus, inbox)
    known: set[str] = set()
    for robot in robot_ids:
        known.add(robot)
        subscribe_robot(bus, inbox, robot)
    newest = 0.0
    logger.log_static(newest)
    next_static = time.monotonic() + (republish_every_s or 0.0)
    draining = False
    while True:
        if not draining:
            inbox.wait(0.05)
        for item in inbox.drain():
            if item.msg is None:
                continue  # rejected by decoding; counted in inbox.rejected
            robot = bus.keys.robot_id_of(item.key)
            if robot is not None and robot not in known:
                known.add(robot)
                subscribe_robot(bus, inbox, robot)
            newest = max(newest, item.msg.stamp)
            logger.log(item.key, item.msg)
            if on_message is not None:
                on_message(item.key, item.msg)
        if draining:
            break
        if republish_every_s is not None and time.monotonic() >= next_static:
            logger.log_static(newest)
            next_static = time.monotonic() + republish_every_s
        if stop.is_set():
            time.sleep(0.1)  # samples already in flight land in the inbox
            draining = True
    if inbox.rejected:
        _log.warning("rejected on decoding: %s", dict(inbox.rejected))


def _load_world(path: Path | None) -> tuple[Scenario | None, bytes | None]:
    if path is None:
        return None, None
    return load_scenario(path), path.read_bytes()


def record(config: Any, keys: KeySpace, out: Path, stop: threading.Event, *,
           scenario_file: Path | None = None, overwrite: bool = False) -> Counter[str]:
    """Record the session into ``out`` until ``stop``; return messages per topic."""
    scenario, scenario_bytes = _load_world(scenario_file)
    out.parent.mkdir(parents=True, exist_ok=True)
    context = foxglove.Context()
    writer = foxglove.open_mcap(out, allow_overwrite=overwrite, context=context)
    try:
        meta = {"namespace": keys.ns, "tool": "insetnav record"}
        if scenario is not None:
            meta["scenario"] = scenario.name
            meta["seed"] = str(scenario.seed)
        writer.write_metadata("insetnav", meta)
        if scenario_bytes is not None:
            writer.attach(log_time=0, create_time=time.time_ns(), name=SCENARIO_ATTACHMENT,
                          media_type="application/toml", data=scenario_bytes)
        logger = SceneLogger(context, keys, None if scenario is None else scenario.world)
        with open_bus(config, keys) as bus:
            bus.liveliness_token(keys.alive("recorder", "mcap"))
            robots = [] if scenario is None else [r.id for r in scenario.robots]
            bridge(bus, logger, stop, robot_ids=robots)
    finally:
        writer.close()
    return logger.counts


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("record", help="record a session into MCAP (Foxglove)")
    parser.add_argument("--out", type=Path, required=True, help="MCAP file to write")
    parser.add_argument("--scenario", type=Path,
                        help="scenario TOML: draw its walls/obstacles and attach it")
    parser.add_argument("--force", action="store_true", help="overwrite an existing file")
    parser.add_argument("--log-level", default="INFO")
    add_connect_args(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(message)s")
    if args.out.is_dir():
        raise UsageError(f"--out {args.out} is a folder, not a file")
    if args.out.exists() and not args.force:
        raise UsageError(f"--out {args.out} exists (use --force to overwrite)")
    try:
        _load_world(args.scenario)
    except (ScenarioError, OSError) as err:
        raise UsageError(f"--scenario: {err}") from err
    try:
        args.out.parent.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UsageError(f"--out {args.out}: cannot create its folder: {err.strerror}") from err
    options = options_from_args(args)
    stop = threading.Event()
    stop_on_signals(stop)
    try:
        counts = record(zenoh_config(options), KeySpace(options.namespace), args.out, stop,
                        scenario_file=args.scenario, overwrite=args.force)
    except zenoh.ZError as err:
        print(f"insetnav record: {err}", file=sys.stderr)
        return 1
    _log.info("wrote %s: %d messages on %d topics", args.out, sum(counts.values()), len(counts))
    return 0
