"""Fuzzing the processes that observe or bridge a session: recorder, viz, ros2-bridge, human.

Each gets hypothesis payloads on every key it subscribes to: garbage that fails decoding and,
for the observers, valid messages with extreme values (+-1e300, stamps at MAX_STAMP). Each
must survive, log the rejections rate-limited and end cleanly; the ROS 2 bridge must send the
robot nothing but zero commands; a person's commands must follow their script only.
"""

from __future__ import annotations

import math
import signal
import time

import numpy as np
import pytest
import zenoh
from mcap.reader import make_reader
from rosbags.typesys import Stores, get_typestore

from schemas.bus import Bus, Inbox
from schemas.codec import encode
from schemas.connect import free_port
from schemas.keys import KeySpace
from schemas.messages import (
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
    SimEvent,
    Twist2D,
    WorldState,
)

from .conftest import client_config
from .fuzz_payloads import draw, extreme, garbage, rejection_lines

pytestmark = pytest.mark.integration

SCAN = LaserScan(stamp=1.0, angle_min=0.0, angle_max=1.5, angle_increment=0.5,
                 time_increment=0.0, scan_time=0.2, range_min=0.16, range_max=8.0,
                 ranges=np.array([1.0, np.nan, np.inf, 2.0], dtype=np.float32))
POSE = Pose2D(stamp=1.0, x=0.5, y=0.5, yaw=0.1)
CMD = Twist2D(stamp=1.0, v=0.1, omega=0.2, answers_stamp=1.0)
PLAN = PlanInfo(stamp=1.0, seq=1, pose_x=0.0, pose_y=0.0, pose_yaw=0.0, waypoint_x=0.2,
                waypoint_y=0.0, radius=0.3, mode="forward", status="ok", directions=[0.0, 1.0],
                D=[0.5, 0.5], compute_ms=0.3)
STATUS = AgentStatus(stamp=1.0, robot_id="r1", state="navigating", goal_x=1.0, goal_y=0.0,
                     distance_to_goal=0.5, speed=0.1, plans=3, compute_ms_median=0.3,
                     compute_ms_p99=0.5, latency_ms_median=1.0, latency_ms_p99=2.0,
                     deadline_misses=0, rejected={})
FRAME = MocapFrame(stamp=1.0, frame_number=1, bodies=[MocapBody(name="r1", x=0.5, y=0.5,
                                                                yaw=0.1)])
STATE = WorldState(stamp=1.0, step=10, bodies=[BodyState(
    id="r1", kind="robot", x=0.5, y=0.5, yaw=0.1, v=0.1, omega=0.0, vx=0.1, vy=0.0,
    radius=0.105)])
EVENT = SimEvent(stamp=1.0, kind="collision", a="r1", b="h1", value=0.3)
CLOCK = Clock(stamp=1.0, step=10, lockstep=False)
ESTOP = EStop(stamp=1.0, engaged=False)
GOAL = Goal(stamp=1.0, x=1.0, y=0.0)


def _recorder_keys(keys: KeySpace) -> list[tuple[str, Message]]:
    return [(keys.robot_scan("r1"), SCAN), (keys.robot_pose("r1"), POSE),
            (keys.robot_cmd_vel("r1"), CMD), (keys.robot_plan("r1"), PLAN),
            (keys.robot_status("r1"), STATUS), (keys.human_cmd_vel("h1"), CMD),
            (keys.mocap_frame(), FRAME), (keys.sim_state(), STATE), (keys.sim_events(), EVENT),
            (keys.sim_clock(), CLOCK), (keys.estop(), ESTOP), (keys.robot_goal("r1"), GOAL),
            (keys.robot_estop("r1"), ESTOP)]


def _wait_alive(bus: Bus, key: str, children, name: str) -> None:
    deadline = time.monotonic() + 30
    while not bus.alive(key, timeout_s=0.5):
        assert time.monotonic() < deadline, children.log(name)
        time.sleep(0.2)


def _fuzz(session, targets: list[tuple[str, Message]], n: int, seed: int,
          with_extremes: bool, prime: bool = True) -> int:
    """Every target key gets ``n`` payloads (after one valid message with ``prime``); returns
    how many went out."""
    sent = 0
    for i, (key, valid) in enumerate(targets):
        other = POSE if not isinstance(valid, Pose2D) else GOAL
        payloads = draw(garbage(valid, other), n, seed + i)
        if with_extremes:
            payloads += draw(extreme(valid), n // 3, seed + 100 + i)
        if prime:  # a good one first: channels, scene, latched keys
            session.put(key, encode(valid))
        for data, _ in payloads:
            session.put(key, data)
            sent += 1
            time.sleep(0.002)
    return sent


def _ends_cleanly(children, name: str) -> None:
    proc = children.procs[name]
    assert proc.poll() is None, children.log(name)
    proc.send_signal(signal.SIGTERM)
    assert proc.wait(20) == 0, children.log(name)


def test_recorder_and_viz_survive_bad_and_extreme_messages_on_every_key(
        tmp_path, router, children):
    endpoint, session = router
    keys = KeySpace("fuzzrec")
    out = tmp_path / "run.mcap"
    common = ["--connect", endpoint, "--namespace", keys.ns]
    children.start("recorder", "record", "--out", str(out), *common)
    children.start("viz", "viz", "--port", str(free_port()), *common)
    bus = Bus(session, keys)
    _wait_alive(bus, keys.alive("recorder", "mcap"), children, "recorder")
    _wait_alive(bus, keys.alive("viz", "foxglove"), children, "viz")
    started = time.monotonic()
    sent = _fuzz(session, _recorder_keys(keys), 30, 40, with_extremes=True)
    fuzz_s = time.monotonic() - started
    time.sleep(1.0)
    for name in ("recorder", "viz"):
        _ends_cleanly(children, name)
        lines = rejection_lines(children.log(name), r"rejected \S+: ")
        assert 0 < lines <= 13 * 5 * (math.ceil(fuzz_s / 5.0) + 2), (name, lines)
        assert lines * 2 < sent, (name, lines, sent)
    with out.open("rb") as f:  # the recording is whole and readable
        n = sum(1 for _ in make_reader(f).iter_messages())
    assert n >= 13
    bus.close()


def _ros_twist(data: bytes) -> tuple[float, float]:
    msg = get_typestore(Stores.ROS2_HUMBLE).deserialize_cdr(data, "geometry_msgs/msg/Twist")
    return msg.linear.x, msg.angular.z


def test_ros2_bridge_sends_only_zeros_on_bad_commands_and_drops_bad_ros_scans(
        router, children):
    endpoint, session = router
    keys = KeySpace("fuzzros")
    children.start("bridge", "ros2-bridge", "--robot", "r1", "--ros-namespace", "tb3_fuzz",
                   "--connect", endpoint, "--namespace", keys.ns)
    bus = Bus(session, keys)
    _wait_alive(bus, keys.alive("ros2-bridge", "r1"), children, "bridge")
    motors: list[tuple[float, float]] = []
    ros_cmd = session.declare_subscriber(
        "tb3_fuzz/cmd_vel", lambda s: motors.append(_ros_twist(s.payload.to_bytes())))
    scans = Inbox()
    bus.subscribe(scans, keys.robot_scan("r1"), LaserScan, "scan", keep_every=10_000)
    bad_cmds = [(keys.robot_cmd_vel("r1"), CMD), (keys.robot_estop("r1"), ESTOP),
                (keys.estop(), ESTOP)]
    sent = 0
    for i, (key, valid) in enumerate(bad_cmds):
        for data, _ in draw(garbage(valid, POSE), 60, 50 + i):
            session.put(key, data)
            sent += 1
            time.sleep(0.003)
    rng = np.random.default_rng(5)
    for _ in range(100):  # a ROS scan topic carrying garbage
        session.put("tb3_fuzz/scan", rng.bytes(int(rng.integers(0, 400))))
        sent += 1
        time.sleep(0.003)
    time.sleep(0.5)
    assert motors and all(m == (0.0, 0.0) for m in motors), motors
    assert not scans.drain()
    # the check can fail: a good command reaches the motors
    session.put(keys.robot_cmd_vel("r1"), encode(CMD))
    time.sleep(0.3)
    assert (CMD.v, CMD.omega) in motors
    ros_cmd.undeclare()
    _ends_cleanly(children, "bridge")
    lines = rejection_lines(children.log("bridge"), r"rejected \S+: |dropped a ROS scan")
    assert 0 < lines * 5 < sent, lines
    bus.close()


HUMAN_SCENARIO = """
name = "fuzzhuman"
duration_s = 600
[world]
bounds = [-4.0, -4.0, 4.0, 4.0]
[[robots]]
id = "r1"
start = [-3.0, -3.0, 0.0]
goal = [3.0, -3.0]
[[humans]]
id = "h1"
mode = "teleop"
"""


def _walking_person(tmp_path, router, children, ns: str) -> tuple[Bus, Inbox]:
    """sim_world and a scripted person (0.3 m/s, 0.5 rad/s from the start, for good) who
    has joined; the inbox gets the person's commands."""
    endpoint, session = router
    keys = KeySpace(ns)
    common = ["--connect", endpoint, "--namespace", keys.ns]
    scenario = tmp_path / "s.toml"
    scenario.write_text(HUMAN_SCENARIO)
    script = tmp_path / "walk.txt"
    script.write_text("0 0.3 0.5\n")
    children.start("sim", "sim", str(scenario), *common)
    bus = Bus(session, keys)
    _wait_alive(bus, keys.alive("sim", "world"), children, "sim")
    children.start("human", "human", "--id", "h1", "--script", str(script), "--wait", "20",
                   *common)
    cmds = Inbox()
    bus.subscribe(cmds, keys.human_cmd_vel("h1"), Twist2D, "cmd", keep_every=100_000)
    deadline = time.monotonic() + 30
    while not any(isinstance(i.msg, Twist2D) and i.msg.v > 0 for i in cmds.drain()):
        assert time.monotonic() < deadline, children.log("human")
        time.sleep(0.2)
    return bus, cmds


def test_a_person_ignores_bad_state_clock_and_events(tmp_path, router, children):
    _, session = router
    bus, cmds = _walking_person(tmp_path, router, children, "fuzzhuman")
    keys = bus.keys
    targets = [(keys.sim_state(), STATE), (keys.sim_clock(), CLOCK), (keys.sim_events(), EVENT)]
    sent = _fuzz(session, targets, 60, 60, with_extremes=False, prime=False)
    time.sleep(0.5)
    seen = [item.msg for item in cmds.drain() if isinstance(item.msg, Twist2D)]
    assert len(seen) > 10 and all((c.v, c.omega) == (0.3, 0.5) for c in seen), [
        c for c in seen if (c.v, c.omega) != (0.3, 0.5)][:5]
    _ends_cleanly(children, "human")
    lines = rejection_lines(children.log("human"), r"rejected \S+: ")
    assert lines > 0 and lines * 5 < sent, lines
    bus.close()


def test_a_person_ignores_a_clock_that_goes_back(tmp_path, router, children):
    _, session = router
    bus, cmds = _walking_person(tmp_path, router, children, "fuzzclock")
    for _ in range(200):
        session.put(bus.keys.sim_clock(), encode(Clock(stamp=0.0, step=0, lockstep=False)))
        time.sleep(0.005)
    seen = [item.msg for item in cmds.drain() if isinstance(item.msg, Twist2D)]
    assert seen and all((c.v, c.omega) == (0.3, 0.5) for c in seen)
    bus.close()


def test_ros2_bridge_drops_an_absurd_command(router, children):
    endpoint, session = router
    keys = KeySpace("fuzzros2")
    children.start("bridge", "ros2-bridge", "--robot", "r1", "--ros-namespace", "tb3_abs",
                   "--connect", endpoint, "--namespace", keys.ns)
    bus = Bus(session, keys)
    _wait_alive(bus, keys.alive("ros2-bridge", "r1"), children, "bridge")
    motors: list[tuple[float, float]] = []
    ros_cmd = session.declare_subscriber(
        "tb3_abs/cmd_vel", lambda s: motors.append(_ros_twist(s.payload.to_bytes())))
    for _ in range(5):
        session.put(keys.robot_cmd_vel("r1"), encode(Twist2D(stamp=1.0, v=1e300, omega=0.0)))
        time.sleep(0.05)
    time.sleep(0.3)
    ros_cmd.undeclare()
    assert motors and all(abs(v) <= 10.0 for v, _ in motors), motors[-3:]
    bus.close()


def test_the_launcher_survives_bad_state_events_status_and_plans(tmp_path, children):
    """``insetnav up`` reads NS/sim/state, NS/sim/events, NS/robot/*/status and plans: garbage
    there must not end or crash the run; it finishes and writes its metrics as usual."""
    port, ns = free_port(), "fuzzup"
    out = tmp_path / "run"
    children.start("up", "up", "--agents", "1", "--headless", "--no-record", "--timeout", "6",
                   "--port", str(port), "--namespace", ns, "--out", str(out))
    keys = KeySpace(ns)
    deadline = time.monotonic() + 60
    while True:  # the launcher opens its router once it has checked the scenario
        try:
            client = zenoh.open(client_config(f"tcp/127.0.0.1:{port}"))
            break
        except zenoh.ZError:
            assert time.monotonic() < deadline, children.log("up")
            time.sleep(0.3)
    with client:
        bus = Bus(client, keys)
        while not bus.alive(keys.alive("sim", "world"), timeout_s=0.5):
            assert time.monotonic() < deadline and children.procs["up"].poll() is None, (
                children.log("up"))
            time.sleep(0.3)
        targets = [(keys.sim_state(), STATE), (keys.sim_events(), EVENT),
                   (keys.robot_status("r1"), STATUS), (keys.robot_plan("r1"), PLAN)]
        sent = _fuzz(client, targets, 40, 70, with_extremes=False, prime=False)
        bus.close()
    code = children.procs["up"].wait(120)
    log = children.log("up")
    assert code in (0, 1) and "Traceback" not in log, log
    assert (out / "metrics.json").exists(), log
    lines = rejection_lines(log, r"rejected \S+: ")
    assert lines > 0 and lines * 5 < sent, lines
