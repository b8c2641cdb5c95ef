"""Fuzzing every key an agent subscribes to: one real agent process, hypothesis payloads.

Keys: ``NS/robot/ID/{scan,pose,goal,estop}`` and ``NS/estop``. While the bad input flows the
agent gets a steady, valid pose stream but no valid scan, so any motion would come from the
bad input. Afterwards valid input must drive it again (it did not freeze or crash), also after
the pose time base restarts.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable
from functools import partial

import numpy as np
import pytest
from hypothesis import strategies as st

from schemas.bus import Bus, Inbox
from schemas.codec import decode, encode
from schemas.errors import DecodeError
from schemas.keys import KeySpace
from schemas.messages import (
    MAX_STAMP,
    WORLD_LIMIT_M,
    AgentStatus,
    EStop,
    Goal,
    LaserScan,
    Pose2D,
    Twist2D,
)

from .conftest import each_reason_counted
from .fuzz_payloads import draw, garbage, rejection_lines, with_fields

pytestmark = pytest.mark.integration

NS = "fuzzagent"
T0 = 100.0  # first stamp of the valid pose stream (s)
BEAMS = 360
INC = 2.0 * math.pi / BEAMS


def scan(stamp: float) -> LaserScan:
    """Free space all round (no returns): a robot with a goal drives off on it."""
    return LaserScan(stamp=stamp, angle_min=-math.pi, angle_max=-math.pi + (BEAMS - 1) * INC,
                     angle_increment=INC, time_increment=0.0, scan_time=0.2, range_min=0.16,
                     range_max=8.0, ranges=np.full(BEAMS, np.inf, dtype=np.float32))


def pose(stamp: float) -> Pose2D:
    return Pose2D(stamp=stamp, x=0.0, y=0.0, yaw=0.0)


far = st.floats(WORLD_LIMIT_M * 1.01, 1e300) | st.floats(-1e300, -WORLD_LIMIT_M * 1.01)
past = st.floats(0.0, T0 - 1.0)
future = st.floats(T0 + 1000.0, MAX_STAMP)

BAD_SCANS = st.one_of(
    garbage(scan(T0), pose(T0)),
    with_fields(scan(T0), st.fixed_dictionaries({"stamp": past | future}), "no_pose_at_stamp"),
    with_fields(scan(T0), st.floats(2.0 * math.pi + 0.01, 1e6).map(
        lambda a: {"angle_min": a, "angle_max": a + (BEAMS - 1) * INC}), "out_of_range"),
)
BAD_POSES = st.one_of(
    garbage(pose(T0), scan(T0)),
    with_fields(pose(T0), st.fixed_dictionaries({"x": far}), "out_of_range"),
    with_fields(pose(T0), st.fixed_dictionaries({"y": far}), "out_of_range"),
    with_fields(pose(T0), st.fixed_dictionaries({"stamp": past}), "out_of_order"),
    with_fields(pose(T0), st.fixed_dictionaries({"stamp": future}), "stamp_jump"),
)
GOAL = Goal(stamp=0.0, x=1.0, y=0.0)
BAD_GOALS = st.one_of(
    garbage(GOAL, pose(T0)),
    with_fields(GOAL, st.fixed_dictionaries({"x": far}), "out_of_range"),
    with_fields(GOAL, st.fixed_dictionaries({"y": far}), "out_of_range"),
)
BAD_ESTOPS = garbage(EStop(stamp=0.0, engaged=False), GOAL)


class Observer:
    """The test's view of the agent: every command, the newest status."""

    def __init__(self, bus: Bus, robot_id: str) -> None:
        self.inbox = Inbox()
        bus.subscribe(self.inbox, bus.keys.robot_cmd_vel(robot_id), Twist2D, "cmd",
                      keep_every=100_000)
        bus.subscribe(self.inbox, bus.keys.robot_status(robot_id), AgentStatus, "status")
        self.commands: list[Twist2D] = []
        self.status: AgentStatus | None = None

    def poll(self, duration_s: float = 0.0) -> None:
        deadline = time.monotonic() + duration_s
        while True:
            self.inbox.wait(0.05)
            for item in self.inbox.drain():
                if isinstance(item.msg, Twist2D):
                    self.commands.append(item.msg)
                elif isinstance(item.msg, AgentStatus):
                    self.status = item.msg
            if time.monotonic() >= deadline:
                return

    def take(self) -> list[Twist2D]:
        self.poll()
        out, self.commands = self.commands, []
        return out


def test_bad_input_on_every_agent_key_is_counted_logged_and_never_moves_it(router, children):
    endpoint, session = router
    keys = KeySpace(NS)
    scans, poses = draw(BAD_SCANS, 160, 1), draw(BAD_POSES, 160, 2)
    goals, estops = draw(BAD_GOALS, 60, 3), draw(BAD_ESTOPS, 40, 4)
    # refused stamps in decreasing order never look like a restarted mocap clock
    poses.sort(key=lambda p: -_stamp_of(p[0]))
    children.start("agent", "agent", "--id", "r1", "--goal", "1", "0", "--connect", endpoint,
                   "--namespace", NS)
    bus = Bus(session, keys)
    seen = Observer(bus, "r1")
    deadline = time.monotonic() + 30
    while seen.status is None and time.monotonic() < deadline:
        seen.poll(0.2)
    assert seen.status is not None, children.log("agent")

    t = T0
    sent: Counter[str] = Counter()
    started = time.monotonic()
    plan = (("scan", keys.robot_scan("r1"), scans), ("pose", keys.robot_pose("r1"), poses),
            ("goal", keys.robot_goal("r1"), goals), ("estop", keys.robot_estop("r1"), estops),
            ("estop_all", keys.estop(), estops))
    for name, key, payloads in plan:
        for data, reason in payloads:
            session.put(keys.robot_pose("r1"), encode(pose(t)))  # the valid mocap stream
            t += 0.01
            time.sleep(0.003)
            session.put(key, data)
            sent[f"{name}/{reason}"] += 1
            # the next valid pose must not overwrite a bad one the agent has not read yet
            time.sleep(0.008 if name == "pose" else 0.003)
    seen.poll(2.5)  # the agent's next statuses
    assert children.procs["agent"].poll() is None, children.log("agent")
    counted = seen.status.rejected
    # a bad message overwritten in a newest-only inbox before it was read is never counted
    for reason, n in sent.items():
        assert counted.get(reason, 0) <= n, (reason, n, counted)
    # ... so every reason is then sent once more, alone on its key, and must be counted
    clock = [t]

    def after_a_fresh_pose(key: str, data: bytes) -> None:
        # a scan is judged against the pose history: it must be current, as in the stream
        session.put(keys.robot_pose("r1"), encode(pose(clock[0])))
        clock[0] += 0.01
        time.sleep(0.003)
        session.put(key, data)

    def a_scan_whose_pose_is_a_glitch() -> None:
        # what "no pose at the scan's stamp" is: the scan waits for its pose, and the pose
        # that comes for that instant jumps (a mocap glitch), so the robot's place is unknown
        stamp = clock[0] + 0.05
        after_a_fresh_pose(keys.robot_scan("r1"), encode(scan(stamp)))
        time.sleep(0.003)
        glitch = Pose2D(stamp=stamp + 0.01, x=5.0, y=0.0, yaw=0.0)
        session.put(keys.robot_pose("r1"), encode(glitch))
        clock[0] = stamp + 0.02

    sends: dict[str, Callable[[], None]] = {}
    for name, key, payloads in plan:
        for data, reason in payloads:
            sends.setdefault(f"{name}/{reason}", partial(after_a_fresh_pose, key, data))
    sends["scan/no_pose_at_stamp"] = a_scan_whose_pose_is_a_glitch
    assert not each_reason_counted(sends, lambda r: seen.status.rejected.get(r, 0), seen.poll)
    t = clock[0]
    during = seen.take()
    assert children.procs["agent"].poll() is None, children.log("agent")
    assert during, "the agent answered no pose"
    assert all(c.v == 0.0 and c.omega == 0.0 for c in during), [c for c in during if c.v]

    status = seen.status
    assert status is not None and status.goal_x == 1.0 and status.goal_y == 0.0
    counted = status.rejected
    # logged, but a few lines per reason per 5 s, not one per bad message
    lines = rejection_lines(children.log("agent"))
    fuzz_s = time.monotonic() - started
    assert 0 < lines <= len(counted) * (math.ceil(fuzz_s / 5.0) + 2), (lines, fuzz_s)
    assert lines * 5 < sum(counted.values())

    # valid input still drives it: it neither crashed nor froze on a far-future stamp
    assert _drives(session, keys, seen, t), children.log("agent")
    # a mocap clock that really restarts (back to 5 s) is followed after a few poses
    assert _drives(session, keys, seen, 5.0), children.log("agent")
    bus.close()


def _stamp_of(data: bytes) -> float:
    try:
        return decode(data, Pose2D).stamp
    except DecodeError:
        return -1.0


def _drives(session, keys: KeySpace, seen: Observer, t: float, timeout_s: float = 30.0) -> bool:
    """Valid poses (100 Hz) and scans (5 Hz) from ``t`` on make the robot move (within
    ``timeout_s``: a loaded agent answers late, not never)."""
    seen.take()
    deadline = time.monotonic() + timeout_s
    i = 0
    while time.monotonic() < deadline:
        stamp = t + 0.01 * i
        session.put(keys.robot_pose("r1"), encode(pose(stamp)))
        if i % 20 == 10:
            session.put(keys.robot_scan("r1"), encode(scan(stamp)))
        seen.poll(0.01)
        if i >= 100 and any(c.v > 0.0 for c in seen.take()):
            return True
        i += 1
    return False
