"""Fuzzing the key mocap_bridge subscribes to (``NS/mocap/frame``): one real bridge process.

Valid frames (body r1 at a known place) are interleaved with bad ones: garbage, frames out of
order or leaping ahead in stamp or number, and in-order frames whose every body is bad (a
duplicate name, a name that is no robot id, a place outside the world). Every pose that comes
out must be one of the valid frames'; the bad ones are counted by reason in the bridge's
ProcessStatus and logged rate-limited; the bridge follows a real restart of the source.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from functools import partial

import pytest
import zenoh
from hypothesis import strategies as st

from schemas.bus import Bus, Inbox
from schemas.codec import decode, encode
from schemas.errors import DecodeError
from schemas.keys import KeySpace
from schemas.messages import (
    MAX_STAMP,
    WORLD_LIMIT_M,
    MocapBody,
    MocapFrame,
    Pose2D,
    ProcessStatus,
)

from .fuzz_payloads import draw, garbage, rejection_lines, with_fields

pytestmark = pytest.mark.integration

T0 = 50.0
GOOD = MocapBody(name="r1", x=1.0, y=2.0, yaw=0.5)


def frame(number: int, stamp: float, bodies: list[MocapBody] | None = None) -> MocapFrame:
    return MocapFrame(stamp=stamp, frame_number=number, bodies=[GOOD] if bodies is None
                      else bodies)


far = st.floats(WORLD_LIMIT_M * 1.01, 1e300) | st.floats(-1e300, -WORLD_LIMIT_M * 1.01)
BAD_FRAMES = st.one_of(
    garbage(frame(1, T0), Pose2D(stamp=0.0, x=0.0, y=0.0, yaw=0.0)).map(
        lambda p: (p[0], [f"frame/{p[1]}"])),
    with_fields(frame(1, T0), st.fixed_dictionaries({"stamp": st.floats(0.0, T0 - 1.0)}),
                "frame/out_of_order").map(lambda p: (p[0], [p[1]])),
    with_fields(frame(10**9, T0), st.fixed_dictionaries(
        {"stamp": st.floats(T0 + 1000.0, MAX_STAMP)}), "frame/stamp_jump").map(
        lambda p: (p[0], [p[1]])),
    # in stamp order (the valid stream runs from T0 to about T0 + 3 s), numbers far ahead
    with_fields(frame(10**12, T0 + 5.0), st.fixed_dictionaries(
        {"frame_number": st.integers(10**10, 2**63)}), "frame/number_jump").map(
        lambda p: (p[0], [p[1]])),
)
BAD_BODIES = st.one_of(
    st.tuples(far, st.floats(-1.0, 1.0)).map(
        lambda xy: ([MocapBody(name="r1", x=xy[0], y=xy[1], yaw=0.0)], "body/out_of_range")),
    st.tuples(st.floats(-1.0, 1.0), far).map(
        lambda xy: ([MocapBody(name="r2", x=xy[0], y=xy[1], yaw=0.0)], "body/out_of_range")),
    st.sampled_from(["a b", "r1/x", "*", "x" * 65, "é"]).map(
        lambda name: ([MocapBody(name=name, x=0.0, y=0.0, yaw=0.0)], "body/bad_name")),
    st.just(([GOOD, GOOD.model_copy(update={"x": 3.0})], "body/duplicate")),
)


def _stamp(payload: tuple[bytes, list[str]]) -> float:
    try:
        return decode(payload[0], MocapFrame).stamp
    except DecodeError:
        return 0.0


def test_bad_frames_are_counted_logged_and_never_become_poses(router, children):
    endpoint, session = router
    keys = KeySpace("fuzzmocap")
    children.start("mocap", "mocap", "--source", "sim", "--connect", endpoint,
                   "--namespace", keys.ns)
    bus = Bus(session, keys)
    inbox = Inbox()
    bus.subscribe(inbox, keys.robot_pose("*"), Pose2D, "pose", keep_every=100_000)
    bus.subscribe(inbox, keys.mocap_status(), ProcessStatus, "status")
    poses: list[tuple[str, Pose2D]] = []
    status: list[ProcessStatus] = []

    def poll(duration_s: float) -> None:
        deadline = time.monotonic() + duration_s
        while True:
            inbox.wait(0.05)
            for item in inbox.drain():
                if isinstance(item.msg, Pose2D):
                    poses.append((item.key, item.msg))
                elif isinstance(item.msg, ProcessStatus):
                    status.append(item.msg)
            if time.monotonic() >= deadline:
                return

    deadline = time.monotonic() + 30
    while not status and time.monotonic() < deadline:
        poll(0.2)
    assert status, children.log("mocap")
    bad = draw(BAD_FRAMES, 150, 31)
    bad.sort(key=lambda p: -_stamp(p))  # refused stamps never look like a restarted source
    body_sets = draw(BAD_BODIES, 60, 32)

    n, t = 0, T0
    valid: set[float] = set()
    sent: Counter[str] = Counter()
    # blocking puts: the counts below are exact, and zenoh drops a put when its queue is full
    put = partial(session.put, congestion_control=zenoh.CongestionControl.BLOCK)

    def put_valid() -> None:
        nonlocal n, t
        n, t = n + 1, t + 0.01
        put(keys.mocap_frame(), encode(frame(n, t)))
        valid.add(t)
        time.sleep(0.002)

    started = time.monotonic()
    for data, reasons in bad:
        put_valid()
        put(keys.mocap_frame(), data)
        sent.update(reasons)
        time.sleep(0.002)
    for bodies, reason in body_sets:  # in order, so only the bodies are wrong
        put_valid()
        n, t = n + 1, t + 0.01
        put(keys.mocap_frame(), encode(frame(n, t, bodies)))
        sent[reason] += len(bodies) if reason == "body/duplicate" else 1
        time.sleep(0.002)
    put_valid()
    fuzz_s = time.monotonic() - started
    # a loaded machine works through the backlog late: wait for the counts, not a fixed time
    settle_by = time.monotonic() + 60
    while time.monotonic() < settle_by and not (
            status and status[-1].rejected == dict(sent)
            and {p.stamp for _, p in poses} == valid):
        poll(0.5)
    poll(1.5)  # nothing more may come: a late extra pose or count would show below
    assert children.procs["mocap"].poll() is None, children.log("mocap")
    assert poses and {key for key, _ in poses} == {keys.robot_pose("r1")}
    assert all((p.x, p.y) == (GOOD.x, GOOD.y) and p.stamp in valid for _, p in poses)
    assert {p.stamp for _, p in poses} == valid  # every valid frame still made its pose
    counted = status[-1].rejected
    assert counted == dict(sent)  # frames keep a backlog: each bad one is seen and counted
    lines = rejection_lines(children.log("mocap"))
    assert 0 < lines <= (len(counted) + 1) * (math.ceil(fuzz_s / 5.0) + 2), lines
    assert lines * 5 < sum(counted.values())

    # a source that restarts (numbers and stamps from the start again) is followed
    poses.clear()
    for i in range(1, 21):
        session.put(keys.mocap_frame(), encode(frame(i, 0.5 + 0.01 * i)))
        time.sleep(0.005)
    poll(1.5)
    assert [p.stamp for _, p in poses] == [0.5 + 0.01 * i for i in range(10, 21)]
    assert status[-1].published["rebased"] == 1
    bus.close()
