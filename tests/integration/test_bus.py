"""The typed bus over a real loopback router: newest-only, backlog, rejects, latching."""

from __future__ import annotations

import time

import pytest
import zenoh

from schemas.bus import Bus, Inbox, LivelinessEvent
from schemas.codec import encode
from schemas.keys import KeySpace
from schemas.messages import Goal, Pose2D

from .conftest import client_config

pytestmark = pytest.mark.integration


def _drain_until(inbox: Inbox, want: int, timeout_s: float = 5.0):
    got = []
    deadline = time.monotonic() + timeout_s
    while len(got) < want and time.monotonic() < deadline:
        inbox.wait(0.05)
        got.extend(inbox.drain())
    return got


def test_inbox_keeps_only_the_newest_sample_per_key(router):
    endpoint, _ = router
    keys = KeySpace("t1")
    with zenoh.open(client_config(endpoint)) as a, zenoh.open(client_config(endpoint)) as b:
        sender, receiver = Bus(a, keys), Bus(b, keys)
        inbox = Inbox()
        receiver.subscribe(inbox, keys.robot_pose("r1"), Pose2D, "pose")
        pub = sender.publisher(keys.robot_pose("r1"), Pose2D, drop_when_congested=False)
        time.sleep(0.5)
        for i in range(50):
            pub.put(Pose2D(stamp=float(i), x=0.0, y=0.0, yaw=0.0))
        time.sleep(0.5)
        items = inbox.drain()
        assert [item.msg.stamp for item in items] == [49.0]
        sender.close()
        receiver.close()


def test_keep_every_preserves_order_and_rejects_are_counted_not_delivered(router):
    endpoint, _ = router
    keys = KeySpace("t2")
    with zenoh.open(client_config(endpoint)) as a, zenoh.open(client_config(endpoint)) as b:
        receiver = Bus(b, keys)
        inbox = Inbox()
        receiver.subscribe(inbox, keys.robot_pose("*"), Pose2D, "pose", keep_every=100)
        time.sleep(0.5)
        good = encode(Pose2D(stamp=1.0, x=1.0, y=2.0, yaw=0.0))
        a.put(keys.robot_pose("r1"), good)
        a.put(keys.robot_pose("r1"), b"\xc1garbage")
        a.put(keys.robot_pose("r1"), good[:-3])
        a.put(keys.robot_pose("r2"), encode(Goal(stamp=1.0, x=0.0, y=0.0)))
        a.put(keys.robot_pose("r1"), encode(Pose2D(stamp=2.0, x=1.0, y=2.0, yaw=0.0)))
        items = _drain_until(inbox, 5)
        ok = [i.msg.stamp for i in items if i.msg is not None]
        assert ok == [1.0, 2.0]
        assert inbox.rejected["pose/malformed"] == 2
        assert inbox.rejected["pose/wrong_type"] == 1
        assert all(i.error is not None for i in items if i.msg is None)
        receiver.close()


def test_latched_value_reaches_a_late_subscriber(router):
    endpoint, _ = router
    keys = KeySpace("t3")
    with zenoh.open(client_config(endpoint)) as a:
        sender = Bus(a, keys)
        sender.latched_publisher(keys.robot_goal("r1"), Goal).put(Goal(stamp=0.0, x=3.0, y=4.0))
        time.sleep(0.5)
        with zenoh.open(client_config(endpoint)) as b:
            late = Bus(b, keys)
            inbox = Inbox()
            late.subscribe(inbox, keys.robot_goal("r1"), Goal, "goal", latched=True)
            items = _drain_until(inbox, 1)
            assert [(i.msg.x, i.msg.y) for i in items] == [(3.0, 4.0)]
            late.close()
        sender.close()


def test_liveliness_sees_join_and_kill(router):
    endpoint, _ = router
    keys = KeySpace("t4")
    events: list[LivelinessEvent] = []
    with zenoh.open(client_config(endpoint)) as a:
        watcher = Bus(a, keys)
        watcher.watch_liveliness(keys.alive("agent", "*"), events.append)
        with zenoh.open(client_config(endpoint)) as b:
            Bus(b, keys).liveliness_token(keys.alive("agent", "r9"))
            deadline = time.monotonic() + 30  # a loaded machine is slow, not lost
            while not events and time.monotonic() < deadline:
                time.sleep(0.05)
        deadline = time.monotonic() + 30  # a loaded machine is slow, not lost
        while len(events) < 2 and time.monotonic() < deadline:
            time.sleep(0.05)
        assert [(e.key, e.alive) for e in events] == [
            ("t4/alive/agent/r9", True), ("t4/alive/agent/r9", False)]
        watcher.close()


def _until(predicate, timeout_s: float = 5.0) -> bool:
    deadline = time.monotonic() + timeout_s
    while not predicate() and time.monotonic() < deadline:
        time.sleep(0.01)
    return predicate()


def test_a_publisher_knows_whether_anyone_reads_its_key(router):
    """sim_world skips building the world state nobody subscribes to; through a router the
    publisher learns of a subscriber joining and leaving (wildcards included)."""
    endpoint, _ = router
    keys = KeySpace("t9")
    with zenoh.open(client_config(endpoint)) as a, zenoh.open(client_config(endpoint)) as b:
        pub = Bus(a, keys).publisher(keys.robot_pose("r1"), Pose2D)
        time.sleep(0.3)
        assert not pub.matching
        other = b.declare_subscriber(keys.robot_pose("r2"), lambda s: None)
        time.sleep(0.3)
        assert not pub.matching  # another robot's key does not count
        sub = b.declare_subscriber("t9/**", lambda s: None)
        assert _until(lambda: pub.matching)
        sub.undeclare()
        assert _until(lambda: not pub.matching)
        other.undeclare()
