"""ROS 2 messages of the TurtleBot3 stack to and from ours (pure: bytes and arrays in and out).

CDR is encoded and decoded with ``rosbags`` (a maintained implementation), never by hand.
What the LDS-02 (ld08) driver sends is sanitised before it reaches an agent:

* ``range_min = 0`` / ``range_max = 100`` are replaced by the sensor's real limits; a
  reading ``<= 0`` is "no data" (NaN), one below ``range_min`` too close (``-inf``), one
  beyond ``range_max`` no return (``+inf``), per REP-117.
* A clockwise scan (negative increment) is reversed; the driver already publishes
  counter-clockwise, so this only protects against other drivers.
* The LiDAR sits off the base centre (TurtleBot3 Burger: 32 mm behind it): beams are
  moved into the base frame, whose origin is the robot centre the agent assumes.
* Stamps: ``sensor_msgs/LaserScan``'s header stamp is the acquisition time of the FIRST beam,
  beam i at ``stamp + i * time_increment``; ours is the time of the NEWEST beam (the instant
  the sweep completes, :mod:`agent.deskew`), with a signed time_increment: ``>= 0``, beam b
  at ``stamp - (B - 1 - b) * time_increment``; ``< 0``, at ``stamp - b * |time_increment|``.
  The two increments are the same number (beam b is ``b * time_increment`` after beam 0 in
  both); only the stamp moves, by ``(B - 1) * time_increment`` when that is positive
  (:func:`ros_to_insetnav_stamp`, and back :func:`insetnav_to_ros_stamp`). A clockwise scan
  turned round keeps every beam's time: its increment changes sign.
* ``timing`` (:data:`ScanTiming`) says how a driver fills the header stamp and
  time_increment: "rep" as ``sensor_msgs/LaserScan`` documents them; "ld08" as the
  TurtleBot3's LDS-02 driver (ROBOTIS-GIT/ld08_driver) really does: it stamps on publish,
  just after the newest beam, and lists its beams counter-clockwise from 0 while the sensor
  turns clockwise, so the beam times run against the list, newest first from the seam of
  the turn (:data:`LD08_SEAM_RAD`); its time_increment is the magnitude (positive). The
  decoder starts the beam list at that seam and reads the increment as negative.
  "instant" keeps the header stamp and sets time_increment 0 (no de-skew).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Final, Literal, get_args

import numpy as np
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore

from deploy.errors import Ros2BridgeError, Ros2DecodeError
from schemas.angles import wrap_angle
from schemas.messages import MAX_BEAMS, LaserScan

__all__ = ["LD08_SEAM_RAD", "SCAN_TIMINGS", "SCAN_TYPE", "TWIST_STAMPED_TYPE", "TWIST_TYPE",
           "Distro", "Mount", "ScanTiming", "SensorLimits", "insetnav_to_ros_stamp",
           "make_cmd_encoder", "make_scan_decoder", "rmw_zenoh_key", "ros_to_insetnav_stamp",
           "sanitise_ranges", "to_base_frame", "typestore"]

Distro = Literal["humble", "jazzy"]
#: how a driver's header stamp and time_increment are read: "rep" as sensor_msgs/LaserScan
#: documents them (the stamp is the first beam's time), "ld08" as the LDS-02 driver fills
#: them (the stamp is the newest beam's, the beams listed against the spin), "instant" as
#: one instant (the stamp)
ScanTiming = Literal["rep", "ld08", "instant"]
SCAN_TIMINGS: Final = get_args(ScanTiming)
#: rad: where, counter-clockwise in its own frame, the LDS-02 driver's turn begins and ends.
#: The driver cuts a turn where the sensor's raw (clockwise) angle wraps at 0 and turns every
#: point to a counter-clockwise angle of 360 deg - raw + atan((0.11923 d - 20.14) / (d + 5.9))
#: (d mm, its optical offset); for any range beyond 1.5 m that shift is 6.2-6.8 deg, its limit
#: atan(0.11923). Starting the list there leaves only nearer returns just below the seam
#: (1.2 deg wide at 1 m, 3.9 deg at 0.3 m) with a beam time one turn off: those are dropped.
LD08_SEAM_RAD: Final = math.atan(0.11923)

SCAN_TYPE: Final = "sensor_msgs/msg/LaserScan"
TWIST_TYPE: Final = "geometry_msgs/msg/Twist"
TWIST_STAMPED_TYPE: Final = "geometry_msgs/msg/TwistStamped"
_STORES: Final = {"humble": Stores.ROS2_HUMBLE, "jazzy": Stores.ROS2_JAZZY}
_TWO_PI: Final = 2.0 * math.pi


def typestore(distro: Distro) -> Any:
    """The rosbags type store of a ROS 2 distribution."""
    if distro not in _STORES:
        raise Ros2BridgeError(f"unknown ROS 2 distro {distro!r}; one of {sorted(_STORES)}")
    return get_typestore(_STORES[distro])


@dataclass(frozen=True)
class SensorLimits:
    """The LiDAR's real measuring range (m); LDS-02: 0.16 to 8 m."""

    range_min: float = 0.16
    range_max: float = 8.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.range_min) and math.isfinite(self.range_max)
                and 0.0 <= self.range_min < self.range_max):
            raise Ros2BridgeError(f"sensor limits need 0 <= range_min < range_max, got "
                                  f"{self.range_min}, {self.range_max}")


@dataclass(frozen=True)
class Mount:
    """Pose of the LiDAR frame in the base frame: x, y (m), yaw (rad).

    TurtleBot3 Burger (URDF base_link -> base_scan): x = -0.032, y = 0, yaw = 0.
    """

    x: float = -0.032
    y: float = 0.0
    yaw: float = 0.0

    def __post_init__(self) -> None:
        if not all(math.isfinite(v) for v in (self.x, self.y, self.yaw)):
            raise Ros2BridgeError("the LiDAR mounting offset must be finite")
        if math.hypot(self.x, self.y) > 1.0:
            raise Ros2BridgeError("a LiDAR more than 1 m from the base centre is not a TurtleBot")


def ros_to_insetnav_stamp(ros_stamp: float, beams: int, time_increment: float) -> float:
    """Our stamp (s, the newest beam's time) of a ROS scan stamped at its first beam, beam i
    at ``ros_stamp + i * time_increment`` (s, either sign): ``ros_stamp + (beams - 1) *
    time_increment`` when that is later (the last beam is the newest), else ``ros_stamp``."""
    return ros_stamp + (beams - 1) * max(time_increment, 0.0)


def insetnav_to_ros_stamp(stamp: float, beams: int, time_increment: float) -> float:
    """The ROS header stamp (s, the first beam's time) of our scan stamped at its newest beam:
    ``stamp - (beams - 1) * max(time_increment, 0)``; the inverse of
    :func:`ros_to_insetnav_stamp` (the time_increment is the same in both)."""
    return stamp - (beams - 1) * max(time_increment, 0.0)


def _insetnav_timing(ros_stamp: float, beams: int, time_increment: float,
                     reversed_: bool) -> tuple[float, float]:
    """(stamp, signed time_increment) in our convention of a ROS scan whose beam i was
    measured at ``ros_stamp + i * time_increment``, its beams reversed into our order when
    ``reversed_``: our beam b is the message's beam B - 1 - b, so the first of ours was
    measured at the message's last time and each next one ``time_increment`` earlier."""
    if reversed_:
        ros_stamp += (beams - 1) * time_increment
        time_increment = 0.0 - time_increment  # not -x: an instant scan stays +0.0
    return ros_to_insetnav_stamp(ros_stamp, beams, time_increment), time_increment


def _ld08_shift_rad(d_mm: np.ndarray) -> np.ndarray:
    """The driver's per-point angle correction (rad) for its optical offset, d in mm; it
    tends to :data:`LD08_SEAM_RAD` with the range."""
    return np.arctan((0.11923 * d_mm - 20.14) / (d_mm + 5.9))


def _ld08_seam_start(ranges: np.ndarray, angle_min: float,
                     angle_increment: float) -> tuple[np.ndarray, float]:
    """A counter-clockwise LDS-02 turn (ranges (n,), angles rad) started at the driver's
    seam: the first beam at or past :data:`LD08_SEAM_RAD` (modulo one turn) comes first, the
    ones below it go to the end, their angles a turn on; those of them that were sampled
    last in the turn (near returns at or above their range's shift) are dropped (NaN).

    The driver's bins run from its smallest angle up to its largest and so usually stop one
    bin short of the turn: the turn is first completed with invalid (NaN) beams, so that the
    moved beams keep their angles to within half a bin (the driver quantises to a whole
    one). Less than a turn (more than two bins missing) is left as it is."""
    n = ranges.shape[0]
    turn = round(_TWO_PI / angle_increment)
    if not n <= turn <= min(n + 2, MAX_BEAMS):
        return ranges, angle_min
    full = np.concatenate([ranges, np.full(turn - n, np.nan)])
    angles = np.mod(angle_min + angle_increment * np.arange(turn), _TWO_PI)
    past = np.mod(angles - LD08_SEAM_RAD, _TWO_PI)
    first = int(np.argmin(past))
    # Below the seam, a return nearer than ~3 m at or above its own shift was sampled last
    # in the turn (raw angle just under 360 deg) but would be timed as the oldest: one turn
    # (0.2 s) off, up to 0.57 rad of a w_max turn. It is dropped (NaN) instead: a missing
    # beam between neighbours 1 deg apart, rather than a point in the wrong place and none
    # in the right one. A bin holds a point up to one bin above its angle, hence the + inc.
    with np.errstate(invalid="ignore"):
        newest = ((angles < LD08_SEAM_RAD) & np.isfinite(full) & (full > 0.0)
                  & (angles + angle_increment > _ld08_shift_rad(1000.0 * full)))
    full = np.where(newest, np.nan, full)
    return np.roll(full, -first), angle_min + first * angle_increment


def sanitise_ranges(ranges: np.ndarray, limits: SensorLimits) -> np.ndarray:
    """(n,) m raw ranges -> float64 REP-117 ranges within the sensor's real limits."""
    r = np.array(ranges, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        no_data = np.isfinite(r) & (r <= 0.0)
        too_close = np.isfinite(r) & (r > 0.0) & (r < limits.range_min)
        beyond = r > limits.range_max
    r[no_data] = np.nan
    r[too_close] = -np.inf
    r[beyond] = np.inf
    return r


def to_base_frame(ranges: np.ndarray, angle_min: float, angle_increment: float,
                  mount: Mount) -> tuple[np.ndarray, float]:
    """Resample a scan taken at ``mount`` onto rays from the base origin.

    ``ranges`` (n,) m, REP-117 values, beam i at ``angle_min + i * angle_increment`` (rad,
    > 0 increment) in the LiDAR frame. Returns (ranges (n,) m, angle_min (rad)) of a scan
    with the same increment whose beam k points at ``angle_min + yaw + k * increment`` in
    the base frame. Measured points are joined beam to beam into a polyline and each base
    ray takes its crossing with that polyline (exact on flat walls, shorter than the truth
    across a corner). A base ray that falls between a hit and a no-return beam takes the
    hit; next to a too-close beam it is too close; next to an invalid beam it takes the
    nearer beam. With a zero offset the scan comes back unchanged.
    """
    r = np.asarray(ranges, dtype=np.float64)
    n = r.shape[0]
    if n < 2 or (mount.x == 0.0 and mount.y == 0.0):
        # a pure rotation turns the beam grid along with it; one beam cannot be resampled
        return r.copy(), float(angle_min + mount.yaw)
    beam = angle_min + mount.yaw + angle_increment * np.arange(n)
    finite = np.isfinite(r)
    r_hit = np.where(finite, r, 0.0)
    px = mount.x + r_hit * np.cos(beam)
    py = mount.y + r_hit * np.sin(beam)
    rho = np.where(finite, np.hypot(px, py), r)
    # beam directions stay put unless a hit is nearer than the offset
    beta = np.where(finite, beam + wrap_angle(np.arctan2(py, px) - beam), beam)
    theta = angle_min + mount.yaw + angle_increment * np.arange(n)
    full_turn = n * angle_increment >= _TWO_PI - 1e-6
    if full_turn:  # angles on one turn starting at the first output ray
        beta = theta[0] + np.mod(beta - theta[0], _TWO_PI)
    order = np.argsort(beta, kind="stable")
    beta, rho, px, py = beta[order], rho[order], px[order], py[order]
    if full_turn:  # close the polyline across the seam
        beta = np.concatenate([beta[-1:] - _TWO_PI, beta, beta[:1] + _TWO_PI])
        rho, px, py = (np.concatenate([v[-1:], v, v[:1]]) for v in (rho, px, py))
    j = np.searchsorted(beta, theta, side="right") - 1
    # a ray on the first or last beam to rounding is on the polyline (a mount yaw of a few
    # ulp puts the seam's padded beam an ulp past the first ray)
    last = beta.shape[0] - 1
    j = np.where((j < 0) & (beta[0] - theta <= 1e-12), 0, j)
    j = np.where((j == last) & (theta - beta[last] <= 1e-12), last - 1, j)
    inside = (j >= 0) & (j < last)
    j = np.clip(j, 0, beta.shape[0] - 2)
    k = j + 1
    span = beta[k] - beta[j]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(span > 0.0, (theta - beta[j]) / span, 0.0)
        ux, uy = np.cos(theta), np.sin(theta)
        dx, dy = px[k] - px[j], py[k] - py[j]
        denom = ux * dy - uy * dx
        s = (px[j] * dy - py[j] * dx) / denom
    both = np.isfinite(rho[j]) & np.isfinite(rho[k])
    crossing_ok = both & np.isfinite(s) & (s > 0.0)
    out = np.where(t < 0.5, rho[j], rho[k])
    out = np.where(both, np.fmin(rho[j], rho[k]), out)          # parallel ray: be safe
    out = np.where(crossing_ok, s, out)
    hit_vs_open = (np.isfinite(rho[j]) & np.isposinf(rho[k])) | (
        np.isposinf(rho[j]) & np.isfinite(rho[k]))
    out = np.where(hit_vs_open, np.fmin(rho[j], rho[k]), out)
    out = np.where(np.isneginf(rho[j]) | np.isneginf(rho[k]), -np.inf, out)
    # a ray on a beam (to rounding) takes that beam
    out = np.where(np.abs(beta[k] - theta) <= 1e-12, rho[k], out)
    out = np.where(np.abs(theta - beta[j]) <= 1e-12, rho[j], out)
    out = np.where(inside, out, np.nan)
    return out, float(angle_min + mount.yaw)


def make_scan_decoder(distro: Distro, limits: SensorLimits, mount: Mount,
                      frame_id: str = "base_link",
                      timing: ScanTiming = "rep") -> Callable[[bytes], LaserScan]:
    """A function: CDR ``sensor_msgs/LaserScan`` bytes -> our LaserScan in the base frame.

    ``timing`` (module docstring): "rep" converts the stamp from the first beam's time to the
    newest's, the increment signed along our beam order; "ld08" keeps the header stamp as
    the newest beam's, starts a full turn at :data:`LD08_SEAM_RAD` and sets time_increment
    ``-scan_time * angle_increment / 2 pi`` (``-|time_increment|`` without a scan_time);
    "instant" keeps the header stamp and sets time_increment 0.
    Raises :class:`Ros2DecodeError` with a reason (``cdr``, ``no_stamp``, ``empty``,
    ``too_many_beams``, ``bad_angles``) for what cannot be used.
    """
    if timing not in SCAN_TIMINGS:
        raise Ros2BridgeError(f"scan timing must be one of {SCAN_TIMINGS}, got {timing!r}")
    store = typestore(distro)

    def decode(raw: bytes) -> LaserScan:
        try:
            msg = store.deserialize_cdr(raw, SCAN_TYPE)
        except SerdeError as err:
            raise Ros2DecodeError("cdr", str(err)) from None
        stamp = msg.header.stamp.sec + 1e-9 * msg.header.stamp.nanosec
        if msg.header.stamp.sec < 0 or stamp == 0.0:
            raise Ros2DecodeError("no_stamp", "scan without a time stamp")
        ranges = np.asarray(msg.ranges, dtype=np.float64)
        n = ranges.shape[0]
        if n == 0:
            raise Ros2DecodeError("empty", "scan without ranges")
        if n > MAX_BEAMS:
            raise Ros2DecodeError("too_many_beams", f"{n} beams > {MAX_BEAMS}")
        a0, inc = float(msg.angle_min), float(msg.angle_increment)
        if not (math.isfinite(a0) and math.isfinite(inc) and inc != 0.0
                and (n - 1) * abs(inc) <= _TWO_PI + abs(inc)):
            raise Ros2DecodeError("bad_angles", f"angle_min {a0}, increment {inc}, {n} beams")
        clockwise = inc < 0.0
        if clockwise:  # the same beams counter-clockwise
            ranges, a0, inc = ranges[::-1], a0 + (n - 1) * inc, -inc
        scan_time = max(float(msg.scan_time), 0.0) if math.isfinite(msg.scan_time) else 0.0
        increment = float(msg.time_increment)
        if not math.isfinite(increment) or increment == 0.0:
            increment = 0.0  # +0.0 (a -0.0 too): every beam at the stamp
        if timing == "rep":
            stamp, increment = _insetnav_timing(stamp, n, increment, clockwise)
        elif timing == "ld08":  # the sensor turns clockwise whichever way the list runs
            ranges, a0 = _ld08_seam_start(ranges, a0, inc)
            n = ranges.shape[0]
            # one bin's share of the period (the driver's own field divides the period by
            # the bins it filled, one short of the turn: 0.2% long, a bin over the turn)
            magnitude = scan_time * inc / _TWO_PI if scan_time > 0.0 else abs(increment)
            increment = -magnitude if magnitude > 0.0 else 0.0
        else:
            increment = 0.0
        base, a_base = to_base_frame(sanitise_ranges(ranges, limits), a0, inc, mount)
        a_base = wrap_angle(a_base)
        return LaserScan(
            stamp=stamp, frame_id=frame_id, angle_min=a_base,
            angle_max=a_base + (n - 1) * inc, angle_increment=inc, time_increment=increment,
            scan_time=scan_time, range_min=limits.range_min, range_max=limits.range_max,
            ranges=base)

    return decode


def make_cmd_encoder(distro: Distro, stamped: bool, frame_id: str = "base_link"
                     ) -> Callable[[float, float, float], bytes]:
    """A function ``(v m/s, omega rad/s, stamp s) -> CDR bytes`` of Twist or TwistStamped."""
    store = typestore(distro)
    types = store.types
    vector3, twist_t = types["geometry_msgs/msg/Vector3"], types[TWIST_TYPE]
    header_t, time_t = types["std_msgs/msg/Header"], types["builtin_interfaces/msg/Time"]
    stamped_t = types[TWIST_STAMPED_TYPE]

    def encode(v: float, omega: float, stamp: float) -> bytes:
        if not (math.isfinite(v) and math.isfinite(omega) and math.isfinite(stamp)):
            raise Ros2BridgeError(f"refusing a non-finite command v={v} omega={omega}")
        twist = twist_t(linear=vector3(x=float(v), y=0.0, z=0.0),
                        angular=vector3(x=0.0, y=0.0, z=float(omega)))
        if not stamped:
            return bytes(store.serialize_cdr(twist, TWIST_TYPE))
        sec = math.floor(stamp)
        nanosec = min(round((stamp - sec) * 1e9), 999_999_999)
        header = header_t(stamp=time_t(sec=int(sec), nanosec=int(nanosec)), frame_id=frame_id)
        return bytes(store.serialize_cdr(stamped_t(header=header, twist=twist),
                                         TWIST_STAMPED_TYPE))

    return encode


def rmw_zenoh_key(domain: int, topic: str, typename: str, distro: Distro) -> str:
    """rmw_zenoh's data key ``<domain>/<topic>/<pkg>::msg::dds_::<Type>_/<type hash>``.

    Jazzy carries the RIHS01 hash of the type; Humble's rmw_zenoh has none.
    """
    pkg, _, name = typename.split("/")
    type_hash = "TypeHashNotSupported" if distro == "humble" else typestore(
        distro).hash_rihs01(typename)
    return f"{domain}/{topic.strip('/')}/{pkg}::msg::dds_::{name}_/{type_hash}"
