"""``insetnav mocap``: mocap frames to ``NS/robot/ID/pose``, one key per tracked robot.

Every second a ProcessStatus on ``NS/mocap/status`` says how many frames came, how many were
rejected and why (``frame/<decode reason>`` from the source, ``frame/out_of_order`` and
``frame/stamp_jump`` from :class:`~mocap_bridge.convert.FrameFilter`, ``body/<reason>`` from
:func:`~mocap_bridge.convert.frame_to_poses`, ``source/<reason>`` for Vicon datagrams), and
how many poses went out. Rejections are also logged, at most once per reason per 5 s.
"""

from __future__ import annotations

import argparse
import logging
import threading
import time
from collections import Counter

import numpy as np
import zenoh

from schemas.bus import Bus, RateLimitedLog, TypedPublisher, open_bus
from schemas.connect import add_connect_args, options_from_args, zenoh_config
from schemas.errors import UsageError
from schemas.keys import KeySpace
from schemas.lifecycle import stop_on_signals
from schemas.messages import MAX_BODIES, MocapFrame, Pose2D, ProcessStatus

from .convert import FrameFilter, frame_to_poses, parse_mapping
from .errors import MocapError
from .sources import SOURCE_KINDS, FrameSource, make_source, parse_source_spec

__all__ = ["StaleWatch", "main", "register", "run"]

_log = logging.getLogger("insetnav.mocap")

#: no frame for this long (s) and the stream is reported stale
STALE_AFTER_S = 0.5
#: how often (s) a stream that stays stale is reported again
STALE_REPEAT_S = 5.0
#: period (s) of the ProcessStatus on NS/mocap/status
STATUS_PERIOD_S = 1.0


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


class _Bridge:
    """Frames in, poses out, with the counts of the status (one per process)."""

    def __init__(self, bus: Bus, source: FrameSource, mapping: dict[str, str] | None,
                 noise_std: float, rate_hz: float | None, rng: np.random.Generator) -> None:
        self.bus = bus
        self.source = source
        self.mapping = mapping
        self.noise_std = noise_std
        self.rng = rng
        self.publishers: dict[str, TypedPublisher[Pose2D]] = {}
        self.frames = FrameFilter()
        self.bodies: Counter[str] = Counter()
        self.received = 0
        self.poses = 0
        self.min_period = 0.0 if rate_hz is None else 1.0 / rate_hz
        self.last_sent = -np.inf
        self.started = time.monotonic()
        self.newest_stamp = 0.0
        self._log = RateLimitedLog(_log)
        self._logged: Counter[str] = Counter()
        self.status_pub = bus.publisher(bus.keys.mocap_status(), ProcessStatus,
                                        drop_when_congested=True)

    def handle(self, batch: list[MocapFrame]) -> None:
        for frame in batch:
            self.received += 1
            if self.frames.check(frame) is not None:
                continue
            self.newest_stamp = frame.stamp
            if 0.0 <= frame.stamp - self.last_sent < self.min_period - 1e-9:
                continue
            self.last_sent = frame.stamp
            for robot_id, pose in frame_to_poses(frame, self.mapping, self.noise_std, self.rng,
                                                 self.bodies):
                pub = self.publishers.get(robot_id)
                if pub is None:
                    if len(self.publishers) >= MAX_BODIES:
                        self.bodies["too_many_robots"] += 1
                        continue
                    pub = self.publishers[robot_id] = self.bus.publisher(
                        self.bus.keys.robot_pose(robot_id), Pose2D, express=True)
                pub.put(pose)
                self.poses += 1
        self._log_new_rejections()

    def rejected(self) -> dict[str, int]:
        """Rejections by ``<input>/<reason>`` (module docstring)."""
        out: Counter[str] = Counter()
        for reason, n in self.source.rejected.items():
            out[reason if reason.startswith("frame/") else f"source/{reason}"] += n
        for reason, n in self.frames.reasons.items():
            if reason != "rebased":
                out[f"frame/{reason}"] += n
        for reason, n in self.bodies.items():
            out[f"body/{reason}"] += n
        return dict(out)

    def _log_new_rejections(self) -> None:
        for reason, n in self.rejected().items():
            if reason.startswith("frame/") and reason[6:] not in self.frames.reasons:
                continue  # a decode reason: the bus's inbox logged it already
            if n > self._logged[reason]:
                self._logged[reason] = n
                self._log.warning(reason, f"rejected mocap input: {reason} ({n} so far)")

    def status(self) -> ProcessStatus:
        return ProcessStatus(
            stamp=self.newest_stamp, process="mocap", uptime_s=time.monotonic() - self.started,
            received={"frame": self.received}, rejected=self.rejected(),
            published={"pose": self.poses, "robots": len(self.publishers),
                       "rebased": self.frames.reasons["rebased"]})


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
        bridge = _Bridge(bus, source, mapping, noise_std, rate_hz, rng)
        stale = StaleWatch(STALE_AFTER_S, STALE_REPEAT_S, time.monotonic())
        next_status = time.monotonic()
        try:
            while not stop.is_set() and not source.finished:
                batch = source.poll(0.1)
                now = time.monotonic()
                if batch:
                    stale.frame(now)
                else:
                    stale.check(now)
                bridge.handle(batch)
                if now >= next_status:
                    bridge.status_pub.put(bridge.status())
                    next_status = now + STATUS_PERIOD_S
        finally:
            source.close()
    _log.info("mocap bridge stopped; %d frames in, %d poses out; rejected: %s",
              bridge.received, bridge.poses, bridge.rejected() or "none")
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
        if not 0.0 <= args.noise_std < float("inf"):
            raise MocapError(f"--noise-std {args.noise_std}: must be a finite number >= 0 (m)")
        if args.rate is not None and not 0.0 < args.rate < float("inf"):
            raise MocapError(f"--rate {args.rate}: must be a finite number > 0 (Hz)")
        if not 0.0 <= args.replay_speed < float("inf"):
            raise MocapError(f"--replay-speed {args.replay_speed}: must be a finite number >= 0")
        if args.seed < 0:
            raise MocapError(f"--seed {args.seed}: must be >= 0")
        parse_source_spec(args.source)
    except MocapError as err:
        raise UsageError(str(err)) from err
    options = options_from_args(args)
    stop = threading.Event()
    stop_on_signals(stop)
    return main(zenoh_config(options), KeySpace(options.namespace), args.source, mapping,
                args.noise_std, args.rate, np.random.default_rng(args.seed), stop,
                replay_speed=args.replay_speed)
