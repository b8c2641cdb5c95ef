"""Vicon Tracker UDP object stream: packets built from the spec, parsed and received."""

from __future__ import annotations

import math
import socket
import struct
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from mocap_bridge.convert import FrameFilter, frame_to_poses
from mocap_bridge.vicon import (
    MAX_PACKET_BYTES,
    ViconPacketError,
    ViconSource,
    parse_packet,
    yaw_from_euler_xyz,
)
from tests.integration.conftest import children, router  # noqa: F401  # fixtures

# -- an independent builder, written from the stream's documented layout ------------------


def item(name: bytes, t_mm: tuple[float, float, float], r: tuple[float, float, float],
         item_id: int = 0, size: int = 72, extra: bytes = b"") -> bytes:
    body = name.ljust(24, b"\0")[:24] + struct.pack("<6d", *t_mm, *r) + extra
    return struct.pack("<BH", item_id, size) + body


def packet(frame: int, items: list[bytes]) -> bytes:
    return struct.pack("<IB", frame, len(items)) + b"".join(items)


names = st.text(alphabet="abcdefghijklmnopqrstuvwxyz_0123456789", min_size=1, max_size=24)
mm = st.floats(-2e4, 2e4, allow_nan=False).filter(lambda v: v != 0.0)
angle = st.floats(-math.pi, math.pi, allow_nan=False)


@settings(max_examples=150, deadline=None)
@given(a=angle, b=st.floats(-1.5, 1.5), c=angle)
def test_yaw_is_the_floor_heading_of_the_rotated_x_axis(a, b, c):
    x_axis = Rotation.from_euler("XYZ", [a, b, c]).as_matrix()[:, 0]  # intrinsic X-Y'-Z''
    if math.hypot(x_axis[0], x_axis[1]) < 1e-6:
        return  # pointing straight up: no heading
    expected = math.atan2(x_axis[1], x_axis[0])
    assert math.remainder(yaw_from_euler_xyz(a, b, c) - expected, 2 * math.pi) == \
        pytest.approx(0.0, abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(frame=st.integers(0, 2**32 - 1),
       bodies=st.dictionaries(names, st.tuples(mm, mm, mm, angle), min_size=0, max_size=20))
def test_packets_round_trip_mm_to_m_and_yaw(frame, bodies):
    items = [item(n.encode(), (x, y, z), (0.0, 0.0, yaw)) for n, (x, y, z, yaw) in bodies.items()]
    parsed = parse_packet(packet(frame, items), stamp=12.5)
    assert parsed.frame_number == frame and parsed.stamp == 12.5
    assert [b.name for b in parsed.bodies] == list(bodies)
    for body, (x, y, z, yaw) in zip(parsed.bodies, bodies.values(), strict=True):
        assert (body.x, body.y, body.z) == pytest.approx((x / 1e3, y / 1e3, z / 1e3), rel=1e-12)
        assert math.remainder(body.yaw - yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-12)
        assert not body.occluded


def test_an_object_sent_as_zeros_is_occluded_and_gets_no_pose():
    data = packet(7, [item(b"tb3_1", (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)),
                      item(b"tb3_2", (1000.0, -500.0, 80.0), (0.0, 0.0, 1.0))])
    frame = parse_packet(data, stamp=1.0)
    assert [b.occluded for b in frame.bodies] == [True, False]
    poses = frame_to_poses(frame, {"tb3_1": "r1", "tb3_2": "r2"}, 0.0, np.random.default_rng(0))
    assert [(rid, p.x, p.y, p.yaw) for rid, p in poses] == [("r2", 1.0, -0.5, 1.0)]


def test_non_object_items_are_skipped_and_longer_objects_tolerated():
    data = packet(3, [item(b"x", (1.0, 2.0, 3.0), (0, 0, 0), item_id=5),
                      item(b"tb3_1", (10.0, 20.0, 0.0), (0.0, 0.0, 0.5), size=76,
                           extra=b"\1\2\3\4")])
    frame = parse_packet(data, stamp=0.0)
    assert [(b.name, b.x, b.y) for b in frame.bodies] == [("tb3_1", 0.01, 0.02)]


GOOD = packet(1, [item(b"tb3_1", (1.0, 2.0, 3.0), (0.0, 0.0, 0.1))])


@pytest.mark.parametrize(("data", "reason"), [
    (b"", "truncated"),
    (b"\1\0\0", "truncated"),
    (GOOD[:-1], "truncated"),
    (GOOD[:7], "truncated"),
    (packet(1, [item(b"a", (1, 1, 1), (0, 0, 0))])[:-40], "truncated"),
    (GOOD + b"\0", "trailing_bytes"),
    (packet(1, [struct.pack("<BH", 0, 10) + b"\0" * 10]), "bad_item_size"),
    (packet(1, [item(b"", (1.0, 1.0, 1.0), (0, 0, 0))]), "bad_name"),
    (packet(1, [item(b"\xff\xfe", (1.0, 1.0, 1.0), (0, 0, 0))]), "bad_name"),
    (GOOD + b"\0" * MAX_PACKET_BYTES, "oversized"),
])
def test_malformed_packets_are_refused_with_a_reason(data, reason):
    with pytest.raises(ViconPacketError) as err:
        parse_packet(data, stamp=0.0)
    assert err.value.reason == reason


def test_nan_pose_counts_as_occluded():
    frame = parse_packet(packet(1, [item(b"a", (math.nan, 1.0, 1.0), (0, 0, 0))]), 0.0)
    assert frame.bodies[0].occluded


# -- over loopback UDP ---------------------------------------------------------------------


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _collect(source: ViconSource, n: int, timeout_s: float = 3.0) -> list:
    frames: list = []
    deadline = time.monotonic() + timeout_s
    while len(frames) < n and time.monotonic() < deadline:
        frames.extend(source.poll(0.05))
    return frames


def test_source_receives_loopback_datagrams_and_counts_bad_ones():
    clock = iter(np.arange(100.0, 200.0, 0.01))
    source = ViconSource("127.0.0.1", _free_udp_port(), clock=lambda: float(next(clock)))
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            sends = [packet(10, [item(b"tb3_1", (100.0, 0.0, 0.0), (0.0, 0.0, 0.2))]),
                     GOOD[:9],                                     # truncated
                     GOOD + b"\0" * (MAX_PACKET_BYTES + 10),       # oversized
                     b"\x00",                                      # junk
                     packet(11, [item(b"tb3_1", (200.0, 0.0, 0.0), (0.0, 0.0, 0.2))]),
                     packet(11, [item(b"tb3_1", (250.0, 0.0, 0.0), (0.0, 0.0, 0.2))]),  # repeat
                     packet(9, [item(b"tb3_1", (50.0, 0.0, 0.0), (0.0, 0.0, 0.2))]),    # late
                     packet(12, [item(b"tb3_1", (300.0, 0.0, 0.0), (0.0, 0.0, 0.2))])]
            for data in sends:
                tx.sendto(data, source.address)
            frames = _collect(source, 5)
    finally:
        source.close()
    assert [f.frame_number for f in frames] == [10, 11, 11, 9, 12]
    assert source.rejected == {"truncated": 2, "oversized": 1}
    kept = FrameFilter()
    accepted = [f for f in frames if kept.accept(f)]
    assert [(f.frame_number, f.bodies[0].x) for f in accepted] == [(10, 0.1), (11, 0.2),
                                                                     (12, 0.3)]
    assert kept.dropped == 2


def test_a_tracker_restart_continues_the_numbering():
    source = ViconSource("127.0.0.1", _free_udp_port())
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
            for number in (50_000, 50_001, 3, 4):
                tx.sendto(packet(number, [item(b"a", (1.0, 1.0, 1.0), (0, 0, 0))]),
                          source.address)
                time.sleep(0.01)
            frames = _collect(source, 4)
    finally:
        source.close()
    numbers = [f.frame_number for f in frames]
    assert numbers[:2] == [50_000, 50_001] and len(numbers) == 4
    assert numbers[2] > numbers[1] and numbers[3] == numbers[2] + 1


def test_mocap_bridge_publishes_vicon_poses_and_says_when_the_stream_is_stale(router, children):  # noqa: F811
    from schemas.bus import Bus, Inbox
    from schemas.keys import KeySpace
    from schemas.messages import Pose2D

    endpoint, session = router
    port = _free_udp_port()
    children.start("mocap", "mocap", "--source", f"vicon-udp:127.0.0.1:{port}",
                   "--map", "tb3_1=r1", "--connect", endpoint, "--namespace", "vic")
    bus = Bus(session, KeySpace("vic"))
    inbox = Inbox()
    bus.subscribe(inbox, bus.keys.robot_pose("*"), Pose2D, "pose", keep_every=64)
    poses: list[tuple[str, Pose2D]] = []
    deadline = time.monotonic() + 20
    frame = 1
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as tx:
        while time.monotonic() < deadline and len(poses) < 5:
            tx.sendto(packet(frame, [item(b"tb3_1", (1500.0, -250.0, 90.0), (0.0, 0.0, -0.75)),
                                     item(b"other", (1.0, 1.0, 1.0), (0.0, 0.0, 0.0))]),
                      ("127.0.0.1", port))
            frame += 1
            inbox.wait(0.05)
            poses += [(i.key, i.msg) for i in inbox.drain() if isinstance(i.msg, Pose2D)]
    assert poses, children.log("mocap")
    assert {key for key, _ in poses} == {"vic/robot/r1/pose"}
    assert all((p.x, p.y, p.yaw) == (1.5, -0.25, -0.75) for _, p in poses)
    time.sleep(1.5)  # the Tracker goes silent
    bus.close()
    assert "stale" in children.log("mocap"), children.log("mocap")
