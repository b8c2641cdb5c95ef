"""Security behind the real lab router: who gets in, who may command or stop a robot, who
reads its sensors, and floods of a robot's input keys.

Already in ``test_lab_acl.py`` (not repeated here): a client with no certificate or a wrong
password is refused; a robot cannot put another robot's ``cmd_vel`` or a plain put on
``NS/estop``; a robot does not receive another robot's scan or pose (also not through
wildcards); a robot cannot claim another's liveliness. Added here: clients with no
credentials at all, a certificate only, another user's password, an unknown user, plain
TCP; every role but a robot's own agent putting its ``cmd_vel``; the real latched e-stop
(``insetnav stop``) from every role but the operator, engaging and releasing; every role
but the robot's agent and the operator reading its scan and pose; and floods.
"""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import zenoh
import zenoh.ext

from deploy.lab.config import DEFAULT_LIMITS
from schemas.bus import Bus
from schemas.codec import decode, encode
from schemas.keys import KeySpace
from schemas.messages import EStop, LaserScan, Pose2D, Twist2D

from .conftest import REPO, Children, read_json
from .flooder import STALE_STAMP, flood_report, start_flood
from .ground_truth import Tally, Truth, cpu_seconds
from .lab_fixture import Collect, Lab, running_lab, settle

pytestmark = pytest.mark.integration

NS = "sec"
ROBOTS = ("tb3_1", "tb3_2")
KEYS = KeySpace(NS)
#: ms: a refused client gives up after this (the router is on loopback: a client it
#: accepts is in within a few ms, see the unedited control in each test)
REFUSED_TIMEOUT_MS = 1500


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Lab]:
    with running_lab(tmp_path_factory.mktemp("seclab"), NS, ROBOTS, DEFAULT_LIMITS,
                     humans=("h1",)) as running:
        yield running


def _password(lab: Lab, user: str) -> str:
    for line in (lab.root / "cfg" / "users.txt").read_text().splitlines():
        name, _, password = line.partition(":")
        if name == user:
            return password
    raise KeyError(user)


def _no_credentials(lab: Lab):
    def edit(body: dict) -> None:
        tls = body["transport"]["link"]["tls"]
        del tls["connect_certificate"], tls["connect_private_key"]
        del body["transport"]["auth"]
    return edit


def _certificate_only(lab: Lab):
    def edit(body: dict) -> None:
        del body["transport"]["auth"]
    return edit


def _another_users_password(lab: Lab):
    def edit(body: dict) -> None:
        body["transport"]["auth"]["usrpwd"]["password"] = _password(lab, "tb3_2")
    return edit


def _unknown_user(lab: Lab):
    def edit(body: dict) -> None:
        body["transport"]["auth"]["usrpwd"] = {"user": "intruder",
                                               "password": _password(lab, "tb3_1")}
    return edit


def _plain_tcp(lab: Lab):
    def edit(body: dict) -> None:
        body["connect"]["endpoints"] = [f"tcp/127.0.0.1:{lab.port}"]
        body["transport"]["link"]["protocols"] = ["tcp"]
    return edit


@pytest.mark.parametrize("edit", [_no_credentials, _certificate_only, _another_users_password,
                                  _unknown_user, _plain_tcp],
                         ids=["no-credentials", "certificate-only", "another-users-password",
                              "unknown-user", "plain-tcp"])
def test_a_client_without_valid_credentials_is_refused(lab: Lab, edit):
    with pytest.raises(zenoh.ZError):
        zenoh.open(lab.edited("tb3_1", edit(lab), REFUSED_TIMEOUT_MS)).close()
    started = time.monotonic()
    with zenoh.open(lab.config("tb3_1")) as session:  # the unedited config gets in, fast
        assert str(session.zid())
    assert time.monotonic() - started < REFUSED_TIMEOUT_MS / 1e3


def test_no_role_but_a_robots_own_agent_can_command_it(lab: Lab):
    target = KEYS.robot_cmd_vel("tb3_1")
    roles = ("tb3_1", "tb3_2", "tb3_1-ros2", "tb3_2-ros2", "mocap", "operator", "human-h1")
    seen: list[tuple[str, str]] = []

    def on_sample(sample: zenoh.Sample) -> None:
        msg = decode(sample.payload.to_bytes(), Twist2D)
        seen.append((str(sample.key_expr), msg.frame_id))

    with zenoh.open(lab.config("sim")) as sim:
        sub = sim.declare_subscriber(KEYS.robot_cmd_vel("*"), on_sample)
        sessions = {role: zenoh.open(lab.config(role)) for role in roles}
        try:
            settle()
            for _ in range(3):
                for role, session in sessions.items():
                    session.put(target, encode(Twist2D(stamp=1.0, v=0.2, omega=0.0,
                                                       frame_id=role)))
                time.sleep(0.1)
            time.sleep(0.5)
        finally:
            for session in sessions.values():
                session.close()
            sub.undeclare()
    assert seen and set(seen) == {(target, "tb3_1")}, seen


def _stop(lab: Lab, user: str, *what: str) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "deploy.cli", "stop", *what, "--reason", user, "--namespace", NS,
         "--zenoh-config", str(lab.clients[user])],
        cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def test_only_the_operator_can_engage_or_release_an_e_stop(lab: Lab):
    got: list[tuple[str, str, bool]] = []

    def on_sample(sample: zenoh.Sample) -> None:
        msg = decode(sample.payload.to_bytes(), EStop)
        got.append((str(sample.key_expr), msg.reason, msg.engaged))

    history = zenoh.ext.HistoryConfig(detect_late_publishers=True, max_samples=1)
    # the latched e-stop exactly as `insetnav stop` writes it, from every other role
    forged = [("tb3_1", KEYS.estop(), False), ("tb3_1", KEYS.robot_estop("tb3_1"), False),
              ("tb3_2", KEYS.robot_estop("tb3_1"), True), ("tb3_2", KEYS.estop(), True),
              ("sim", KEYS.estop(), False), ("mocap", KEYS.robot_estop("tb3_1"), True),
              ("human-h1", KEYS.estop(), True), ("tb3_1-ros2", KEYS.estop(), False)]
    with zenoh.open(lab.config("tb3_1")) as robot, zenoh.open(lab.config("sim")) as sim:
        # what an agent and the sim hear (the agent: the fleet's and its own e-stop)
        subs = [zenoh.ext.declare_advanced_subscriber(session, key, on_sample, history=history)
                for session, key in ((robot, KEYS.estop()), (robot, KEYS.robot_estop("tb3_1")),
                                     (sim, KEYS.estop()), (sim, KEYS.robot_estop("*")))]
        try:
            real = _stop(lab, "tb3_2", "--all")  # and the command itself, with a robot's files
            for user, key, engaged in forged:
                with zenoh.open(lab.config(user)) as session:
                    bus = Bus(session, KEYS)
                    bus.latched_publisher(key, EStop).put(
                        EStop(stamp=1.0, engaged=engaged, reason=user))
                    time.sleep(0.3)  # long enough for a subscriber's history query
                    bus.close()
            output = real.communicate(timeout=60)[0]
            time.sleep(0.5)
            denied = list(got)
            control = _stop(lab, "operator", "tb3_1")
            control_output = control.communicate(timeout=60)[0]
            deadline = time.monotonic() + 30  # a loaded machine is slow, not lost
            while len(got) < 2 and time.monotonic() < deadline:
                time.sleep(0.05)
        finally:
            for sub in subs:
                sub.undeclare()
    assert real.returncode == 0, output  # it cannot tell that the router dropped its stop
    assert denied == [], denied
    assert control.returncode == 0, control_output
    # the robot and the sim both got the operator's stop
    assert sorted(got) == [(KEYS.robot_estop("tb3_1"), "operator", True)] * 2, got


def test_no_role_but_a_robots_agent_and_the_operator_reads_its_scan_or_pose(lab: Lab):
    readers = ("tb3_1", "operator", "tb3_2", "tb3_1-ros2", "tb3_2-ros2", "mocap", "human-h1")
    got = {role: Collect() for role in readers}
    with zenoh.open(lab.config("sim")) as sim, zenoh.open(lab.config("mocap")) as mocap:
        sessions = {role: zenoh.open(lab.config(role)) for role in readers}
        try:
            subs = [s.declare_subscriber(key, got[role]) for role, s in sessions.items()
                    for key in (KEYS.robot_scan("tb3_1"), KEYS.robot_pose("tb3_1"))]
            settle()
            for _ in range(3):
                sim.put(KEYS.robot_scan("tb3_1"), b"scan")
                mocap.put(KEYS.robot_pose("tb3_1"), b"pose")
                time.sleep(0.1)
            time.sleep(0.5)
            for sub in subs:
                sub.undeclare()
        finally:
            for session in sessions.values():
                session.close()
    readable = {role for role, c in got.items() if c.keys}
    assert readable == {"tb3_1", "operator"}, {r: c.keys for r, c in got.items()}
    assert set(got["tb3_1"].keys) == {KEYS.robot_scan("tb3_1"), KEYS.robot_pose("tb3_1")}


def test_the_router_caps_a_flood_of_a_robots_scan_and_pose(lab: Lab):
    seconds = 3.0
    scan, pose = Tally(LaserScan, STALE_STAMP), Tally(Pose2D, STALE_STAMP)
    state_count = Collect()
    with zenoh.open(lab.config("tb3_1")) as robot, zenoh.open(lab.config("operator")) as op:
        subs = [robot.declare_subscriber(KEYS.robot_scan("tb3_1"), scan),
                robot.declare_subscriber(KEYS.robot_pose("tb3_1"), pose),
                op.declare_subscriber(KEYS.sim_state(), state_count)]
        settle()
        flood = start_flood(lab.clients, seconds, ("sim", KEYS.robot_scan("tb3_1"), "mixed-scan"),
                       ("mocap", KEYS.robot_pose("tb3_1"), "mixed-pose"),
                       ("sim", KEYS.sim_state(), "garbage"))  # no cap on this key
        report = flood_report(flood)
        time.sleep(0.3)
        # sizes: a payload over the scan size limit is dropped, one under it passes
        with zenoh.open(lab.config("sim")) as sim:
            time.sleep(0.3)
            before = sum(scan.snapshot().values())
            sim.put(KEYS.robot_scan("tb3_1"), b"\x00" * (DEFAULT_LIMITS.scan_bytes + 1))
            time.sleep(0.3)
            over = sum(scan.snapshot().values()) - before
            sim.put(KEYS.robot_scan("tb3_1"), b"\x00" * (DEFAULT_LIMITS.scan_bytes // 2))
            time.sleep(0.3)
            under = sum(scan.snapshot().values()) - before - over
        for sub in subs:
            sub.undeclare()
    elapsed = report["seconds"]
    scan_hz = sum(scan.counts.values()) / elapsed
    pose_hz = sum(pose.counts.values()) / elapsed
    state_hz = len(state_count.keys) / elapsed
    print(f"\nflood {report['rate_hz']:.0f} puts/s over 3 keys for {elapsed:.1f} s; reaching a "
          f"robot link: scan {scan_hz:.0f} Hz (cap {DEFAULT_LIMITS.scan_hz:g}), pose "
          f"{pose_hz:.0f} Hz (cap {DEFAULT_LIMITS.pose_hz:g}); uncapped NS/sim/state "
          f"{state_hz:.0f} Hz")
    # at most one sample per 1/cap on each link (+1 for the window the flood starts in)
    assert sum(scan.counts.values()) <= DEFAULT_LIMITS.scan_hz * elapsed + 1
    assert sum(pose.counts.values()) <= DEFAULT_LIMITS.pose_hz * elapsed + 1
    assert scan_hz > 0.5 * DEFAULT_LIMITS.scan_hz  # the cap, not something else, binds
    assert state_hz > 2 * DEFAULT_LIMITS.scan_hz  # an uncapped key: the flood gets through
    assert (over, under) == (0, 1)


SCENARIO = """
name = "flood"
seed = 3
duration_s = 90
[world]
bounds = [-1.5, -1.5, 1.5, 1.5]
[[robots]]
id = "tb3_1"
start = [-1.0, -0.4, 0.0]
goal = [1.0, -0.4]
[[robots]]
id = "tb3_2"
start = [-1.0, 0.4, 0.0]
goal = [1.0, 0.4]
"""


def test_agents_keep_working_while_a_denied_and_a_compromised_client_flood_their_keys(
        lab: Lab, tmp_path: Path):
    scenario = tmp_path / "flood.toml"
    scenario.write_text(SCENARIO)
    out = tmp_path / "run"
    procs = Children(tmp_path)
    common = ["--namespace", NS]
    flood_s = 4.0
    try:
        procs.start("mocap", "mocap", "--source", "sim", "--zenoh-config",
                    str(lab.clients["mocap"]), *common)
        for rid, y in zip(ROBOTS, (-0.4, 0.4), strict=True):
            procs.start(rid, "agent", "--id", rid, "--goal", "1.0", str(y), "--zenoh-config",
                        str(lab.clients[rid]), *common)
        procs.start("sim", "sim", str(scenario), "--out", str(out), "--zenoh-config",
                    str(lab.clients["sim"]), *common)
        with zenoh.open(lab.config("operator")) as op, zenoh.open(lab.config("tb3_1")) as me:
            truth = Truth(Bus(op, KEYS), ROBOTS)
            # what reaches a tb3_1 link, counted like the agent would see it
            scan, pose = Tally(LaserScan, STALE_STAMP), Tally(Pose2D, STALE_STAMP)
            taps = [me.declare_subscriber(KEYS.robot_scan("tb3_1"), scan),
                    me.declare_subscriber(KEYS.robot_pose("tb3_1"), pose)]
            assert truth.until(lambda: truth.moving("tb3_1") and truth.moving("tb3_2"), 40), \
                "\n".join(procs.log(n) for n in procs.procs)
            agent_pid = procs.procs["tb3_1"].pid
            quiet = (time.monotonic(), cpu_seconds(agent_pid))
            truth.during(2.0)
            baseline_cpu = (cpu_seconds(agent_pid) - quiet[1]) / (time.monotonic() - quiet[0])
            phases: dict[str, dict] = {}
            for name, targets in (
                    ("denied", [("tb3_2", KEYS.robot_scan("tb3_1"), "mixed-scan"),
                                ("tb3_2", KEYS.robot_pose("tb3_1"), "mixed-pose")]),
                    ("compromised", [("sim", KEYS.robot_scan("tb3_1"), "mixed-scan"),
                                     ("mocap", KEYS.robot_pose("tb3_1"), "mixed-pose")])):
                before = (scan.snapshot(), pose.snapshot(), cpu_seconds(agent_pid))
                flood = start_flood(lab.clients, flood_s, *targets)
                started = time.monotonic()
                truth.until(lambda f=flood: f.poll() is not None, flood_s + 30)
                report = flood_report(flood)
                wall = time.monotonic() - started
                phases[name] = {
                    "report": report, "start": started, "end": started + wall,
                    "cpu": (cpu_seconds(agent_pid) - before[2]) / wall,
                    "scan": scan.snapshot() - before[0], "pose": pose.snapshot() - before[1]}
                truth.during(1.0)
            for tap in taps:
                tap.undeclare()
            sim = procs.procs["sim"]
            truth.until(lambda: sim.poll() is not None, 60)
        logs = "\n".join(procs.log(n)[-2000:] for n in procs.procs)
        assert sim.returncode == 0, logs
        metrics = read_json(out / "world_metrics.json")
    finally:
        procs.stop_all()
    assert metrics["success"] is True and metrics["n_collisions"] == 0, (metrics, logs)
    assert all(row["reached"] for row in metrics["robots"].values())

    denied, hit = phases["denied"], phases["compromised"]
    # the denied attacker: nothing of its flood reaches the robot, which drives on
    assert denied["scan"]["garbage"] + denied["scan"]["stale"] == 0, denied
    assert denied["pose"]["garbage"] + denied["pose"]["stale"] == 0, denied
    during = [truth.bodies(s)["tb3_1"][2] for s in truth.states
              if denied["start"] < s.wall < denied["end"]]
    assert during and max(during) > 0.05, during
    statuses = [s.msg for s in truth.statuses if denied["start"] < s.wall < denied["end"] + 1
                and s.key == KEYS.robot_status("tb3_1")]
    assert statuses and all(s.state != "stale" for s in statuses), statuses  # type: ignore
    # the compromised one: capped at the router, and never a move on its input
    for kind, cap in (("scan", DEFAULT_LIMITS.scan_hz), ("pose", DEFAULT_LIMITS.pose_hz)):
        assert sum(hit[kind].values()) <= cap * hit["report"]["seconds"] * 1.05 + 2, hit
        assert hit[kind]["garbage"] + hit[kind]["stale"] > 0, hit  # the flood did arrive
    answered_stale = [c.msg for c in truth.commands_of("tb3_1")
                      if c.msg.answers_stamp == STALE_STAMP]  # type: ignore[attr-defined]
    assert answered_stale, "the agent never answered a stale pose"
    assert all((c.v, c.omega) == (0.0, 0.0) for c in answered_stale)
    # and it counted what it threw away, by reason
    rejected = truth.statuses_of("tb3_1")[-1].rejected
    for reason in ("scan/malformed", "pose/malformed", "pose/out_of_order"):
        assert rejected.get(reason, 0) > 0, rejected
    for name, phase in phases.items():
        reach = {k: dict(phase[k]) for k in ("scan", "pose")}
        speeds = [truth.bodies(s)["tb3_1"][2] for s in truth.states
                  if phase["start"] < s.wall < phase["end"]]
        still = sum(v == 0.0 for v in speeds) / max(1, len(speeds))
        print(f"\n{name} flood: {phase['report']['rate_hz']:.0f} puts/s for "
              f"{phase['report']['seconds']:.1f} s; reaching a tb3_1 link "
              f"{reach}; agent CPU {100 * phase['cpu']:.0f}% of a core; tb3_1 mean speed "
              f"{sum(speeds) / max(1, len(speeds)):.3f} m/s, standing {100 * still:.0f}%")
    print(f"tb3_1 rejected: {rejected}")
    print(f"agent CPU before the floods {100 * baseline_cpu:.0f}% of a core; "
          f"run: success {metrics['success']}, makespan {metrics['makespan_s']} s, "
          f"{len(answered_stale)} answers to stale poses, all zero")
