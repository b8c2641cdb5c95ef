"""``insetnav mocap``: mocap frames to ``NS/robot/ID/pose``, one key per tracked robot."""

from __future__ import annotations

import argparse
import logging
import sys
import threading
import time

import numpy as np
import zenoh

from schemas.bus import TypedPublisher, open_bus
from schemas.connect import add_connect_args, options_from_args, stop_on_signals, zenoh_config
from schemas.keys import KeySpace
from schemas.messages import Pose2D

from .convert import FrameFilter, frame_to_poses, parse_mapping
from .errors import MocapError
from .sources import SOURCE_KINDS, make_source, parse_source_spec

__all__ = ["StaleWatch", "main", "register", "run"]

_log = logging.getLogger("insetnav.mocap")

#: no frame for this long (s) and the stream is reported stale
STALE_AFTER_S = 0.5
#: how often (s) a stream that stays stale is reported again
STALE_REPEAT_S = 5.0


class StaleWatch:
    """Says once when frames stop coming, again every ``repeat_s``, and when they resume."""

    def __init__(self, after_s: float, repeat_s: float, now: float) -> None:
        self._after = after_s
        self._repeat = repeat_s
        self._last_frame = now
        self._last_report: float | None = None

    def frame(self, now: float) -> None:
        if self._last_report is not None:
            _log.warning("mocap stream back after %.1f s without frames",
                         now - self._last_frame)
            self._last_report = None
        self._last_frame = now

    def check(self, now: float) -> bool:
        """True (and a warning) when the stream is stale and due to be reported."""
        silent = now - self._last_frame
        if silent < self._after:
            return False
        if self._last_report is not None and now - self._last_report < self._repeat:
            return False
        self._last_report = now
        _log.warning("mocap stream stale: no frame for %.1f s; robots get no poses", silent)
        return True


def main(config: zenoh.Config, keys: KeySpace, source_spec: str, mapping: dict[str, str] | None,
         noise_std: float, rate_hz: float | None, rng: np.random.Generator,
         stop: threading.Event, replay_speed: float = 1.0) -> int:
    with open_bus(config, keys) as bus:
        try:
            source = make_source(source_spec, bus, replay_speed)
        except MocapError as err:
            _log.error("%s", err)
            return 2
        bus.liveliness_token(keys.alive("mocap", "bridge"))
        publishers: dict[str, TypedPublisher[Pose2D]] = {}
        frames = FrameFilter()
        min_period = 0.0 if rate_hz is None else 1.0 / rate_hz
        last_sent = -np.inf
        stale = StaleWatch(STALE_AFTER_S, STALE_REPEAT_S, time.monotonic())
        try:
            while not stop.is_set() and not source.finished:
                batch = source.poll(0.1)
                now = time.monotonic()
                if batch:
                    stale.frame(now)
                else:
                    stale.check(now)
                for frame in batch:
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
        finally:
            source.close()
    _log.info("mocap bridge stopped; %d frames dropped as repeated/out of order; "
              "rejected by the source: %s", frames.dropped, source.rejected or "none")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("mocap", help="bridge mocap frames to per-robot poses")
    parser.add_argument("--source", default="sim",
                        help=f"frame source: {', '.join(SOURCE_KINDS)} (default sim)")
    parser.add_argument("--map", action="append", default=[], metavar="NAME=ID",
                        help="publish body NAME as robot ID (repeatable; default: every body)")
    parser.add_argument("--noise-std", type=float, default=0.0, help="pose noise (m)")
    parser.add_argument("--rate", type=float, default=None, metavar="HZ",
                        help="publish at most this rate (default: every frame)")
    parser.add_argument("--replay-speed", type=float, default=1.0, metavar="X",
                        help="replay: 1 = recorded speed, 0 = as fast as possible")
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
        if not args.replay_speed >= 0:
            raise MocapError("--replay-speed must be >= 0")
        parse_source_spec(args.source)
    except MocapError as err:
        print(f"insetnav mocap: {err}", file=sys.stderr)
        return 2
    options = options_from_args(args)
    stop = threading.Event()
    stop_on_signals(stop)
    return main(zenoh_config(options), KeySpace(options.namespace), args.source, mapping,
                args.noise_std, args.rate, np.random.default_rng(args.seed), stop,
                replay_speed=args.replay_speed)
