"""``insetnav mocap``: mocap frames to ``NS/robot/ID/pose``, one key per tracked robot."""

from __future__ import annotations

import argparse
import logging
import threading

import numpy as np
import zenoh

from schemas.bus import TypedPublisher, open_bus
from schemas.connect import add_connect_args, options_from_args, stop_on_signals, zenoh_config
from schemas.keys import KeySpace
from schemas.messages import Pose2D

from .convert import FrameFilter, frame_to_poses, parse_mapping
from .errors import MocapError
from .sources import make_source

__all__ = ["main", "register", "run"]

_log = logging.getLogger("insetnav.mocap")


def main(config: zenoh.Config, keys: KeySpace, source_spec: str, mapping: dict[str, str] | None,
         noise_std: float, rate_hz: float | None, rng: np.random.Generator,
         stop: threading.Event) -> int:
    with open_bus(config, keys) as bus:
        source = make_source(source_spec, bus)
        bus.liveliness_token(keys.alive("mocap", "bridge"))
        publishers: dict[str, TypedPublisher[Pose2D]] = {}
        frames = FrameFilter()
        min_period = 0.0 if rate_hz is None else 1.0 / rate_hz
        last_sent = -np.inf
        while not stop.is_set():
            for frame in source.poll(0.1):
                if not frames.accept(frame):
                    continue
                if frame.stamp - last_sent < min_period - 1e-9:
                    continue
                last_sent = frame.stamp
                for robot_id, pose in frame_to_poses(frame, mapping, noise_std, rng):
                    pub = publishers.get(robot_id)
                    if pub is None:
                        pub = publishers[robot_id] = bus.publisher(
                            keys.robot_pose(robot_id), Pose2D, express=True)
                    pub.put(pose)
    _log.info("mocap bridge stopped; %d frames dropped as repeated/out of order", frames.dropped)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("mocap", help="bridge mocap frames to per-robot poses")
    parser.add_argument("--source", default="sim", help="frame source: sim (default)")
    parser.add_argument("--map", action="append", default=[], metavar="NAME=ID",
                        help="publish body NAME as robot ID (repeatable; default: every body)")
    parser.add_argument("--noise-std", type=float, default=0.0, help="pose noise (m)")
    parser.add_argument("--rate", type=float, default=None, metavar="HZ",
                        help="publish at most this rate (default: every frame)")
    parser.add_argument("--seed", type=int, default=0, help="noise seed")
    parser.add_argument("--log-level", default="INFO")
    add_connect_args(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(message)s")
    try:
        mapping = parse_mapping(args.map) if args.map else None
        if args.noise_std < 0 or (args.rate is not None and args.rate <= 0):
            raise MocapError("--noise-std must be >= 0 and --rate > 0")
        if args.source.split(":", 1)[0] != "sim":
            raise MocapError(f"--source {args.source!r}: unknown source (available: sim)")
    except MocapError as err:
        print(f"insetnav mocap: {err}")
        return 2
    options = options_from_args(args)
    stop = threading.Event()
    stop_on_signals(stop)
    return main(zenoh_config(options), KeySpace(options.namespace), args.source, mapping,
                args.noise_std, args.rate, np.random.default_rng(args.seed), stop)
