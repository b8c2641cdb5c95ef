"""``insetnav ros2-bridge``: one TurtleBot3's ROS 2 stack on the insetnav bus.

ROS -> us: ``<ros ns>/scan`` (CDR sensor_msgs/LaserScan) becomes ``NS/robot/ID/scan``,
sanitised and moved into the base frame (:mod:`deploy.lab.ros2_msgs`).
Us -> ROS: ``NS/robot/ID/cmd_vel`` (Twist2D) becomes ``<ros ns>/cmd_vel`` (CDR Twist, or
TwistStamped with ``--stamped``).

A second line of defence behind the agent: while an e-stop is engaged (``NS/estop`` or
``NS/robot/ID/estop``, latched, so a bridge started late still sees it) or when the last
command is older than ``--cmd-timeout``, the robot is sent zero commands, repeated at
``--hold-rate``. Key formats: ``bridge`` (zenoh-bridge-ros2dds: ``<ns>/scan``) or
``rmw_zenoh`` (``<domain>/<ns>/scan/<type>/<hash>``). ROS traffic can stay on the Pi:
``--ros-connect tcp/127.0.0.1:7447`` opens a second session to the local ROS-side zenoh
router, so only our own keys cross the lab network and its ACL.
"""

from __future__ import annotations

import argparse
import json
import logging
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import zenoh

from deploy.errors import Ros2BridgeError, Ros2DecodeError
from deploy.lab.ros2_msgs import (
    SCAN_TIMINGS,
    SCAN_TYPE,
    TWIST_STAMPED_TYPE,
    TWIST_TYPE,
    Distro,
    Mount,
    ScanTiming,
    SensorLimits,
    make_cmd_encoder,
    make_scan_decoder,
    rmw_zenoh_key,
)
from schemas.bus import Inbox, RateLimitedLog, TypedPublisher, open_bus
from schemas.connect import add_connect_args, options_from_args, zenoh_config
from schemas.errors import UsageError
from schemas.keys import KeySpace, validate_id
from schemas.lifecycle import stop_on_signals
from schemas.messages import EStop, LaserScan, Twist2D

__all__ = ["BridgeSettings", "CommandGate", "main", "register", "ros_keys", "run"]

_log = logging.getLogger("insetnav.ros2_bridge")


#: a command beyond this many times the limits is dropped, not clipped
ABSURD = 10.0


@dataclass(frozen=True)
class BridgeSettings:
    robot_id: str
    ros_namespace: str = ""
    key_format: str = "bridge"        # bridge | rmw_zenoh
    distro: Distro = "humble"
    stamped: bool = False
    domain: int = 0
    limits: SensorLimits = field(default_factory=SensorLimits)
    mount: Mount = field(default_factory=Mount)
    cmd_timeout_s: float = 0.5
    hold_rate_hz: float = 10.0
    v_max: float = 0.22  #: m/s, TurtleBot3 Burger
    w_max: float = 2.84  #: rad/s
    #: m/s^2: the deceleration the drive achieves (the agent's a_max): a command's stop_by is
    #: enforced by sending zero |v| / a_max before it
    a_max: float = 2.5
    #: how the driver stamps a scan (deploy/lab/ros2_msgs.py), so that the agent de-skews
    #: every beam with the pose at its own time: "ld08" for the TurtleBot3's LDS-02 driver
    #: (it stamps on publish, just after the newest beam, and lists the beams against the
    #: sensor's clockwise spin: a negative time_increment), "rep" for drivers that stamp the
    #: first beam as sensor_msgs/LaserScan says, "instant" to pass scans on as taken at the
    #: stamp (time_increment 0, no de-skew)
    scan_timing: ScanTiming = "ld08"

    def __post_init__(self) -> None:
        validate_id(self.robot_id)
        if not (0 < self.v_max < 100 and 0 < self.w_max < 1000 and 0 < self.a_max < 1000):
            raise Ros2BridgeError("--v-max, --w-max and --a-max must be > 0")
        if self.key_format not in ("bridge", "rmw_zenoh"):
            raise Ros2BridgeError(f"--keys {self.key_format!r}: bridge or rmw_zenoh")
        parts = [p for p in self.ros_namespace.split("/") if p]
        for part in parts:
            if not part.replace("_", "").isalnum():
                raise Ros2BridgeError(f"--ros-namespace {self.ros_namespace!r}: invalid name")
        if self.scan_timing not in SCAN_TIMINGS:
            raise Ros2BridgeError(f"--scan-timing {self.scan_timing!r}: one of {SCAN_TIMINGS}")
        if not (self.cmd_timeout_s > 0 and self.hold_rate_hz > 0 and 0 <= self.domain < 233):
            raise Ros2BridgeError("--cmd-timeout and --hold-rate must be > 0, --domain 0-232")


def ros_keys(settings: BridgeSettings) -> tuple[str, str]:
    """The zenoh keys of the robot's ``scan`` and ``cmd_vel`` ROS topics."""
    ns = "/".join(p for p in settings.ros_namespace.split("/") if p)
    scan_topic = f"{ns}/scan" if ns else "scan"
    cmd_topic = f"{ns}/cmd_vel" if ns else "cmd_vel"
    if settings.key_format == "bridge":
        return scan_topic, cmd_topic
    cmd_type = TWIST_STAMPED_TYPE if settings.stamped else TWIST_TYPE
    return (rmw_zenoh_key(settings.domain, scan_topic, SCAN_TYPE, settings.distro),
            rmw_zenoh_key(settings.domain, cmd_topic, cmd_type, settings.distro))


class CommandGate:
    """Decides what goes to the motors (pure: times are passed in, monotonic s).

    ``update`` takes e-stops and commands; ``due(now, clock_stamp)`` returns ``(v, omega,
    stamp)`` to send now or None. A fresh command is forwarded once; while stopped (e-stop
    engaged, no command yet, the last one older than the timeout, or its certificate
    ending) a zero goes out at once and then every ``1 / hold_rate`` s.

    A command's ``stop_by`` is on the scans' clock, which on the robot is the clock
    ``clock_stamp`` is read from (the LiDAR driver's stamps are the Pi's system time): from
    ``stop_by - |v| / a_max - lead_s`` on, the robot is sent zero, so a drive braking at
    ``a_max`` stands by ``stop_by`` however late the command came, or if no other follows
    (``lead_s``: the bridge loop's tick, the longest it takes to notice).
    """

    def __init__(self, cmd_timeout_s: float, hold_rate_hz: float, v_max: float = 0.22,
                 w_max: float = 2.84, a_max: float = 2.5, lead_s: float = 0.0) -> None:
        self._v_max, self._w_max = v_max, w_max
        self._a_max, self._lead = a_max, lead_s
        self._timeout = cmd_timeout_s
        self._hold = 1.0 / hold_rate_hz
        self._engaged: dict[str, bool] = {}
        self._cmd: Twist2D | None = None
        self._cmd_at = float("-inf")
        self._pending = False
        self._last_zero = float("-inf")

    @property
    def estopped(self) -> bool:
        return any(self._engaged.values())

    def estop(self, key: str, msg: EStop) -> None:
        was = self.estopped
        self._engaged[key] = msg.engaged
        if self.estopped and not was:
            self._last_zero = float("-inf")  # stop now, not at the next hold tick

    def command(self, msg: Twist2D, now: float) -> bool:
        """Take a command, clipped to the robot's limits; one beyond ten times them is a
        corrupt or hostile message, not a fast robot: dropped (False), the robot stops at
        the command timeout."""
        if abs(msg.v) > ABSURD * self._v_max or abs(msg.omega) > ABSURD * self._w_max:
            return False
        v = min(max(msg.v, -self._v_max), self._v_max)
        omega = min(max(msg.omega, -self._w_max), self._w_max)
        self._cmd = Twist2D(stamp=msg.stamp, v=v, omega=omega, answers_stamp=msg.answers_stamp,
                            plan_stamp=msg.plan_stamp, stop_by=msg.stop_by)
        self._cmd_at, self._pending = now, True
        return True

    def due(self, now: float, clock_stamp: float) -> tuple[float, float, float] | None:
        fresh = (self._cmd is not None and now - self._cmd_at <= self._timeout
                 and not self._certificate_ends(self._cmd, clock_stamp))
        if fresh and not self.estopped:
            if self._pending and self._cmd is not None:
                self._pending = False
                self._last_zero = float("-inf")
                return self._cmd.v, self._cmd.omega, self._cmd.stamp
            return None
        self._pending = False
        if now - self._last_zero >= self._hold - 1e-9:
            self._last_zero = now
            return 0.0, 0.0, clock_stamp
        return None

    def _certificate_ends(self, cmd: Twist2D, clock_stamp: float) -> bool:
        """True once the robot must brake to stand by the command's ``stop_by``."""
        if cmd.stop_by is None:
            return False
        return clock_stamp >= cmd.stop_by - abs(cmd.v) / self._a_max - self._lead


class _NewestBytes:
    """The newest raw payload of one key, handed from a zenoh callback to the loop."""

    def __init__(self, wake: Callable[[], None]) -> None:
        self._lock = threading.Lock()
        self._payload: bytes | None = None
        self._wake = wake

    def __call__(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        with self._lock:
            self._payload = sample.payload.to_bytes()
        self._wake()

    def take(self) -> bytes | None:
        with self._lock:
            payload, self._payload = self._payload, None
        return payload


def _attachment(seq: int, stamp: float, gid: bytes) -> bytes:
    """rmw_zenoh's per-sample attachment: i64 sequence, i64 source time (ns), 16-byte gid."""
    return (seq.to_bytes(8, "little", signed=True)
            + int(stamp * 1e9).to_bytes(8, "little", signed=True) + gid)


def main(config: zenoh.Config, ros_config: zenoh.Config | None, keys: KeySpace,
         settings: BridgeSettings, stop: threading.Event,
         wall_clock: Callable[[], float] = time.time) -> int:
    decode = make_scan_decoder(settings.distro, settings.limits, settings.mount,
                               timing=settings.scan_timing)
    encode = make_cmd_encoder(settings.distro, settings.stamped)
    scan_key, cmd_key = ros_keys(settings)
    rid = settings.robot_id
    with open_bus(config, keys) as bus:
        ros = zenoh.open(ros_config) if ros_config is not None else bus.session
        try:
            inbox = Inbox()
            bus.subscribe(inbox, keys.robot_cmd_vel(rid), Twist2D, "cmd_vel")
            bus.subscribe(inbox, keys.robot_estop(rid), EStop, "estop", latched=True)
            bus.subscribe(inbox, keys.estop(), EStop, "estop_all", latched=True)
            scan_pub = bus.publisher(keys.robot_scan(rid), LaserScan)
            bus.liveliness_token(keys.alive("ros2-bridge", rid))
            raw_scan = _NewestBytes(inbox.notify)
            ros_sub = ros.declare_subscriber(scan_key, raw_scan)
            ros_pub = ros.declare_publisher(cmd_key, express=True,
                                            congestion_control=zenoh.CongestionControl.BLOCK)
            _log.info("ros2-bridge %s up: %s -> %s, %s -> %s", rid, scan_key,
                      keys.robot_scan(rid), keys.robot_cmd_vel(rid), cmd_key)
            _loop(settings, inbox, raw_scan, decode, encode, scan_pub, ros_pub, stop,
                  wall_clock)
            ros_pub.put(encode(0.0, 0.0, wall_clock()))  # leave the robot stopped
            ros_sub.undeclare()
            ros_pub.undeclare()
        finally:
            if ros is not bus.session:
                ros.close()
    return 0


def _loop(settings: BridgeSettings, inbox: Inbox, raw_scan: _NewestBytes,
          decode: Callable[[bytes], LaserScan], encode: Callable[[float, float, float], bytes],
          scan_pub: TypedPublisher[LaserScan], ros_pub: zenoh.Publisher,
          stop: threading.Event, wall_clock: Callable[[], float]) -> None:
    tick = min(0.05, 0.5 / settings.hold_rate_hz)
    gate = CommandGate(settings.cmd_timeout_s, settings.hold_rate_hz, settings.v_max,
                       settings.w_max, settings.a_max, lead_s=tick)
    rejected: Counter[str] = Counter()
    warn = RateLimitedLog(_log)
    rmw = settings.key_format == "rmw_zenoh"
    gid = bytes(16)
    seq = 0
    while not stop.is_set():
        inbox.wait(tick)
        now = time.monotonic()
        for item in inbox.drain():
            if isinstance(item.msg, EStop):
                gate.estop(item.name, item.msg)
                _log.warning("e-stop %s on %s", "engaged" if item.msg.engaged else "released",
                             item.key)
            elif isinstance(item.msg, Twist2D) and not gate.command(item.msg, now):
                rejected["cmd_vel/absurd"] += 1
                warn.warning("cmd_vel/absurd", f"dropped a command beyond {ABSURD:g}x the "
                             f"limits ({sum(rejected.values())} rejects so far)")
        raw = raw_scan.take()
        if raw is not None:
            try:
                scan_pub.put(decode(raw))
            except Ros2DecodeError as err:
                rejected[err.reason] += 1
                warn.warning(err.reason, f"dropped a ROS scan ({sum(rejected.values())} so "
                                         f"far): {err}")
        out = gate.due(time.monotonic(), wall_clock())
        if out is not None:
            seq += 1
            payload = encode(*out)
            if rmw:
                ros_pub.put(payload, attachment=_attachment(seq, wall_clock(), gid))
            else:
                ros_pub.put(payload)


def _settings(args: argparse.Namespace) -> BridgeSettings:
    return BridgeSettings(
        robot_id=args.robot, ros_namespace=args.ros_namespace, key_format=args.keys,
        distro=args.distro, stamped=args.stamped, domain=args.domain,
        limits=SensorLimits(args.range_min, args.range_max), mount=Mount(*args.mount),
        cmd_timeout_s=args.cmd_timeout, hold_rate_hz=args.hold_rate, v_max=args.v_max,
        w_max=args.w_max, a_max=args.a_max, scan_timing=args.scan_timing)


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("ros2-bridge",
                                   help="bridge a TurtleBot3's ROS 2 scan/cmd_vel to the bus")
    parser.add_argument("--robot", required=True, help="robot id (keys NS/robot/ID/...)")
    parser.add_argument("--ros-namespace", default="",
                        help="ROS namespace of the robot's topics (default: none, /scan)")
    parser.add_argument("--keys", choices=["bridge", "rmw_zenoh"], default="bridge",
                        help="zenoh-bridge-ros2dds keys or rmw_zenoh keys (default bridge)")
    parser.add_argument("--distro", choices=["humble", "jazzy"], default="humble")
    parser.add_argument("--stamped", action="store_true",
                        help="send TwistStamped (Jazzy with enable_stamped_cmd_vel)")
    parser.add_argument("--domain", type=int, default=0, help="ROS_DOMAIN_ID (rmw_zenoh)")
    parser.add_argument("--scan-timing", choices=list(SCAN_TIMINGS), default="ld08",
                        help="ld08: the TurtleBot3 LDS-02 driver (stamp on publish = newest "
                        "beam, beams listed against the clockwise spin); rep: the driver "
                        "stamps the first beam as sensor_msgs/LaserScan says; instant: every "
                        "beam at the stamp, no de-skew (default ld08)")
    parser.add_argument("--range-min", type=float, default=0.16, help="sensor range min (m)")
    parser.add_argument("--range-max", type=float, default=8.0, help="sensor range max (m)")
    parser.add_argument("--mount", nargs=3, type=float, default=[-0.032, 0.0, 0.0],
                        metavar=("X", "Y", "YAW"),
                        help="LiDAR pose in the base frame (m, m, rad; TB3 Burger default)")
    parser.add_argument("--v-max", type=float, default=0.22,
                        help="speed limit sent to the motors (m/s; TB3 Burger default)")
    parser.add_argument("--w-max", type=float, default=2.84,
                        help="turn-rate limit sent to the motors (rad/s)")
    parser.add_argument("--a-max", type=float, default=2.5,
                        help="deceleration the drive achieves (m/s^2): a command's "
                        "certificate end (stop_by) is met by a zero sent |v|/a-max before it")
    parser.add_argument("--cmd-timeout", type=float, default=0.5,
                        help="stop the robot when the last command is older (s)")
    parser.add_argument("--hold-rate", type=float, default=10.0,
                        help="rate of the zero commands while stopped (Hz)")
    parser.add_argument("--ros-connect", metavar="ENDPOINT", default=None,
                        help="separate zenoh session for the ROS keys (e.g. the Pi's local "
                             "tcp/127.0.0.1:7447); default: the same session")
    parser.add_argument("--log-level", default="INFO")
    add_connect_args(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(message)s")
    ros_config = None
    try:
        settings = _settings(args)
        if args.ros_connect:
            ros_config = zenoh.Config()
            ros_config.insert_json5("mode", '"client"')
            try:
                ros_config.insert_json5("connect/endpoints", json.dumps([args.ros_connect]))
            except zenoh.ZError:
                raise Ros2BridgeError(f"--ros-connect {args.ros_connect!r}: expected an "
                                      "endpoint like tcp/127.0.0.1:7447") from None
            ros_config.insert_json5("scouting/multicast/enabled", "false")
    except (Ros2BridgeError, ValueError) as err:
        raise UsageError(str(err)) from err
    options = options_from_args(args)
    stop = threading.Event()
    stop_on_signals(stop)
    return main(zenoh_config(options), ros_config, KeySpace(options.namespace), settings, stop)
