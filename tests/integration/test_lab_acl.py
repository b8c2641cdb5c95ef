"""The secured lab router from ``insetnav lab-config``, run for real on loopback.

A router process started from the generated config (mutual TLS, passwords, ACL with
default deny) and clients opened from the generated client configs: a full lockstep
scenario runs with every agent behind the ACL, and what a robot must not do is refused.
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
from schemas.codec import encode
from schemas.keys import KeySpace
from schemas.messages import EStop, Goal

from .conftest import REPO, Children, read_json
from .lab_fixture import Collect, Lab, running_lab
from .lab_fixture import settle as _settle

pytestmark = pytest.mark.integration

NS = "lab"
ROBOTS = ("tb3_1", "tb3_2")

TWO_ROBOTS = """
name = "lab2"
seed = 7
duration_s = 30
lockstep = true
[world]
bounds = [-1.5, -1.5, 1.5, 1.5]
[[robots]]
id = "tb3_1"
start = [-0.7, 0.0, 0.0]
goal = [0.7, 0.0]
[[robots]]
id = "tb3_2"
start = [0.7, 0.08, 3.14159]
goal = [-0.7, 0.08]
"""


@pytest.fixture(scope="module")
def lab(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Lab]:
    with running_lab(tmp_path_factory.mktemp("lab"), NS, ROBOTS, DEFAULT_LIMITS) as running:
        yield running


def test_lockstep_scenario_runs_with_every_agent_behind_the_acl(lab: Lab, tmp_path: Path):
    scenario = tmp_path / "lab2.toml"
    scenario.write_text(TWO_ROBOTS)
    out = tmp_path / "out"
    keys = KeySpace(NS)
    procs = Children(tmp_path)
    try:
        # goals from the operator role through latched keys, put before any agent exists
        with zenoh.open(lab.config("operator")) as operator:
            pubs = [zenoh.ext.declare_advanced_publisher(
                operator, keys.robot_goal(rid), cache=zenoh.ext.CacheConfig(1),
                publisher_detection=True) for rid in ROBOTS]
            pubs[0].put(encode(Goal(stamp=0.0, x=0.7, y=0.0)))
            pubs[1].put(encode(Goal(stamp=0.0, x=-0.7, y=0.08)))
            common = ["--namespace", NS]
            procs.start("mocap", "mocap", "--source", "sim", "--zenoh-config",
                        str(lab.clients["mocap"]), *common)
            for rid in ROBOTS:
                procs.start(rid, "agent", "--id", rid, "--zenoh-config",
                            str(lab.clients[rid]), *common)
            sim = procs.start("sim", "sim", str(scenario), "--lockstep", "--out", str(out),
                              "--zenoh-config", str(lab.clients["sim"]), *common)
            try:
                sim.wait(90)
            finally:
                for pub in pubs:
                    pub.undeclare()
        logs = "\n".join(procs.log(n) for n in ("sim", "mocap", *ROBOTS))
        assert sim.returncode == 0, logs
        metrics = read_json(out / "world_metrics.json")
        assert metrics["success"] is True, logs
        assert metrics["n_collisions"] == 0
        assert all(row["reached"] for row in metrics["robots"].values())
        assert "starting without agents" not in procs.log("sim")
        # answers came through the ACL (one first frame may go out before the routes are up)
        missed = [line for line in procs.log("sim").splitlines() if "lockstep: no" in line]
        assert len(missed) <= 2, missed
    finally:
        procs.stop_all()


def test_an_agent_reads_only_its_own_scan_and_pose(lab: Lab):
    keys = KeySpace(NS)
    with zenoh.open(lab.config("tb3_1")) as robot, zenoh.open(lab.config("sim")) as sim, \
            zenoh.open(lab.config("mocap")) as mocap:
        own, other, wildcard = Collect(), Collect(), Collect()
        subs = [robot.declare_subscriber(keys.robot_scan("tb3_1"), own),
                robot.declare_subscriber(keys.robot_pose("tb3_1"), own),
                robot.declare_subscriber(keys.robot_scan("tb3_2"), other),
                robot.declare_subscriber(keys.robot_pose("tb3_2"), other),
                robot.declare_subscriber(f"{NS}/robot/*/pose", wildcard),
                robot.declare_subscriber(f"{NS}/**", wildcard)]
        _settle()
        for _ in range(3):
            for rid in ROBOTS:
                sim.put(keys.robot_scan(rid), b"scan")
                mocap.put(keys.robot_pose(rid), b"pose")
            time.sleep(0.1)
        time.sleep(0.5)
        for sub in subs:
            sub.undeclare()
    assert sorted(set(own.keys)) == [keys.robot_pose("tb3_1"), keys.robot_scan("tb3_1")]
    assert other.keys == []
    # a wildcard sees nothing of tb3_2: only what tb3_1's own subscriptions let in
    assert not [k for k in wildcard.keys if "tb3_2" in k], wildcard.keys


def test_an_agent_cannot_publish_another_robots_cmd_vel_or_the_estop(lab: Lab):
    keys = KeySpace(NS)
    with zenoh.open(lab.config("tb3_1")) as robot, zenoh.open(lab.config("sim")) as sim:
        seen = Collect()
        subs = [sim.declare_subscriber(keys.robot_cmd_vel("*"), seen),
                sim.declare_subscriber(keys.estop(), seen)]
        _settle()
        for _ in range(3):
            robot.put(keys.robot_cmd_vel("tb3_1"), b"own")
            robot.put(keys.robot_cmd_vel("tb3_2"), b"forged")
            robot.put(keys.estop(), encode(EStop(stamp=0.0, engaged=False)))
            time.sleep(0.1)
        time.sleep(0.5)
        for sub in subs:
            sub.undeclare()
    assert seen.keys and set(seen.keys) == {keys.robot_cmd_vel("tb3_1")}


def test_an_agent_cannot_claim_another_robots_liveliness(lab: Lab):
    keys = KeySpace(NS)
    with zenoh.open(lab.config("tb3_1")) as robot, zenoh.open(lab.config("sim")) as sim:
        seen = Collect()
        watch = sim.liveliness().declare_subscriber(keys.alive("agent", "*"), seen,
                                                    history=True)
        tokens = [robot.liveliness().declare_token(keys.alive("agent", rid)) for rid in ROBOTS]
        time.sleep(1.5)
        for token in tokens:
            token.undeclare()
        watch.undeclare()
    assert keys.alive("agent", "tb3_1") in seen.keys
    assert keys.alive("agent", "tb3_2") not in seen.keys


def test_the_operators_latched_estop_reaches_an_agent_through_the_acl(lab: Lab):
    keys = KeySpace(NS)
    got: list[bytes] = []
    cmd = [sys.executable, "-m", "deploy.cli", "stop", "--all", "--namespace", NS,
           "--zenoh-config", str(lab.clients["operator"])]
    stopper = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        time.sleep(0.6)  # the stop command's latched publisher is up; the agent joins late
        with zenoh.open(lab.config("tb3_1")) as robot:
            sub = zenoh.ext.declare_advanced_subscriber(
                robot, keys.estop(), lambda s: got.append(s.payload.to_bytes()),
                history=zenoh.ext.HistoryConfig(detect_late_publishers=True, max_samples=1))
            deadline = time.monotonic() + 30  # a loaded machine is slow, not lost
            while not got and time.monotonic() < deadline:
                time.sleep(0.05)
            sub.undeclare()
    finally:
        output = stopper.communicate(timeout=30)[0].decode()
    assert stopper.returncode == 0, output
    assert got and got[0] == got[-1], output


def _no_tls_identity(body: dict) -> None:
    tls = body["transport"]["link"]["tls"]
    del tls["connect_certificate"], tls["connect_private_key"]


def _wrong_password(body: dict) -> None:
    body["transport"]["auth"]["usrpwd"]["password"] = "not-the-password"


@pytest.mark.parametrize("edit", [_no_tls_identity, _wrong_password],
                         ids=["no-certificate", "wrong-password"])
def test_a_client_without_its_credentials_is_refused(lab: Lab, edit):
    config = lab.edited("tb3_1", edit)
    config.insert_json5("transport/link/tx/lease", "2000")
    with pytest.raises(zenoh.ZError):
        zenoh.open(config).close()
    with zenoh.open(lab.config("tb3_1")) as session:  # the unedited config still gets in
        assert str(session.zid())


def test_a_password_with_the_certificate_of_another_user_matches_no_subject(lab: Lab):
    keys = KeySpace(NS)

    def wear_tb3_2s_certificate(body: dict) -> None:
        tls = body["transport"]["link"]["tls"]
        other = lab.clients["tb3_2"].parent
        tls["connect_certificate"] = str(other / "cert.pem")
        tls["connect_private_key"] = str(other / "key.pem")

    with zenoh.open(lab.edited("tb3_1", wear_tb3_2s_certificate)) as mixed, \
            zenoh.open(lab.config("sim")) as sim:
        seen = Collect()
        sub = mixed.declare_subscriber(keys.robot_scan("tb3_1"), seen)
        sub2 = mixed.declare_subscriber(keys.robot_scan("tb3_2"), seen)
        _settle()
        for rid in ROBOTS:
            sim.put(keys.robot_scan(rid), b"scan")
        time.sleep(0.5)
        sub.undeclare()
        sub2.undeclare()
    assert seen.keys == []


def test_netns_check_runs_a_scenario_across_network_namespaces(tmp_path: Path):
    result = subprocess.run(["bash", str(REPO / "deploy/netns_check.sh"), str(tmp_path)],
                            cwd=REPO, capture_output=True, text=True, timeout=120,
                            env={"PATH": "/usr/sbin:/usr/bin:/sbin:/bin",
                                 "PYTHON": sys.executable})
    if result.returncode == 77:
        pytest.skip(result.stdout.strip())  # the script says why (no ip netns here)
    assert result.returncode == 0, result.stdout + result.stderr + "".join(
        p.read_text() for p in tmp_path.glob("*.log"))
    assert "PASS" in result.stdout
    assert read_json(tmp_path / "run" / "world_metrics.json")["success"] is True
