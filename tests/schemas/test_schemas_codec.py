"""Codec round trips (hypothesis, every type) and the decode trust boundary."""

from __future__ import annotations

import math
import struct

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from schemas_strategies import STRATEGIES

from schemas.codec import MAX_PAYLOAD, decode, encode, peek_type
from schemas.errors import DECODE_REASONS, DecodeError
from schemas.messages import (
    MAX_BEAMS,
    MAX_BODIES,
    MAX_STAMP,
    MESSAGE_TYPES,
    LaserScan,
    Message,
    MocapFrame,
    PlanInfo,
    Pose2D,
    Twist2D,
)

TYPES = list(STRATEGIES)
SETTINGS = settings(max_examples=60, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])


def test_strategies_cover_every_message_type() -> None:
    assert set(TYPES) == set(MESSAGE_TYPES)


@pytest.mark.parametrize("cls", TYPES, ids=lambda c: c.__name__)
@given(data=st.data())
@SETTINGS
def test_round_trip(cls: type[Message], data: st.DataObject) -> None:
    msg = data.draw(STRATEGIES[cls])
    wire = encode(msg)
    back = decode(wire, cls)
    assert back == msg
    assert encode(back) == wire  # deterministic: the same message gives the same bytes
    assert peek_type(wire) == cls.TYPE_TAG
    for view in (bytearray(wire), memoryview(wire)):
        assert decode(view, cls) == msg


def scan(n: int = 4, **changes: object) -> LaserScan:
    inc = 2.0 * math.pi / n
    fields: dict[str, object] = dict(
        stamp=1.0, angle_min=-math.pi, angle_max=-math.pi + inc * (n - 1), angle_increment=inc,
        time_increment=0.0, scan_time=0.2, range_min=0.1, range_max=8.0,
        ranges=np.linspace(0.5, 2.0, n, dtype=np.float32))
    fields.update(changes)
    return LaserScan(**fields)


def wire_map(msg: Message) -> dict:
    return msgpack.unpackb(encode(msg), raw=False)


def pack(obj: object) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def reason_of(data: bytes, cls: type[Message]) -> str:
    with pytest.raises(DecodeError) as info:
        decode(data, cls)
    assert info.value.reason in DECODE_REASONS
    assert info.value.detail and info.value.reason in str(info.value)
    return info.value.reason


def test_decoded_arrays_are_zero_copy_views_of_immutable_bytes() -> None:
    back = decode(encode(scan(360)), LaserScan)
    assert isinstance(back.ranges.base, bytes)
    assert not back.ranges.flags.writeable
    with pytest.raises(ValueError):
        back.ranges[0] = 1.0


def test_models_compare_nan_positions() -> None:
    a = scan(ranges=np.array([1.0, np.nan, 2.0, np.inf], dtype=np.float32))
    b = scan(ranges=np.array([1.0, np.nan, 2.0, np.inf], dtype=np.float32))
    c = scan(ranges=np.array([np.nan, 1.0, 2.0, np.inf], dtype=np.float32))
    assert a == b and a != c
    assert a != Pose2D(stamp=1.0, x=0.0, y=0.0, yaw=0.0)


@given(st.binary(max_size=300))
@settings(max_examples=300, deadline=None)
def test_random_bytes_raise_only_decode_error(data: bytes) -> None:
    for cls in (LaserScan, Pose2D, MocapFrame):
        try:
            decode(data, cls)
        except DecodeError as err:
            assert err.reason in DECODE_REASONS
    peek_type(data)  # never raises


@given(st.data())
@settings(max_examples=150, deadline=None)
def test_corrupted_encodings_raise_only_decode_error(data: st.DataObject) -> None:
    cls = data.draw(st.sampled_from(TYPES))
    wire = bytearray(encode(data.draw(STRATEGIES[cls])))
    for _ in range(data.draw(st.integers(1, 4))):
        wire[data.draw(st.integers(0, len(wire) - 1))] = data.draw(st.integers(0, 255))
    try:
        assert isinstance(decode(bytes(wire), cls), cls)
    except DecodeError as err:
        assert err.reason in DECODE_REASONS


@pytest.mark.parametrize("msg", [scan(8), Twist2D(stamp=1.0, v=0.1, omega=0.2)],
                         ids=["scan", "twist"])
def test_every_truncation_is_malformed(msg: Message) -> None:
    wire = encode(msg)
    for cut in range(len(wire)):
        assert reason_of(wire[:cut], type(msg)) == "malformed", cut


def test_trailing_bytes_are_malformed() -> None:
    assert reason_of(encode(scan()) + b"\x00", LaserScan) == "malformed"


@pytest.mark.parametrize("obj", [[1, 2], 3, "insetnav/Pose2D", None, b"\x01\x02"])
def test_non_map_is_malformed(obj: object) -> None:
    assert reason_of(pack(obj), Pose2D) == "malformed"


def test_wrong_and_missing_tag() -> None:
    pose = Pose2D(stamp=1.0, x=0.0, y=0.0, yaw=0.0)
    assert reason_of(encode(pose), Twist2D) == "wrong_type"
    m = wire_map(pose)
    del m["t"]
    assert reason_of(pack(m), Pose2D) == "wrong_type"


@pytest.mark.parametrize("version", [0, 2, "1", 1.0, True, None])
def test_wrong_version(version: object) -> None:
    m = wire_map(Pose2D(stamp=1.0, x=0.0, y=0.0, yaw=0.0))
    m["v"] = version
    assert reason_of(pack(m), Pose2D) == "wrong_version"


@pytest.mark.parametrize("field", ["x", "y", "yaw", "stamp"])
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_pose_is_invalid(field: str, bad: float) -> None:
    m = wire_map(Pose2D(stamp=1.0, x=0.0, y=0.0, yaw=0.0))
    m[field] = bad
    assert reason_of(pack(m), Pose2D) == "invalid"


@pytest.mark.parametrize("stamp", [2.0**31, 4e9, 1e12, 1e300])
def test_stamps_beyond_max_stamp_are_invalid(stamp: float) -> None:
    """A corrupt clock (or a far-future forgery) fails at decoding, before any time math."""
    m = wire_map(Pose2D(stamp=1.0, x=0.0, y=0.0, yaw=0.0))
    m["stamp"] = stamp
    assert reason_of(pack(m), Pose2D) == "invalid"
    m["stamp"] = MAX_STAMP
    assert decode(pack(m), Pose2D).stamp == MAX_STAMP


def test_negative_stamp_and_string_numbers_are_invalid() -> None:
    for field, bad in (("stamp", -1.0), ("x", "1.0"), ("yaw", [0.0])):
        m = wire_map(Pose2D(stamp=1.0, x=0.0, y=0.0, yaw=0.0))
        m[field] = bad
        assert reason_of(pack(m), Pose2D) == "invalid", field


@pytest.mark.parametrize("n_bytes", [4 * 3, 4 * 5, 4 * 1])
def test_scan_length_mismatch_is_invalid(n_bytes: int) -> None:
    m = wire_map(scan(4))
    m["ranges"] = b"\x00" * n_bytes
    assert reason_of(pack(m), LaserScan) == "invalid"


def test_partial_float_and_list_arrays_are_invalid() -> None:
    m = wire_map(scan(4))
    m["ranges"] = b"\x00" * 15
    assert reason_of(pack(m), LaserScan) == "invalid"
    m["ranges"] = [1.0, 1.0, 1.0, 1.0]  # lists are not the wire format for arrays
    assert reason_of(pack(m), LaserScan) == "invalid"


def test_oversized_array_is_size() -> None:
    n = MAX_BEAMS + 1
    m = wire_map(scan(4))
    m.update(angle_min=0.0, angle_max=(n - 1) * 1e-3, angle_increment=1e-3,
             ranges=struct.pack(f"<{n}f", *([1.0] * n)))
    assert reason_of(pack(m), LaserScan) == "size"
    p = wire_map(PlanInfo(stamp=0.0, seq=0, pose_x=0.0, pose_y=0.0, pose_yaw=0.0,
                          waypoint_x=0.0, waypoint_y=0.0, radius=0.0, mode="forward",
                          status="ok", directions=[0.0], D=[0.0], compute_ms=0.0))
    p["D"] = p["directions"] = b"\x00" * 4 * n
    assert reason_of(pack(p), PlanInfo) == "size"


def test_too_many_bodies_is_size() -> None:
    body = {"name": "b", "x": 0.0, "y": 0.0, "z": 0.0, "yaw": 0.0, "occluded": False}
    m = wire_map(MocapFrame(stamp=0.0, frame_number=0, bodies=[]))
    m["bodies"] = [body] * (MAX_BODIES + 1)
    assert reason_of(pack(m), MocapFrame) == "size"
    m["bodies"] = [body] * MAX_BODIES
    assert len(decode(pack(m), MocapFrame).bodies) == MAX_BODIES


def test_oversized_payload_is_size() -> None:
    m = wire_map(Pose2D(stamp=1.0, x=0.0, y=0.0, yaw=0.0))
    m["frame_id"] = "x" * MAX_PAYLOAD
    assert reason_of(pack(m), Pose2D) == "size"


def test_extra_and_missing_fields_are_invalid() -> None:
    m = wire_map(Pose2D(stamp=1.0, x=0.0, y=0.0, yaw=0.0))
    m["z"] = 1.0
    with pytest.raises(DecodeError, match="z") as info:
        decode(pack(m), Pose2D)
    assert info.value.reason == "invalid"
    m = wire_map(Pose2D(stamp=1.0, x=0.0, y=0.0, yaw=0.0))
    del m["yaw"]
    assert reason_of(pack(m), Pose2D) == "invalid"
    m = wire_map(Twist2D(stamp=1.0, v=0.1, omega=0.0))
    m["v"], m["v_"] = m.pop("v_"), 1  # field under the header's name: version is now 0.1
    assert reason_of(pack(m), Twist2D) == "wrong_version"


def test_non_string_keys_are_malformed_or_invalid() -> None:
    m = wire_map(Pose2D(stamp=1.0, x=0.0, y=0.0, yaw=0.0))
    m[b"x"] = m.pop("x")
    assert reason_of(pack(m), Pose2D) == "invalid"
    # integer keys are refused by the unpacker itself
    assert reason_of(b"\x82\xa1t\xafinsetnav/Pose2D\x01\x02", Pose2D) == "malformed"


def test_not_bytes_input_is_malformed() -> None:
    assert reason_of("not bytes", Pose2D) == "malformed"  # type: ignore[arg-type]


def test_peek_type() -> None:
    assert peek_type(encode(scan())) == "insetnav/LaserScan"
    assert peek_type(pack({"x": 1, "t": "late"})) == "late"
    assert peek_type(pack({"t": 5})) is None
    assert peek_type(pack([1, 2])) is None
    assert peek_type(b"") is None
    assert peek_type(encode(scan())[:3]) is None
