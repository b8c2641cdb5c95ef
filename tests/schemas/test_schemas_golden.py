"""Exact wire bytes for every message type.

Each case has a message, the wire map written out by hand (packed with plain
``msgpack.packb``; arrays as ``struct``-packed little-endian float32, so neither numpy nor
``encode`` is involved), and the bytes as a hex literal. Twist2D's field ``v`` travels as
``"v_"`` because ``"v"`` is the header's schema version. The literal pins the format: a
change to field order, float width or array layout breaks these tests.
"""

from __future__ import annotations

import math
import struct

import msgpack
import numpy as np
import pytest

from schemas.codec import decode, encode, peek_type
from schemas.errors import DecodeError
from schemas.messages import (
    MESSAGE_TYPES,
    AgentStatus,
    BodyState,
    Clock,
    EStop,
    Goal,
    LaserScan,
    Message,
    MocapBody,
    MocapFrame,
    PlanInfo,
    Pose2D,
    ProcessStatus,
    SimEvent,
    Twist2D,
    WorldState,
)


def f32(*values: float) -> bytes:
    return struct.pack(f"<{len(values)}f", *values)


NAN = float("nan")
INF = float("inf")

CASES: list[tuple[Message, dict[str, object], str]] = [
    (
        LaserScan(stamp=12.5, angle_min=0.0, angle_max=1.5, angle_increment=0.5,
                  time_increment=0.0, scan_time=0.2, range_min=0.16, range_max=8.0,
                  ranges=np.array([1.0, NAN, INF, -INF], dtype=np.float32)),
        {"t": "insetnav/LaserScan", "v": 1, "stamp": 12.5, "frame_id": "base_scan",
         "angle_min": 0.0, "angle_max": 1.5, "angle_increment": 0.5, "time_increment": 0.0,
         "scan_time": 0.2, "range_min": 0.16, "range_max": 8.0,
         "ranges": f32(1.0, NAN, INF, -INF)},
        (
            "8ca174b2696e7365746e61762f4c617365725363616ea17601a57374616d70cb4029000000000000"
            "a86672616d655f6964a9626173655f7363616ea9616e676c655f6d696ecb0000000000000000a961"
            "6e676c655f6d6178cb3ff8000000000000af616e676c655f696e6372656d656e74cb3fe000000000"
            "0000ae74696d655f696e6372656d656e74cb0000000000000000a97363616e5f74696d65cb3fc999"
            "999999999aa972616e67655f6d696ecb3fc47ae147ae147ba972616e67655f6d6178cb4020000000"
            "000000a672616e676573c4100000803f0000c07f0000807f000080ff"
        ),
    ),
    (
        # a clockwise spin: time_increment -2^-11 s, beam 0 the newest
        LaserScan(stamp=12.5, angle_min=0.0, angle_max=1.5, angle_increment=0.5,
                  time_increment=-0.00048828125, scan_time=0.2, range_min=0.16, range_max=8.0,
                  ranges=np.array([1.0, NAN, INF, -INF], dtype=np.float32)),
        {"t": "insetnav/LaserScan", "v": 1, "stamp": 12.5, "frame_id": "base_scan",
         "angle_min": 0.0, "angle_max": 1.5, "angle_increment": 0.5,
         "time_increment": -0.00048828125, "scan_time": 0.2, "range_min": 0.16,
         "range_max": 8.0, "ranges": f32(1.0, NAN, INF, -INF)},
        (
            "8ca174b2696e7365746e61762f4c617365725363616ea17601a57374616d70cb4029000000000000"
            "a86672616d655f6964a9626173655f7363616ea9616e676c655f6d696ecb0000000000000000a961"
            "6e676c655f6d6178cb3ff8000000000000af616e676c655f696e6372656d656e74cb3fe000000000"
            # float64 -2^-11: sign 1, exponent 1023 - 11 = 0x3f4, mantissa 0
            "0000ae74696d655f696e6372656d656e74cbbf40000000000000a97363616e5f74696d65cb3fc999"
            "999999999aa972616e67655f6d696ecb3fc47ae147ae147ba972616e67655f6d6178cb4020000000"
            "000000a672616e676573c4100000803f0000c07f0000807f000080ff"
        ),
    ),
    (
        Pose2D(stamp=1.0, x=1.5, y=-2.0, yaw=0.25),
        {"t": "insetnav/Pose2D", "v": 1, "stamp": 1.0, "frame_id": "world", "x": 1.5,
         "y": -2.0, "yaw": 0.25},
        (
            "87a174af696e7365746e61762f506f73653244a17601a57374616d70cb3ff0000000000000a86672"
            "616d655f6964a5776f726c64a178cb3ff8000000000000a179cbc000000000000000a3796177cb3f"
            "d0000000000000"
        ),
    ),
    (
        Twist2D(stamp=2.0, v=0.22, omega=-1.0, answers_stamp=1.99, plan_stamp=1.8,
                stop_by=2.19),
        {"t": "insetnav/Twist2D", "v": 3, "stamp": 2.0, "frame_id": "base_link", "v_": 0.22,
         "omega": -1.0, "answers_stamp": 1.99, "plan_stamp": 1.8, "stop_by": 2.19},
        (
            "89a174b0696e7365746e61762f54776973743244a17603a57374616d70cb4000000000000000a866"
            "72616d655f6964a9626173655f6c696e6ba2765fcb3fcc28f5c28f5c29a56f6d656761cbbff00000"
            "00000000ad616e73776572735f7374616d70cb3fffd70a3d70a3d7aa706c616e5f7374616d70cb3f"
            "fccccccccccccda773746f705f6279cb4001851eb851eb85"
        ),
    ),
    (
        Goal(stamp=0.0, x=3.0, y=4.0),
        {"t": "insetnav/Goal", "v": 1, "stamp": 0.0, "frame_id": "world", "x": 3.0, "y": 4.0,
         "tolerance": 0.05},
        (
            "87a174ad696e7365746e61762f476f616ca17601a57374616d70cb0000000000000000a86672616d"
            "655f6964a5776f726c64a178cb4008000000000000a179cb4010000000000000a9746f6c6572616e"
            "6365cb3fa999999999999a"
        ),
    ),
    (
        PlanInfo(stamp=5.0, seq=7, pose_x=0.0, pose_y=1.0, pose_yaw=0.5, waypoint_x=0.5,
                 waypoint_y=1.5, radius=0.25, mode="forward", status="ok",
                 directions=[0.0, 0.5], D=[1.0, 0.75], compute_ms=0.5, n_moving=2),
        {"t": "insetnav/PlanInfo", "v": 1, "stamp": 5.0, "frame_id": "world", "seq": 7,
         "pose_x": 0.0, "pose_y": 1.0, "pose_yaw": 0.5, "waypoint_x": 0.5, "waypoint_y": 1.5,
         "radius": 0.25, "mode": "forward", "status": "ok", "directions": f32(0.0, 0.5),
         "D": f32(1.0, 0.75), "compute_ms": 0.5, "n_moving": 2},
        (
            "de0011a174b1696e7365746e61762f506c616e496e666fa17601a57374616d70cb40140000000000"
            "00a86672616d655f6964a5776f726c64a373657107a6706f73655f78cb0000000000000000a6706f"
            "73655f79cb3ff0000000000000a8706f73655f796177cb3fe0000000000000aa776179706f696e74"
            "5f78cb3fe0000000000000aa776179706f696e745f79cb3ff8000000000000a6726164697573cb3f"
            "d0000000000000a46d6f6465a7666f7277617264a6737461747573a26f6baa646972656374696f6e"
            "73c408000000000000003fa144c4080000803f0000403faa636f6d707574655f6d73cb3fe0000000"
            "000000a86e5f6d6f76696e6702"
        ),
    ),
    (
        AgentStatus(stamp=9.0, robot_id="r1", state="navigating", goal_x=1.0, goal_y=None,
                    distance_to_goal=2.5, speed=0.2, plans=40, compute_ms_median=0.5,
                    compute_ms_p99=1.0, latency_ms_median=2.0, latency_ms_p99=4.0,
                    deadline_misses=0, rejected={"wrong_type": 1, "invalid": 3},
                    outside_disc_at_adoption=2, braking_commands=5, stops_towards_people=7),
        {"t": "insetnav/AgentStatus", "v": 1, "stamp": 9.0, "frame_id": "world",
         "robot_id": "r1", "state": "navigating", "goal_x": 1.0, "goal_y": None,
         "distance_to_goal": 2.5, "speed": 0.2, "plans": 40, "compute_ms_median": 0.5,
         "compute_ms_p99": 1.0, "latency_ms_median": 2.0, "latency_ms_p99": 4.0,
         "deadline_misses": 0, "rejected": {"invalid": 3, "wrong_type": 1},  # keys sorted
         "outside_disc_at_adoption": 2, "braking_commands": 5, "stops_towards_people": 7},
        (
            "de0014a174b4696e7365746e61762f4167656e74537461747573a17601a57374616d70cb40220000"
            "00000000a86672616d655f6964a5776f726c64a8726f626f745f6964a27231a57374617465aa6e61"
            "7669676174696e67a6676f616c5f78cb3ff0000000000000a6676f616c5f79c0b064697374616e63"
            "655f746f5f676f616ccb4004000000000000a57370656564cb3fc999999999999aa5706c616e7328"
            "b1636f6d707574655f6d735f6d656469616ecb3fe0000000000000ae636f6d707574655f6d735f70"
            "3939cb3ff0000000000000b16c6174656e63795f6d735f6d656469616ecb4000000000000000ae6c"
            "6174656e63795f6d735f703939cb4010000000000000af646561646c696e655f6d697373657300a8"
            "72656a656374656482a7696e76616c696403aa77726f6e675f7479706501"
            # map16 of 20 entries (de0014); then fixstr 24 "outside_disc_at_adoption" 2,
            # fixstr 16 "braking_commands" 5 and fixstr 20 "stops_towards_people" 7
            "b86f7574736964655f6469" "73635f61745f61646f7074696f6e02b06272616b696e675f636f6d6d"
            "616e647305" "b473746f70735f746f77617264735f70656f706c6507"
        ),
    ),
    (
        ProcessStatus(stamp=7.5, process="sim", uptime_s=3.0, received={"cmd_vel": 120},
                      rejected={"cmd_vel/unknown_body": 1, "cmd_vel/malformed": 2},
                      published={"state": 60, "scan": 15}),
        {"t": "insetnav/ProcessStatus", "v": 1, "stamp": 7.5, "frame_id": "world",
         "process": "sim", "uptime_s": 3.0, "received": {"cmd_vel": 120},
         "rejected": {"cmd_vel/malformed": 2, "cmd_vel/unknown_body": 1},  # keys sorted
         "published": {"scan": 15, "state": 60}},
        (
            "89a174b6696e7365746e61762f50726f63657373537461747573a17601a57374616d70cb401e0000"
            "00000000a86672616d655f6964a5776f726c64a770726f63657373a373696da8757074696d655f73"
            "cb4008000000000000a8726563656976656481a7636d645f76656c78a872656a656374656482b163"
            "6d645f76656c2f6d616c666f726d656402b4636d645f76656c2f756e6b6e6f776e5f626f647901a9"
            "7075626c697368656482a47363616e0fa573746174653c"
        ),
    ),
    (
        MocapFrame(stamp=0.01, frame_number=1, bodies=[
            MocapBody(name="r1", x=1.0, y=2.0, yaw=0.5),
            MocapBody(name="h1", x=-1.0, y=0.0, z=1.7, yaw=0.0, occluded=True)]),
        {"t": "insetnav/MocapFrame", "v": 1, "stamp": 0.01, "frame_id": "world",
         "frame_number": 1, "bodies": [
             {"name": "r1", "x": 1.0, "y": 2.0, "z": 0.0, "yaw": 0.5, "occluded": False},
             {"name": "h1", "x": -1.0, "y": 0.0, "z": 1.7, "yaw": 0.0, "occluded": True}]},
        (
            "86a174b3696e7365746e61762f4d6f6361704672616d65a17601a57374616d70cb3f847ae147ae14"
            "7ba86672616d655f6964a5776f726c64ac6672616d655f6e756d62657201a6626f646965739286a4"
            "6e616d65a27231a178cb3ff0000000000000a179cb4000000000000000a17acb0000000000000000"
            "a3796177cb3fe0000000000000a86f63636c75646564c286a46e616d65a26831a178cbbff0000000"
            "000000a179cb0000000000000000a17acb3ffb333333333333a3796177cb0000000000000000a86f"
            "63636c75646564c3"
        ),
    ),
    (
        WorldState(stamp=0.05, step=5, bodies=[
            BodyState(id="r1", kind="robot", x=0.0, y=0.0, yaw=0.0, v=0.1, omega=0.0,
                      vx=0.1, vy=0.0, radius=0.105)]),
        {"t": "insetnav/WorldState", "v": 1, "stamp": 0.05, "frame_id": "world", "step": 5,
         "bodies": [{"id": "r1", "kind": "robot", "x": 0.0, "y": 0.0, "yaw": 0.0, "v": 0.1,
                     "omega": 0.0, "vx": 0.1, "vy": 0.0, "radius": 0.105}]},
        (
            "86a174b3696e7365746e61762f576f726c645374617465a17601a57374616d70cb3fa99999999999"
            "9aa86672616d655f6964a5776f726c64a47374657005a6626f64696573918aa26964a27231a46b69"
            "6e64a5726f626f74a178cb0000000000000000a179cb0000000000000000a3796177cb0000000000"
            "000000a176cb3fb999999999999aa56f6d656761cb0000000000000000a27678cb3fb99999999999"
            "9aa27679cb0000000000000000a6726164697573cb3fbae147ae147ae1"
        ),
    ),
    (
        SimEvent(stamp=3.0, kind="collision", a="r1", b="h1", value=0.4),
        {"t": "insetnav/SimEvent", "v": 1, "stamp": 3.0, "frame_id": "world",
         "kind": "collision", "a": "r1", "b": "h1", "value": 0.4, "detail": ""},
        (
            "89a174b1696e7365746e61762f53696d4576656e74a17601a57374616d70cb4008000000000000a8"
            "6672616d655f6964a5776f726c64a46b696e64a9636f6c6c6973696f6ea161a27231a162a26831a5"
            "76616c7565cb3fd999999999999aa664657461696ca0"
        ),
    ),
    (
        Clock(stamp=0.5, step=50, lockstep=True),
        {"t": "insetnav/Clock", "v": 1, "stamp": 0.5, "frame_id": "world", "step": 50,
         "lockstep": True},
        (
            "86a174ae696e7365746e61762f436c6f636ba17601a57374616d70cb3fe0000000000000a8667261"
            "6d655f6964a5776f726c64a47374657032a86c6f636b73746570c3"
        ),
    ),
    (
        EStop(stamp=4.0, engaged=True, reason="operator"),
        {"t": "insetnav/EStop", "v": 1, "stamp": 4.0, "frame_id": "world", "engaged": True,
         "reason": "operator"},
        (
            "86a174ae696e7365746e61762f4553746f70a17601a57374616d70cb4010000000000000a8667261"
            "6d655f6964a5776f726c64a7656e6761676564c3a6726561736f6ea86f70657261746f72"
        ),
    ),
]

IDS = [type(msg).__name__ for msg, _, _ in CASES]


def test_every_message_type_has_a_golden_case() -> None:
    assert sorted(set(IDS)) == sorted(cls.__name__ for cls in MESSAGE_TYPES)


@pytest.mark.parametrize(("msg", "wire", "hexed"), CASES, ids=IDS)
def test_hand_packed_map_matches_literal(msg: Message, wire: dict, hexed: str) -> None:
    assert msgpack.packb(wire, use_bin_type=True) == bytes.fromhex(hexed)


@pytest.mark.parametrize(("msg", "wire", "hexed"), CASES, ids=IDS)
def test_encode_gives_golden_bytes(msg: Message, wire: dict, hexed: str) -> None:
    assert encode(msg) == bytes.fromhex(hexed)


@pytest.mark.parametrize(("msg", "wire", "hexed"), CASES, ids=IDS)
def test_decode_golden_gives_message(msg: Message, wire: dict, hexed: str) -> None:
    decoded = decode(bytes.fromhex(hexed), type(msg))
    assert decoded == msg
    assert peek_type(bytes.fromhex(hexed)) == type(msg).TYPE_TAG


#: a version-1 Twist2D (before plan_stamp), as an agent of that version sent it
TWIST2D_V1 = (
    "87a174b0696e7365746e61762f54776973743244a17601a57374616d70cb4000000000000000a866"
    "72616d655f6964a9626173655f6c696e6ba2765fcb3fcc28f5c28f5c29a56f6d656761cbbff00000"
    "00000000ad616e73776572735f7374616d70cb3fffd70a3d70a3d7"
)


#: a version-2 Twist2D (before stop_by), as an agent of that version sent it
TWIST2D_V2 = (
    "88a174b0696e7365746e61762f54776973743244a17602a57374616d70cb4000000000000000a866"
    "72616d655f6964a9626173655f6c696e6ba2765fcb3fcc28f5c28f5c29a56f6d656761cbbff00000"
    "00000000ad616e73776572735f7374616d70cb3fffd70a3d70a3d7aa706c616e5f7374616d70cb3f"
    "fccccccccccccd"
)


@pytest.mark.parametrize("hexed", [TWIST2D_V1, TWIST2D_V2], ids=["v1", "v2"])
def test_older_twists_are_refused_as_wrong_version(hexed: str) -> None:
    """An old agent's command is refused by its version, not taken as one without a plan
    or without a deadline."""
    with pytest.raises(DecodeError) as info:
        decode(bytes.fromhex(hexed), Twist2D)
    assert info.value.reason == "wrong_version"
    assert Twist2D.SCHEMA_VERSION == 3


def test_twist_without_a_plan_carries_plan_stamp_and_stop_by_nil() -> None:
    wire = msgpack.unpackb(encode(Twist2D(stamp=1.0, v=0.0, omega=0.0)), raw=False)
    assert list(wire)[-3:] == ["answers_stamp", "plan_stamp", "stop_by"]
    assert wire["plan_stamp"] is None and wire["stop_by"] is None and wire["v"] == 3


def test_golden_scan_keeps_rep117_values() -> None:
    msg = decode(bytes.fromhex(CASES[0][2]), LaserScan)
    r = msg.ranges
    assert r.dtype == np.float32 and r[0] == 1.0 and math.isnan(r[1])
    assert r[2] == np.inf and r[3] == -np.inf
