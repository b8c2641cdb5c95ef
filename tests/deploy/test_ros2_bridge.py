"""The ROS 2 bridge: CDR both ways (checked with rosbags and by hand), scan sanitising and
the base-frame transform against ray casting, the command gate, and the process itself."""

from __future__ import annotations

import math
import struct
import time

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from rosbags.typesys import Stores, get_typestore

from deploy.errors import Ros2BridgeError, Ros2DecodeError
from deploy.lab.ros2_bridge import BridgeSettings, CommandGate, ros_keys
from deploy.lab.ros2_msgs import (
    Mount,
    SensorLimits,
    insetnav_to_ros_stamp,
    make_cmd_encoder,
    make_scan_decoder,
    ros_to_insetnav_stamp,
    sanitise_ranges,
    to_base_frame,
)
from schemas.messages import EStop, Twist2D
from tests.integration.conftest import children, router  # noqa: F401  # fixtures

STORES = {"humble": Stores.ROS2_HUMBLE, "jazzy": Stores.ROS2_JAZZY}


def ros_scan(distro: str, ranges, angle_min=0.0, inc=None, stamp=(1700000000, 250_000_000),
             range_min=0.0, range_max=100.0, time_increment=0.0005) -> bytes:
    """A LaserScan with the ld08 driver's range limits, serialised by rosbags."""
    ts = get_typestore(STORES[distro])
    T = ts.types
    ranges = np.asarray(ranges, dtype=np.float32)
    n = ranges.shape[0]
    inc = 2 * math.pi / n if inc is None else inc
    msg = T["sensor_msgs/msg/LaserScan"](
        header=T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=stamp[0], nanosec=stamp[1]),
            frame_id="base_scan"),
        angle_min=angle_min, angle_max=angle_min + inc * (n - 1), angle_increment=inc,
        time_increment=time_increment, scan_time=0.2, range_min=range_min, range_max=range_max,
        ranges=ranges, intensities=np.zeros(n, dtype=np.float32))
    return bytes(ts.serialize_cdr(msg, "sensor_msgs/msg/LaserScan"))


def rosbags_twist(distro: str, v: float, w: float, stamp: float | None) -> bytes:
    ts = get_typestore(STORES[distro])
    T = ts.types
    twist = T["geometry_msgs/msg/Twist"](linear=T["geometry_msgs/msg/Vector3"](x=v, y=0.0, z=0.0),
                                         angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=w))
    if stamp is None:
        return bytes(ts.serialize_cdr(twist, "geometry_msgs/msg/Twist"))
    sec = math.floor(stamp)
    ns = min(round((stamp - sec) * 1e9), 999_999_999)
    msg = T["geometry_msgs/msg/TwistStamped"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=ns),
                                        frame_id="base_link"), twist=twist)
    return bytes(ts.serialize_cdr(msg, "geometry_msgs/msg/TwistStamped"))


# -- commands: byte for byte -------------------------------------------------------------

speeds = st.floats(-1.0, 1.0, allow_nan=False)
stamps = st.floats(0.0, 2e9, allow_nan=False)


@settings(max_examples=100, deadline=None)
@given(v=speeds, w=speeds, stamp=stamps, distro=st.sampled_from(["humble", "jazzy"]))
def test_twist_bytes_equal_rosbags_and_the_cdr_layout(v, w, stamp, distro):
    out = make_cmd_encoder(distro, stamped=False)(v, w, stamp)
    assert out == rosbags_twist(distro, v, w, None)
    # CDR little endian: encapsulation 00 01 00 00, then six float64 (no padding)
    assert out == b"\x00\x01\x00\x00" + struct.pack("<6d", v, 0.0, 0.0, 0.0, 0.0, w)


@settings(max_examples=100, deadline=None)
@given(v=speeds, w=speeds, stamp=stamps, distro=st.sampled_from(["humble", "jazzy"]))
def test_twist_stamped_bytes_equal_rosbags_and_the_cdr_layout(v, w, stamp, distro):
    out = make_cmd_encoder(distro, stamped=True)(v, w, stamp)
    assert out == rosbags_twist(distro, v, w, stamp)
    sec, ns = struct.unpack_from("<iI", out, 4)
    assert abs(sec + ns * 1e-9 - stamp) < 1e-6
    frame = b"base_link\0"
    assert out[12:16] == struct.pack("<I", len(frame)) and out[16:26] == frame
    # header ends at byte 22 of the body; doubles align to 8 -> twist starts at body 24
    assert struct.unpack_from("<6d", out, 4 + 24) == (v, 0.0, 0.0, 0.0, 0.0, w)
    assert len(out) == 4 + 24 + 48


def test_non_finite_commands_are_refused():
    with pytest.raises(Ros2BridgeError):
        make_cmd_encoder("humble", stamped=False)(math.nan, 0.0, 0.0)


# -- scans --------------------------------------------------------------------------------

LIMITS = SensorLimits(0.16, 8.0)


def test_ld08_scan_is_sanitised_to_the_sensor_limits():
    ranges = np.full(360, 2.0, dtype=np.float32)
    ranges[[3, 4, 5, 6, 7]] = [np.nan, 0.0, 0.1, 9.5, np.inf]
    decode = make_scan_decoder("humble", LIMITS, Mount(0.0, 0.0, 0.0))
    scan = decode(ros_scan("humble", ranges))
    assert (scan.range_min, scan.range_max) == (0.16, 8.0)   # not the driver's 0 and 100
    # our stamp is the last beam's time: the ROS stamp (first beam) + 359 time increments
    ti = float(np.float32(0.0005))
    assert scan.stamp == pytest.approx(1700000000.25 + 359 * ti, abs=1e-6)
    assert scan.frame_id == "base_link" and scan.time_increment == ti
    r = scan.ranges
    assert np.isnan(r[3]) and np.isnan(r[4])                 # NaN and 0 (no data): invalid
    assert r[5] == -np.inf and r[6] == np.inf and r[7] == np.inf
    assert np.all(r[8:] == np.float32(2.0)) and np.all(r[:3] == np.float32(2.0))


def test_sanitise_keeps_values_inside_the_limits():
    raw = np.array([0.16, 8.0, 3.3, -1.0, -np.inf])
    out = sanitise_ranges(raw, LIMITS)
    assert out[:3].tolist() == [0.16, 8.0, 3.3] and np.isnan(out[3]) and out[4] == -np.inf


def test_clockwise_scan_is_reversed_into_counter_clockwise():
    n = 90
    ranges = np.linspace(1.0, 3.0, n, dtype=np.float32)
    inc = -2 * math.pi / n
    decode = make_scan_decoder("jazzy", LIMITS, Mount(0.0, 0.0, 0.0))
    scan = decode(ros_scan("jazzy", ranges, angle_min=1.0, inc=inc))
    assert scan.angle_increment == pytest.approx(-inc)
    # the beam at angle 1.0 (first clockwise) must still be at angle 1.0
    angles = scan.angles()
    i = int(np.argmin(np.abs(np.remainder(angles - 1.0 + math.pi, 2 * math.pi) - math.pi)))
    assert scan.ranges[i] == pytest.approx(1.0)
    assert scan.ranges[i - 1] == pytest.approx(ranges[1])


# -- stamps: ROS stamps the first beam, we stamp the last -----------------------------------


def _beam_times_ros(t0: float, n: int, ti: float) -> np.ndarray:
    """sensor_msgs/LaserScan: beam i (message order) at header stamp + i * time_increment."""
    return t0 + np.arange(n) * ti


def _beam_times_ours(stamp: float, n: int, ti: float) -> np.ndarray:
    """Our LaserScan, by its definition: beam b at stamp - (n - 1 - b) ti for ti >= 0, at
    stamp - b |ti| for ti < 0."""
    return np.array([stamp - ((n - 1 - b) * ti if ti >= 0.0 else b * -ti) for b in range(n)])


@settings(max_examples=200, deadline=None)
@given(sec=st.integers(1, 2_000_000_000), nanosec=st.integers(0, 999_999_999),
       n=st.integers(2, 720), clockwise=st.booleans(),
       ti=st.one_of(st.just(0.0), st.floats(-0.0009765625, 0.0009765625, width=32)))
def test_decoded_scan_gives_every_beam_its_ros_time(sec, nanosec, n, clockwise, ti):
    """Either sign of time_increment, either angle direction: beam for beam, our time of a
    beam is the ROS time of the message beam it came from (to float64 rounding of the
    stamp), and the stamp is the newest of them."""
    inc = (-1.0 if clockwise else 1.0) * 2 * math.pi / n
    ranges = np.linspace(1.0, 3.0, n, dtype=np.float32)
    scan = make_scan_decoder("humble", LIMITS, Mount(0.0, 0.0, 0.0))(
        ros_scan("humble", ranges, inc=inc, time_increment=ti, stamp=(sec, nanosec)))
    t0 = sec + 1e-9 * nanosec
    ros_times = _beam_times_ros(t0, n, ti)
    source = np.arange(n)[::-1] if clockwise else np.arange(n)  # our beam b <- message beam
    np.testing.assert_array_equal(scan.ranges, ranges[source])
    ours = _beam_times_ours(scan.stamp, n, scan.time_increment)
    tol = 4.0 * math.ulp(t0)
    for b in range(n):
        assert abs(ours[b] - ros_times[source[b]]) <= tol, (b, ours[b], ros_times[source[b]])
    assert abs(scan.stamp - ros_times.max()) <= tol
    assert abs(scan.time_increment) == abs(ti)  # never dropped to 0 (no de-skew)
    if ti == 0.0:
        assert math.copysign(1.0, scan.time_increment) == 1.0  # +0.0, today's bytes


def test_times_against_the_beam_order_come_out_negative():
    n = 90
    ranges = np.ones(n, dtype=np.float32)
    decode = make_scan_decoder("humble", LIMITS, Mount(0.0, 0.0, 0.0))
    against = decode(ros_scan("humble", ranges, time_increment=-0.0005, stamp=(100, 0)))
    assert against.stamp == 100.0 and against.time_increment == float(np.float32(-0.0005))
    turned = decode(ros_scan("humble", ranges, inc=-2 * math.pi / n, time_increment=0.0005,
                             stamp=(100, 0)))
    assert turned.time_increment == -float(np.float32(0.0005))
    assert turned.stamp == pytest.approx(100.0 + 89 * float(np.float32(0.0005)), abs=1e-12)


def test_instant_timing_keeps_the_header_stamp():
    scan = make_scan_decoder("jazzy", LIMITS, Mount(), timing="instant")(
        ros_scan("jazzy", np.ones(360, dtype=np.float32)))
    assert scan.stamp == pytest.approx(1700000000.25) and scan.time_increment == 0.0
    with pytest.raises(Ros2BridgeError):
        make_scan_decoder("jazzy", LIMITS, Mount(), timing="first")  # type: ignore[arg-type]
    with pytest.raises(Ros2BridgeError):
        BridgeSettings("tb3_1", scan_timing="first")  # type: ignore[arg-type]
    assert BridgeSettings("tb3_1").scan_timing == "ld08"  # the TurtleBot3's own driver


@settings(max_examples=300, deadline=None)
@given(stamp=st.floats(0.0, 2e9), beams=st.integers(1, 4096), ti=st.floats(-1e-3, 1e-3))
def test_ros_and_insetnav_stamps_round_trip(stamp: float, beams: int, ti: float):
    ours = ros_to_insetnav_stamp(stamp, beams, ti)
    assert ours == (stamp + (beams - 1) * ti if ti > 0.0 else stamp)  # the newest beam's
    back = insetnav_to_ros_stamp(ours, beams, ti)
    assert abs(back - stamp) <= 2 * math.ulp(max(ours, 1.0))
    assert abs(ros_to_insetnav_stamp(insetnav_to_ros_stamp(stamp, beams, ti), beams, ti)
               - stamp) <= 2 * math.ulp(max(stamp, 1.0))


# -- the LDS-02 driver's scans, as it builds them -----------------------------------------

LDS_RATE_HZ = 2300.0  # samples per second


def _lds_shift_deg(d_mm: float) -> float:
    """The driver's per-point angle correction for its optical offset (deg, d in mm)."""
    return math.degrees(math.atan((0.11923 * d_mm - 20.14) / (d_mm + 5.9)))


def ld08_turn(range_at, speed_dps: float = 1800.0, t_start: float = 1000.0):
    """One turn as the ld08 driver publishes it, built sample by sample: the sensor turns
    clockwise, sample k at ``t_start + k / 2300`` s with raw (clockwise) angle ``k speed /
    2300`` deg from 0 to 360; each becomes the counter-clockwise angle ``360 - raw + shift``
    (mod 360), the turn is sorted by angle and binned at ``speed / 2300`` deg from the smallest
    (the first sample of a bin kept); the header stamp is the newest sample's time.
    ``range_at(t, raw_deg)`` gives a sample's range (m; inf: no return, which the driver
    drops). Returns (CDR bytes, per-bin sample time (n,) s (NaN: an empty bin), bin angles
    (n,) rad)."""
    step = speed_dps / LDS_RATE_HZ
    samples = int(360.0 / step)
    points = []
    for k in range(samples):
        raw = k * step
        d = range_at(t_start + k / LDS_RATE_HZ, raw)
        if not math.isfinite(d):
            continue
        rh = 360.0 - raw + _lds_shift_deg(1000.0 * d)
        rh = rh - 360.0 if rh > 360.0 else rh + 360.0 if rh < 0.0 else rh
        points.append((rh, d, t_start + k / LDS_RATE_HZ))
    points.sort(key=lambda p: p[0])
    a_min, a_max = math.radians(points[0][0]), math.radians(points[-1][0])
    inc = math.radians(step)
    n = math.ceil((a_max - a_min) / inc)
    ranges = np.full(n, np.nan, dtype=np.float32)
    times = np.full(n, np.nan)
    for rh, d, t in points:
        i = int((math.radians(rh) - a_min) / inc)
        if 0 <= i < n and math.isnan(times[i]):
            ranges[i], times[i] = d, t
    newest = t_start + (samples - 1) / LDS_RATE_HZ  # the driver stamps just after it
    ts = get_typestore(STORES["humble"])
    T = ts.types
    msg = T["sensor_msgs/msg/LaserScan"](
        header=T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=int(newest),
                                                   nanosec=round((newest % 1.0) * 1e9)),
            frame_id="base_scan"),
        angle_min=a_min, angle_max=a_max, angle_increment=inc,
        time_increment=(360.0 / speed_dps) / ((a_max - a_min) / inc),
        scan_time=360.0 / speed_dps, range_min=0.0, range_max=100.0, ranges=ranges,
        intensities=np.zeros(n, dtype=np.float32))
    return bytes(ts.serialize_cdr(msg, "sensor_msgs/msg/LaserScan")), times, (
        a_min + inc * np.arange(n))


@pytest.mark.parametrize("range_m", [0.3, 0.5, 1.0, 3.0, 7.5])
def test_ld08_timing_gives_every_beam_of_a_driver_turn_its_sample_time(range_m: float):
    raw, times, bin_angles = ld08_turn(lambda t, raw_deg: range_m)
    scan = make_scan_decoder("humble", LIMITS, Mount(0.0, 0.0, 0.0), timing="ld08")(raw)
    n = scan.ranges.shape[0]  # the driver's bins, completed to one turn
    inc = scan.angle_increment
    assert n == round(2 * math.pi / inc) and scan.time_increment < 0.0
    assert times.shape[0] in (n - 1, n)
    times = np.concatenate([times, np.full(n - times.shape[0], np.nan)])
    bin_angles = bin_angles[0] + inc * np.arange(n)
    ours = _beam_times_ours(scan.stamp, n, scan.time_increment)
    # our beam b holds the driver's bin (b + first) mod n, at that bin's angle (mod 2 pi)
    first = int(np.argmin(np.abs(np.angle(np.exp(1j * (bin_angles - scan.angle_min))))))
    assert math.degrees(bin_angles[first]) >= 6.8 > math.degrees(bin_angles[first - 1])
    source = (np.arange(n) + first) % n
    gap = np.angle(np.exp(1j * (scan.angles() - bin_angles[source])))
    assert np.abs(gap).max() <= 0.5 * inc  # the few moved past the seam: < half a bin
    err = np.abs(ours - times[source])
    seen = np.isfinite(err)
    assert np.count_nonzero(seen) >= 0.75 * n  # the driver leaves some bins empty (NaN)
    # the driver's shift at this range puts its turn's seam this far below ours
    seam_gap = math.radians(6.8 - _lds_shift_deg(1000.0 * range_m))
    # beams in that gap were measured last in the turn, not first: they would be one turn
    # off, so they are dropped (NaN), and only there (none from 3 m on: the shift is within
    # a bin of its limit)
    kept = np.isfinite(scan.ranges)
    assert not (seen & kept & (err > 0.1)).any()
    dropped = ~kept & seen
    assert np.count_nonzero(dropped) <= math.ceil(seam_gap / inc) + 1
    assert np.all(np.mod(scan.angles()[dropped], 2 * math.pi) < math.radians(6.8))
    # every other beam within a sample (0.43 ms) plus the gap's time of when it was measured
    # (2.2 ms at 0.3 m); read as one instant (timing "instant") they are up to 0.2 s off
    tolerance = (seam_gap / inc + 1.01) / LDS_RATE_HZ
    assert err[seen & kept].max() <= tolerance
    instant = make_scan_decoder("humble", LIMITS, Mount(0.0, 0.0, 0.0), timing="instant")(raw)
    assert np.nanmax(np.abs(instant.stamp - times)) >= 0.19


def test_ld08_timing_de_skews_a_wall_the_driver_saw_while_turning():
    """A robot spinning at w_max 1 m from the wall x = 1 (its centre on the LiDAR): the
    driver-built turn, each sample ranged from the pose at its own time. Oracle: the same
    beams de-skewed with their samples' true times. Decoded with ld08 timing and de-skewed,
    every point is within 1 cm of the oracle's (but for the beam or two the seam mistimes);
    decoded as one instant (timing "instant") points are off by decimetres. (The driver's
    bins floor a point's angle by up to one bin, 0.78 deg: that is in both.)"""
    w, t_start = 2.84, 1000.0

    def yaw_at(t: float) -> float:
        return w * (t - t_start)

    def range_at(t: float, raw_deg: float) -> float:
        # the driver turns each sample to 360 - raw + shift(d): the range along that angle
        d = 1.0
        for _ in range(20):  # the range fixes the shift, the shift the beam's direction
            direction = math.radians(360.0 - raw_deg + _lds_shift_deg(1000.0 * d)) + yaw_at(t)
            c = math.cos(direction)
            if c <= 0.2:
                return math.inf
            d = 1.0 / c
        return d if d <= 8.0 else math.inf

    raw, times, bin_angles = ld08_turn(range_at, t_start=t_start)
    from agent.deskew import beam_time_offsets, deskew_scan

    def points(scan, offsets: np.ndarray) -> np.ndarray:
        poses = np.column_stack([np.zeros((offsets.shape[0], 2)),
                                 [yaw_at(scan.stamp - o) for o in offsets]])
        stamp_pose = np.array([0.0, 0.0, yaw_at(scan.stamp)])
        out = deskew_scan(scan.ranges.astype(np.float64), scan.angles(), offsets, poses,
                          stamp_pose)
        return out.ranges[:, None] * np.column_stack([np.cos(out.angles), np.sin(out.angles)])

    scan = make_scan_decoder("humble", LIMITS, Mount(0.0, 0.0, 0.0), timing="ld08")(raw)
    n = scan.ranges.shape[0]
    times = np.concatenate([times, np.full(n - times.shape[0], np.nan)])
    bin_angles = bin_angles[0] + scan.angle_increment * np.arange(n)
    first = int(np.argmin(np.abs(np.angle(np.exp(1j * (bin_angles - scan.angle_min))))))
    true_age = scan.stamp - times[(np.arange(n) + first) % n]
    hit = np.isfinite(true_age) & np.isfinite(scan.ranges)
    assert np.count_nonzero(hit) > 100
    oracle = points(scan, np.where(hit, np.maximum(true_age, 0.0), 0.0))[hit]  # stamp: 1 ns
    heading = yaw_at(scan.stamp)
    world_x = oracle[:, 0] * math.cos(heading) - oracle[:, 1] * math.sin(heading)
    assert np.abs(world_x - 1.0).max() <= 0.05  # the oracle sees the wall (bins and all)
    deskewed = points(scan, beam_time_offsets(n, scan.time_increment))[hit]
    assert np.hypot(*(deskewed - oracle).T).max() <= 0.01  # the seam's late beams dropped
    # timing "instant": every beam at the header stamp, so nothing is de-skewed
    as_instant = points(scan, np.zeros(n))[hit]
    assert np.hypot(*(as_instant - oracle).T).max() > 0.1


@pytest.mark.parametrize(("raw", "reason"), [
    (b"", "cdr"),
    (b"\x00\x01\x00\x00" + b"\xff" * 20, "cdr"),
    (ros_scan("humble", np.ones(10), stamp=(0, 0)), "no_stamp"),
    (ros_scan("humble", np.ones(0), inc=0.1), "empty"),
    (ros_scan("humble", np.ones(10), inc=0.0), "bad_angles"),
    (ros_scan("humble", np.ones(10), inc=math.nan), "bad_angles"),
    (ros_scan("humble", np.ones(10), inc=1.0), "bad_angles"),        # 9 rad span
])
def test_unusable_scans_are_refused_with_a_reason(raw, reason):
    with pytest.raises(Ros2DecodeError) as err:
        make_scan_decoder("humble", LIMITS, Mount())(raw)
    assert err.value.reason == reason


def _room_cast(ox: float, oy: float, angles: np.ndarray, half: tuple[float, float],
               circles: tuple[tuple[float, float, float], ...] = ()) -> np.ndarray:
    """Distance from (ox, oy) along each angle to a box [-hx,hx]x[-hy,hy] or a circle."""
    c, s = np.cos(angles), np.sin(angles)
    hx, hy = half
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        tx = np.where(c > 0, (hx - ox) / c, np.where(c < 0, (-hx - ox) / c, np.inf))
        ty = np.where(s > 0, (hy - oy) / s, np.where(s < 0, (-hy - oy) / s, np.inf))
    out = np.minimum(tx, ty)
    for cx, cy, r in circles:
        bx, by = ox - cx, oy - cy
        b = bx * c + by * s
        disc = b * b - (bx * bx + by * by - r * r)
        with np.errstate(invalid="ignore"):
            t = -b - np.sqrt(disc)
        out = np.where((disc >= 0) & (t > 0), np.minimum(out, t), out)
    return out


@settings(max_examples=60, deadline=None)
@given(mx=st.floats(-0.08, 0.08), my=st.floats(-0.08, 0.08), myaw=st.floats(-math.pi, math.pi),
       bx=st.floats(-1.0, 1.0), by=st.floats(-1.0, 1.0), heading=st.floats(-math.pi, math.pi),
       n=st.sampled_from([360, 378, 385]))
# a clean CI's draw: a mount yaw of one ulp put the seam's padded beam past the first ray
@example(mx=0.0, my=-2.220446049250313e-16, myaw=-2.220446049250313e-16, bx=0.0, by=1.0,
         heading=1.0, n=360)
def test_base_frame_scan_matches_ray_casting_from_the_base_in_a_room(mx, my, myaw, bx, by,
                                                                      heading, n):
    half = (2.0, 1.5)
    inc = 2 * math.pi / n
    mount = Mount(mx, my, myaw)
    # the LiDAR's world position and beam directions for a base at (bx, by, heading)
    lx = bx + math.cos(heading) * mx - math.sin(heading) * my
    ly = by + math.sin(heading) * mx + math.cos(heading) * my
    lidar = _room_cast(lx, ly, heading + myaw + inc * np.arange(n), half)
    out, a0 = to_base_frame(lidar, 0.0, inc, mount)
    truth = _room_cast(bx, by, heading + a0 + inc * np.arange(n), half)
    err = out - truth
    assert np.all(np.isfinite(out))
    assert err.max() <= 1e-7           # never farther than the wall (to rounding): safe
    # shorter only where the polyline cuts a corner of the room
    short = err < -1e-6
    hx = bx + truth[short] * np.cos(heading + a0 + inc * np.flatnonzero(short))
    hy = by + truth[short] * np.sin(heading + a0 + inc * np.flatnonzero(short))
    to_corner = np.hypot(np.abs(hx) - half[0], np.abs(hy) - half[1])
    assert np.all(to_corner < 0.3), to_corner.max()
    assert np.count_nonzero(short) <= 4 * 4


def test_base_frame_scan_of_a_cluttered_room_is_close_to_ray_casting():
    n, inc = 360, 2 * math.pi / 360
    mount = Mount(-0.032, 0.0, 0.0)
    circles = ((0.8, 0.3, 0.2), (-0.5, -0.9, 0.12), (0.1, 1.0, 0.3))
    lidar = _room_cast(mount.x, mount.y, inc * np.arange(n), (2.0, 1.5), circles)
    out, a0 = to_base_frame(lidar, 0.0, inc, mount)
    truth = _room_cast(0.0, 0.0, a0 + inc * np.arange(n), (2.0, 1.5), circles)
    err = np.abs(out - truth)
    assert np.quantile(err, 0.95) < 0.005
    naive = np.abs(lidar - truth)        # what an agent would see without the transform
    assert np.median(naive) > 10 * np.median(err)


def test_a_zero_offset_leaves_the_scan_as_it_is():
    r = np.array([1.0, np.nan, np.inf, -np.inf, 2.0])
    out, a0 = to_base_frame(r, 0.3, 0.1, Mount(0.0, 0.0, 0.2))
    assert np.array_equal(out, r, equal_nan=True) and a0 == pytest.approx(0.5)


def test_special_beams_after_the_transform():
    n, inc = 360, 2 * math.pi / 360
    r = np.full(n, 3.0)
    r[100:110] = np.inf
    r[200] = -np.inf
    r[300:305] = np.nan
    out, _ = to_base_frame(r, 0.0, inc, Mount(-0.032, 0.0, 0.0))
    assert np.isposinf(out[102:108]).all()
    assert np.isneginf(out[199:202]).any()
    assert np.isnan(out[301:304]).all()
    assert np.isfinite(out[:95]).all()


# -- the command gate ---------------------------------------------------------------------


def cmd(v: float, stamp: float = 5.0) -> Twist2D:
    return Twist2D(stamp=stamp, v=v, omega=0.1)


def test_gate_forwards_fresh_commands_once_and_zeros_when_stale():
    gate = CommandGate(cmd_timeout_s=0.5, hold_rate_hz=10.0)
    assert gate.due(0.0, 100.0) == (0.0, 0.0, 100.0)      # nothing yet: stopped
    assert gate.due(0.05, 100.05) is None                 # held zero repeats at 10 Hz
    assert gate.due(0.1, 100.1) == (0.0, 0.0, 100.1)
    gate.command(cmd(0.2), now=0.12)
    assert gate.due(0.12, 100.12) == (0.2, 0.1, 5.0)      # forwarded with its own stamp
    assert gate.due(0.2, 100.2) is None                   # once
    assert gate.due(0.6, 100.6) is None                   # still fresh (0.48 s old)
    assert gate.due(0.63, 100.63) == (0.0, 0.0, 100.63)   # stale: zero at once


def test_gate_stops_the_robot_by_the_commands_certificate_end():
    """stop_by on the scans' clock (clock_stamp): zero from stop_by - |v|/a_max - lead on,
    although the command is still fresh by the timeout; a command without stop_by (the
    same, otherwise) drives on; a newer plan's command moves the robot again."""
    gate = CommandGate(cmd_timeout_s=0.5, hold_rate_hz=10.0, a_max=2.5, lead_s=0.05)
    late = Twist2D(stamp=5.0, v=0.2, omega=0.1, stop_by=100.388)
    gate.command(late, now=0.0)
    brake_at = 100.388 - 0.2 / 2.5 - 0.05  # 100.258
    assert gate.due(0.0, 100.2) == (0.2, 0.1, 5.0)
    assert gate.due(0.05, brake_at - 1e-6) is None          # forwarded once, still certified
    assert gate.due(0.06, brake_at + 1e-6) == (0.0, 0.0, brake_at + 1e-6)  # zero at once
    assert gate.due(0.11, brake_at + 0.05) is None          # then at the hold rate
    assert gate.due(0.17, brake_at + 0.11) == (0.0, 0.0, brake_at + 0.11)
    gate.command(Twist2D(stamp=5.2, v=0.2, omega=0.1, stop_by=100.6), now=0.2)
    assert gate.due(0.2, 100.4) == (0.2, 0.1, 5.2)
    plain = CommandGate(cmd_timeout_s=0.5, hold_rate_hz=10.0, a_max=2.5, lead_s=0.05)
    plain.command(Twist2D(stamp=5.0, v=0.2, omega=0.1), now=0.0)
    assert plain.due(0.0, 100.2) == (0.2, 0.1, 5.0)
    assert plain.due(0.06, brake_at + 1e-6) is None         # no deadline: the timeout only


def test_gate_sends_zero_while_estopped_whatever_the_agent_says():
    gate = CommandGate(cmd_timeout_s=0.5, hold_rate_hz=10.0)
    gate.command(cmd(0.2), now=0.0)
    assert gate.due(0.0, 1.0) == (0.2, 0.1, 5.0)
    gate.estop("estop_all", EStop(stamp=0.0, engaged=True))
    assert gate.due(0.01, 1.01) == (0.0, 0.0, 1.01)       # immediately
    gate.command(cmd(0.2), now=0.02)
    assert gate.due(0.02, 1.02) is None                   # not forwarded
    assert gate.due(0.12, 1.12) == (0.0, 0.0, 1.12)
    gate.estop("estop", EStop(stamp=0.0, engaged=False))  # the other key: still engaged
    gate.command(cmd(0.2), now=0.15)
    assert gate.due(0.15, 1.15) is None
    gate.estop("estop_all", EStop(stamp=0.0, engaged=False))
    gate.command(cmd(0.21), now=0.2)
    assert gate.due(0.2, 1.2) == (0.21, 0.1, 5.0)


def test_gate_clips_to_the_limits_and_drops_absurd_commands():
    gate = CommandGate(cmd_timeout_s=0.5, hold_rate_hz=10.0, v_max=0.22, w_max=2.84)
    assert gate.command(cmd(0.3), now=0.0)
    assert gate.due(0.0, 1.0) == (0.22, 0.1, 5.0)  # clipped, not refused
    assert gate.command(cmd(-1.0), now=0.01)
    assert gate.due(0.01, 1.01) == (-0.22, 0.1, 5.0)
    assert not gate.command(cmd(2.3), now=0.02)  # beyond 10x: dropped
    assert gate.due(0.02, 1.02) is None
    assert gate.due(0.52, 1.52) == (0.0, 0.0, 1.52)  # and the robot stops at the timeout


def test_ros_keys_for_both_formats():
    assert ros_keys(BridgeSettings("tb3_1", ros_namespace="/tb3_1")) == ("tb3_1/scan",
                                                                        "tb3_1/cmd_vel")
    assert ros_keys(BridgeSettings("tb3_1")) == ("scan", "cmd_vel")
    scan, cmd_key = ros_keys(BridgeSettings("tb3_1", ros_namespace="tb3_1", key_format="rmw_zenoh",
                                            distro="jazzy", stamped=True, domain=3))
    assert scan.startswith("3/tb3_1/scan/sensor_msgs::msg::dds_::LaserScan_/RIHS01_")
    assert len(scan.rsplit("RIHS01_", 1)[1]) == 64
    assert cmd_key.startswith("3/tb3_1/cmd_vel/geometry_msgs::msg::dds_::TwistStamped_/RIHS01_")
    humble = ros_keys(BridgeSettings("tb3_1", key_format="rmw_zenoh"))
    assert humble[1] == "0/cmd_vel/geometry_msgs::msg::dds_::Twist_/TypeHashNotSupported"
    for bad in ({"key_format": "dds"}, {"ros_namespace": "a b"}, {"cmd_timeout_s": 0.0}):
        with pytest.raises(Ros2BridgeError):
            BridgeSettings("tb3_1", **bad)


# -- the process over loopback ------------------------------------------------------------


def test_bridge_process_translates_both_ways_and_holds_zero_on_estop_and_timeout(router,  # noqa: F811
                                                                                 children):  # noqa: F811
    import zenoh.ext

    from schemas.bus import Bus, Inbox
    from schemas.codec import encode
    from schemas.keys import KeySpace
    from schemas.messages import LaserScan

    endpoint, session = router
    keys = KeySpace("rb")
    bus = Bus(session, keys)
    estop = zenoh.ext.declare_advanced_publisher(session, keys.estop(),
                                                 cache=zenoh.ext.CacheConfig(1),
                                                 publisher_detection=True)
    estop.put(encode(EStop(stamp=0.0, engaged=True)))      # engaged before the bridge starts
    got: list[tuple[float, bytes]] = []
    ros_cmd = session.declare_subscriber("tb3_1/cmd_vel",
                                         lambda s: got.append((time.monotonic(),
                                                               s.payload.to_bytes())))
    inbox = Inbox()
    bus.subscribe(inbox, keys.robot_scan("tb3_1"), LaserScan, "scan")
    children.start("bridge", "ros2-bridge", "--robot", "tb3_1", "--ros-namespace", "/tb3_1",
                   "--stamped", "--connect", endpoint, "--namespace", "rb", "--cmd-timeout", "0.3")
    cmd_pub = bus.publisher(keys.robot_cmd_vel("tb3_1"), Twist2D)
    zero = struct.pack("<6d", *[0.0] * 6)   # the twist part of a stamped zero command

    def twists_since(t0: float) -> list[bytes]:
        return [p[4 + 24:] for t, p in got if t >= t0]

    # ROS -> us: a driver scan comes out sanitised
    ranges = np.full(360, 1.5, dtype=np.float32)
    ranges[10] = 0.0
    deadline = time.monotonic() + 20
    scan = None
    while scan is None and time.monotonic() < deadline:
        session.put("tb3_1/scan", ros_scan("humble", ranges))
        inbox.wait(0.2)
        scan = next((i.msg for i in inbox.drain() if isinstance(i.msg, LaserScan)), None)
    assert scan is not None, children.log("bridge")
    assert scan.range_max == 8.0 and np.isnan(scan.ranges).sum() >= 1
    # the default timing is the ld08 driver's: the header stamp, times against the beams
    assert scan.stamp == pytest.approx(1700000000.25) and scan.time_increment < 0.0
    # e-stop engaged (latched, put before the bridge started): commands are not forwarded
    t0 = time.monotonic()
    for _ in range(10):
        cmd_pub.put(Twist2D(stamp=7.25, v=0.2, omega=0.5))
        time.sleep(0.05)
    engaged = twists_since(t0)
    assert engaged and all(p == zero for p in engaged), children.log("bridge")
    # released: forwarded byte for byte, with the command's stamp in the header
    estop.put(encode(EStop(stamp=1.0, engaged=False)))
    time.sleep(0.3)
    t1 = time.monotonic()
    for _ in range(10):
        cmd_pub.put(Twist2D(stamp=7.25, v=0.2, omega=0.5))
        time.sleep(0.03)
    expected = rosbags_twist("humble", 0.2, 0.5, 7.25)
    assert expected in [p for t, p in got if t >= t1], children.log("bridge")
    # the agent goes silent: zeros after the command timeout
    time.sleep(0.8)
    tail = twists_since(time.monotonic() - 0.3)
    assert tail and all(p == zero for p in tail)
    ros_cmd.undeclare()
    estop.undeclare()
    bus.close()
