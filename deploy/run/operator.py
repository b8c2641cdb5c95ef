"""Operator commands for a running session: ``insetnav goal``, ``stop`` and ``status``."""

from __future__ import annotations

import argparse
import dataclasses
import math
import time

from schemas.bus import Inbox, open_bus
from schemas.connect import ConnectOptions, add_connect_args, options_from_args, zenoh_config
from schemas.errors import UsageError
from schemas.keys import KeySpace, validate_id
from schemas.messages import WORLD_LIMIT_M, AgentStatus, EStop, Goal

__all__ = ["register"]

#: how long a one-shot latched put stays up so that late joiners can fetch it (s)
LATCH_HOLD_S = 1.0
#: s: goal, stop and status give up on an unreachable router after this
ONE_SHOT_CONNECT_S = 10.0
#: longest e-stop reason (EStop.reason)
_MAX_REASON = 1024
#: longest ``status --wait`` (s)
_MAX_WAIT_S = 3600.0


def _goal(args: argparse.Namespace) -> int:
    try:
        robot_id = validate_id(args.id)
        for name in ("x", "y"):
            if not abs(getattr(args, name)) <= WORLD_LIMIT_M:
                raise ValueError(f"{name} {getattr(args, name)}: expected a finite coordinate "
                                 f"within +-{WORLD_LIMIT_M:g} m")
        if not 0.0 < args.tolerance < math.inf:
            raise ValueError(f"--tolerance {args.tolerance}: expected a finite number > 0 (m)")
        goal = Goal(stamp=time.time(), x=args.x, y=args.y, tolerance=args.tolerance)
    except ValueError as err:
        raise UsageError(str(err)) from err
    options = _one_shot(options_from_args(args))
    keys = KeySpace(options.namespace)
    with open_bus(zenoh_config(options), keys) as bus:
        bus.latched_publisher(keys.robot_goal(robot_id), Goal).put(goal)
        time.sleep(LATCH_HOLD_S)
    print(f"goal of {robot_id}: ({args.x}, {args.y})")
    return 0


def _one_shot(options: ConnectOptions) -> ConnectOptions:
    """A command that runs once gives up on an unreachable router (exit 1, a message)
    after ONE_SHOT_CONNECT_S unless --connect-timeout says otherwise: an operator must
    learn that a goal or an e-stop did not go out, not wait for ever."""
    if options.connect_timeout_s is not None:
        return options
    return dataclasses.replace(options, connect_timeout_s=ONE_SHOT_CONNECT_S)


def _stop(args: argparse.Namespace) -> int:
    options = _one_shot(options_from_args(args))
    keys = KeySpace(options.namespace)
    engaged = not args.release
    reason = args.reason or ("operator stop" if engaged else "released")
    try:
        key = keys.robot_estop(validate_id(args.id)) if args.id else keys.estop()
        if len(reason) > _MAX_REASON:
            raise ValueError(f"--reason: {len(reason)} characters, at most {_MAX_REASON}")
    except ValueError as err:
        raise UsageError(str(err)) from err
    with open_bus(zenoh_config(options), keys) as bus:
        bus.latched_publisher(key, EStop).put(EStop(stamp=time.time(), engaged=engaged,
                                                    reason=reason))
        time.sleep(LATCH_HOLD_S)
    print(f"{'engaged' if engaged else 'released'} e-stop on {key}")
    return 0


def _status(args: argparse.Namespace) -> int:
    if not 0.0 <= args.wait <= _MAX_WAIT_S:
        raise UsageError(f"--wait {args.wait}: expected 0-{_MAX_WAIT_S:g} s")
    options = _one_shot(options_from_args(args))
    keys = KeySpace(options.namespace)
    with open_bus(zenoh_config(options), keys) as bus:
        inbox = Inbox()
        bus.subscribe(inbox, keys.robot_status("*"), AgentStatus, "status")
        alive = bus.alive(keys.alive_all())
        statuses: dict[str, AgentStatus] = {}
        deadline = time.monotonic() + args.wait
        while time.monotonic() < deadline:
            inbox.wait(0.1)
            for item in inbox.drain():
                if isinstance(item.msg, AgentStatus):
                    statuses[item.msg.robot_id] = item.msg
    print(f"alive: {', '.join(sorted(alive)) or 'nothing'}")
    for rid, st in sorted(statuses.items()):
        dist = "-" if st.distance_to_goal is None else f"{st.distance_to_goal:.2f} m"
        rejected = sum(st.rejected.values())
        print(f"{rid:>8} {st.state:<10} to goal {dist:>8}  plans {st.plans:>6}  "
              f"plan p50 {st.compute_ms_median:.2f} ms  rejected {rejected}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    if "goal" in subparsers.choices:
        return
    goal = subparsers.add_parser("goal", help="set a robot's goal in a running session")
    goal.add_argument("id", help="robot id")
    goal.add_argument("x", type=float)
    goal.add_argument("y", type=float)
    goal.add_argument("--tolerance", type=float, default=0.05)
    add_connect_args(goal)
    goal.set_defaults(func=_goal)

    stop = subparsers.add_parser("stop", help="engage (or --release) the latched e-stop")
    which = stop.add_mutually_exclusive_group()
    which.add_argument("id", nargs="?", help="one robot")
    which.add_argument("--all", action="store_true", help="every robot (the default)")
    stop.add_argument("--release", action="store_true", help="release instead of engage")
    stop.add_argument("--reason", default="")
    add_connect_args(stop)
    stop.set_defaults(func=_stop)

    status = subparsers.add_parser("status", help="who is alive and what each agent reports")
    status.add_argument("--wait", type=float, default=1.5, help="listen this long (s)")
    add_connect_args(status)
    status.set_defaults(func=_status)
