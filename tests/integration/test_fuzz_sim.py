"""Fuzzing every key sim_world subscribes to: one real sim process, hypothesis payloads.

Keys: ``NS/robot/*/cmd_vel``, ``NS/human/*/cmd_vel``, ``NS/estop``, ``NS/robot/*/estop`` and,
in lockstep, ``NS/robot/*/plan``. No agent runs, so robot r1 stands still unless a command
moves it: it must not move while only bad commands arrive, and must move on a good one.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable
from functools import partial
from pathlib import Path

import pytest
import zenoh
from hypothesis import strategies as st

from schemas.bus import Bus, Inbox
from schemas.codec import encode
from schemas.errors import DECODE_REASONS
from schemas.keys import KeySpace
from schemas.messages import EStop, PlanInfo, ProcessStatus, Twist2D, WorldState

from .conftest import each_reason_counted
from .fuzz_payloads import draw, garbage, rejection_lines, with_fields

_DECODE = set(DECODE_REASONS)

pytestmark = pytest.mark.integration

SCENARIO = """
name = "fuzz"
duration_s = 600
lockstep = {lockstep}
[world]
bounds = [-3.0, -3.0, 3.0, 3.0]
[sim]
lockstep_timeout_s = 0.1
[[robots]]
id = "r1"
start = [-1.0, 0.0, 0.0]
goal = [2.0, 0.0]
[[humans]]
id = "h1"
mode = "waypoints"
speed = 0.3
waypoints = [[-2.0, 2.0], [2.0, 2.0]]
"""
V_MAX, W_MAX = 0.22, 2.84  # the robot defaults
CMD = Twist2D(stamp=0.0, v=0.2, omega=0.0)
PLAN = PlanInfo(stamp=0.0, seq=1, pose_x=0.0, pose_y=0.0, pose_yaw=0.0, waypoint_x=0.0,
                waypoint_y=0.0, radius=0.0, mode="forward", status="holding", directions=[],
                D=[], compute_ms=0.0)
ESTOP = EStop(stamp=0.0, engaged=False)

absurd_v = st.floats(10.01 * V_MAX, 1e300) | st.floats(-1e300, -10.01 * V_MAX)
absurd_w = st.floats(10.01 * W_MAX, 1e300) | st.floats(-1e300, -10.01 * W_MAX)
BAD_CMDS = st.one_of(
    garbage(CMD, ESTOP),
    with_fields(CMD, st.fixed_dictionaries({"v": absurd_v}), "out_of_range"),
    with_fields(CMD, st.fixed_dictionaries({"omega": absurd_w}), "out_of_range"),
)
ANY_CMD = st.builds(lambda v, w: (encode(Twist2D(stamp=1.0, v=v, omega=w)), ""),
                    st.floats(-0.2, 0.2), st.floats(-2.0, 2.0))


class Watch:
    """The test's view of the sim: r1's poses from NS/sim/state and the newest status."""

    def __init__(self, bus: Bus) -> None:
        self.inbox = Inbox()
        bus.subscribe(self.inbox, bus.keys.sim_state(), WorldState, "state", keep_every=10_000)
        bus.subscribe(self.inbox, bus.keys.sim_status(), ProcessStatus, "status")
        self.poses: list[tuple[float, float, float]] = []
        self.status: ProcessStatus | None = None

    def poll(self, duration_s: float = 0.0) -> None:
        deadline = time.monotonic() + duration_s
        while True:
            self.inbox.wait(0.05)
            for item in self.inbox.drain():
                if isinstance(item.msg, WorldState):
                    self.poses += [(b.x, b.y, b.yaw) for b in item.msg.bodies if b.id == "r1"]
                elif isinstance(item.msg, ProcessStatus):
                    self.status = item.msg
            if time.monotonic() >= deadline:
                return

    def take(self) -> list[tuple[float, float, float]]:
        self.poll()
        out, self.poses = self.poses, []
        return out


def _start(tmp_path: Path, children, endpoint: str, ns: str, lockstep: bool) -> None:
    scenario = tmp_path / "fuzz.toml"
    scenario.write_text(SCENARIO.format(lockstep=str(lockstep).lower()))
    children.start("sim", "sim", str(scenario), "--connect", endpoint, "--namespace", ns,
                   "--start-timeout", "5")


def _wait_status(watch: Watch, children) -> None:
    deadline = time.monotonic() + 30
    while watch.status is None and time.monotonic() < deadline:
        watch.poll(0.2)
    assert watch.status is not None, children.log("sim")
    assert watch.status.process == "sim"


def test_bad_commands_and_estops_are_counted_logged_and_never_move_a_robot(
        tmp_path, router, children):
    endpoint, session = router
    keys = KeySpace("fuzzsim")
    _start(tmp_path, children, endpoint, keys.ns, lockstep=False)
    bus = Bus(session, keys)
    watch = Watch(bus)
    _wait_status(watch, children)
    start = watch.take()[-1]
    bad_cmds = draw(BAD_CMDS, 150, 11)
    estops = draw(garbage(ESTOP, CMD), 40, 12)
    good_elsewhere = draw(ANY_CMD, 20, 13)  # good commands, but for no robot of this world
    plan = [
        ("cmd_vel", keys.robot_cmd_vel("r1"), bad_cmds),
        ("cmd_vel", keys.robot_cmd_vel("ghost"), [(d, "unknown_body") for d, _ in good_elsewhere]),
        ("cmd_vel", keys.robot_cmd_vel("h1"), [(d, "not_a_robot") for d, _ in good_elsewhere]),
        # h9 never joined: what decodes is refused as not joined, whatever its values
        ("human_cmd_vel", keys.human_cmd_vel("h9"),
         [(d, r if r in _DECODE else "not_joined") for d, r in good_elsewhere + bad_cmds[:40]]),
        ("estop", keys.estop(), estops),
        ("robot_estop", keys.robot_estop("r1"), estops),
    ]
    sent: Counter[str] = Counter()
    started = time.monotonic()
    for name, key, payloads in plan:
        for data, reason in payloads:
            session.put(key, data)
            sent[f"{name}/{reason}"] += 1
            time.sleep(0.004)
    watch.poll(2.5)
    assert children.procs["sim"].poll() is None, children.log("sim")
    counted = watch.status.rejected
    # a bad message overwritten in a newest-only inbox before it was read is never counted
    for reason, n in sent.items():
        assert counted.get(reason, 0) <= n, (reason, n, counted)
    # ... so every reason is then sent once more, alone on its key, and must be counted
    sends: dict[str, Callable[[], None]] = {}
    for name, key, payloads in plan:
        for data, reason in payloads:
            sends.setdefault(f"{name}/{reason}", partial(session.put, key, data))
    assert not each_reason_counted(sends, lambda r: watch.status.rejected.get(r, 0), watch.poll)
    during = watch.take()
    assert len(during) > 20 and all(p == start for p in during), (start, during[-1])
    counted = watch.status.rejected
    lines = rejection_lines(children.log("sim"))
    assert 0 < lines <= len(counted) * (math.ceil((time.monotonic() - started) / 5.0) + 2), lines
    assert lines * 5 < sum(counted.values())
    # the check can fail: a good command moves r1 (however late the sim reads it)
    deadline = time.monotonic() + 30
    moved = False
    while not moved and time.monotonic() < deadline:
        session.put(keys.robot_cmd_vel("r1"), encode(CMD))
        watch.poll(0.02)
        moved = any(p[0] > start[0] + 0.02 for p in watch.take())
    assert moved
    bus.close()


def test_bad_plans_in_lockstep_are_counted(tmp_path, router, children):
    endpoint, session = router
    keys = KeySpace("fuzzlock")
    bus = Bus(session, keys)
    bus.liveliness_token(keys.alive("agent", "r1"))  # the sim waits for r1's answers
    _start(tmp_path, children, endpoint, keys.ns, lockstep=True)
    watch = Watch(bus)
    _wait_status(watch, children)
    plans = draw(garbage(PLAN, CMD), 120, 21)
    sent: Counter[str] = Counter()
    for data, reason in plans:
        # blocking: the count below is exact, and zenoh drops a put when its queue is full
        session.put(keys.robot_plan("r1"), data, congestion_control=zenoh.CongestionControl.BLOCK)
        sent[f"plan/{reason}"] += 1
        time.sleep(0.004)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        watch.poll(0.5)
        if sum(v for k, v in watch.status.rejected.items() if k.startswith("plan/")) >= sum(
                sent.values()):
            break
    assert children.procs["sim"].poll() is None, children.log("sim")
    counted = {k: v for k, v in watch.status.rejected.items() if k.startswith("plan/")}
    assert counted == dict(sent)  # plans keep a backlog: every one is seen and counted
    assert all(p == watch.poses[0] for p in watch.poses)
    bus.close()
