"""The runtime end to end: real agent, sim_world and mocap_bridge processes over zenoh."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
import zenoh

from schemas.bus import Bus, Inbox
from schemas.codec import encode
from schemas.connect import free_port
from schemas.keys import KeySpace
from schemas.messages import AgentStatus, Goal, Pose2D, Twist2D, WorldState

from .conftest import REPO, client_config

pytestmark = pytest.mark.integration

THREE_ROBOTS = """
name = "three"
seed = 3
duration_s = 40
lockstep = true
[world]
bounds = [-1.6, -1.6, 1.6, 1.6]
[sensor]
noise_std = 0.005
[[robots]]
id = "r1"
start = [-0.8, 0.0, 0.0]
goal = [0.8, 0.0]
[[robots]]
id = "r2"
start = [0.8, 0.1, 3.14159]
goal = [-0.8, 0.1]
[[robots]]
id = "r3"
start = [0.0, -0.8, 1.5708]
goal = [0.0, 0.8]
"""


def _up(args: list[str], timeout_s: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "deploy.cli", "up", *args], cwd=REPO,
                          capture_output=True, text=True, timeout=timeout_s)


def _trajectories(run_dir: Path) -> list[tuple[str, ...]]:
    with (run_dir / "trajectories.csv").open() as f:
        return [tuple(row) for row in csv.reader(f)]


def test_three_agents_in_lockstep_arrive_and_reproduce_exactly(tmp_path: Path):
    scenario = tmp_path / "three.toml"
    scenario.write_text(THREE_ROBOTS)
    runs = []
    for name in ("a", "b"):
        out = tmp_path / name
        result = _up([str(scenario), "--headless", "--no-record", "--out", str(out),
                      "--port", str(free_port())])
        assert result.returncode == 0, result.stdout + result.stderr
        metrics = json.loads((out / "metrics.json").read_text())
        assert metrics["success"] is True
        assert metrics["n_collisions"] == 0
        assert all(r["reached"] for r in metrics["robots"].values())
        assert metrics["planner"]["plans"] > 10
        runs.append(_trajectories(out))
    assert len(runs[0]) > 100
    assert runs[0] == runs[1]  # same seed, same trajectories, to the last digit written


def test_swap8_lockstep_run_exits_zero_with_valid_metrics(tmp_path: Path):
    out = tmp_path / "swap8"
    result = _up([str(REPO / "deploy/scenarios/swap8.toml"), "--headless", "--lockstep",
                  "--out", str(out), "--port", str(free_port())], timeout_s=600)
    assert result.returncode == 0, result.stdout + result.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    expected = {"scenario", "seed", "success", "makespan_s", "n_collisions", "collisions",
                "min_clearance_m", "robots", "planner", "messages"}
    assert expected <= set(metrics)
    assert metrics["scenario"] == "swap8" and metrics["success"] is True
    assert set(metrics["robots"]) == {f"r{i}" for i in range(1, 9)}
    for row in metrics["robots"].values():
        assert {"reached", "time_to_goal_s", "path_length_m", "mean_curvature",
                "min_clearance_m"} <= set(row)
        assert row["reached"] and row["path_length_m"] > 3.5  # at least the 4 m diameter, roughly
    assert metrics["min_clearance_m"] >= 0.0
    assert set(metrics["planner"]) == {"plans", "compute_ms_median", "compute_ms_p99",
                                       "deadline_misses", "stops_towards_people"}
    assert isinstance(metrics["planner"]["stops_towards_people"], int)
    assert (out / "logs" / "agent_r1.log").exists()
    # recorded by default, and the figures made from the recording
    assert (out / "run.mcap").stat().st_size > 100_000
    for figure in ("trajectories.png", "trajectories_xyt.png", "clearance.png", "planner.png"):
        assert (out / figure).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", figure


def _wait_status(bus: Bus, robot_id: str, timeout_s: float) -> AgentStatus | None:
    inbox = Inbox()
    bus.subscribe(inbox, bus.keys.robot_status(robot_id), AgentStatus, "status")
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        inbox.wait(0.2)
        for item in inbox.drain():
            if isinstance(item.msg, AgentStatus) and item.msg.goal_x is not None:
                return item.msg
    return None


def test_goal_put_before_the_agent_starts_is_received(router, children):
    endpoint, _ = router
    keys = KeySpace("late")
    with zenoh.open(client_config(endpoint)) as session:
        bus = Bus(session, keys)
        bus.latched_publisher(keys.robot_goal("r7"), Goal).put(Goal(stamp=0.0, x=1.5, y=-0.5))
        time.sleep(0.5)
        children.start("agent", "agent", "--id", "r7", "--connect", endpoint,
                       "--namespace", "late")
        status = _wait_status(bus, "r7", timeout_s=30)
        bus.close()
    assert status is not None, children.log("agent")
    assert (status.goal_x, status.goal_y) == (1.5, -0.5)
    assert status.state == "waiting"  # a goal but no pose/scan yet: it must not move


def _declarations(router_session: zenoh.Session) -> dict[str, list[str]]:
    """client zid -> the keys it declared (subscribers, publishers, queryables, tokens)."""
    out: dict[str, list[str]] = {}
    zid = str(router_session.zid())
    for kind in ("subscriber", "publisher", "queryable", "token"):
        for reply in router_session.get(f"@/{zid}/router/{kind}/**"):
            if reply.ok is None:
                continue
            key = str(reply.ok.key_expr).split(f"/router/{kind}/", 1)[1]
            info = json.loads(reply.ok.payload.to_string())
            for client in info.get("clients", []):
                out.setdefault(client, []).append(f"{kind}:{key}")
    return out


def test_agents_declare_nothing_outside_their_own_keys(router, children):
    endpoint, session = router
    ns = "acl"
    ids = ["r1", "r2"]
    for rid in ids:
        children.start(rid, "agent", "--id", rid, "--connect", endpoint, "--namespace", ns,
                       "--goal", "1", "1")
    zids: dict[str, str] = {}
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline and len(zids) < len(ids):
        time.sleep(0.3)
        for rid in ids:
            for line in children.log(rid).splitlines():
                if "(zid " in line:
                    zids[rid] = line.rsplit("(zid ", 1)[1].rstrip(")")
    assert len(zids) == len(ids), [children.log(r) for r in ids]
    time.sleep(1.0)
    declared = _declarations(session)
    for rid in ids:
        keys = declared.get(zids[rid], [])
        assert any(k.endswith(f"{ns}/robot/{rid}/scan") for k in keys), keys
        assert any(k.startswith("publisher:") for k in keys), keys
        for entry in keys:
            key = entry.split(":", 1)[1]
            allowed = (key.startswith(f"{ns}/robot/{rid}/") or key == f"{ns}/estop"
                       or key.startswith(f"{ns}/estop/") or key == f"{ns}/alive/agent/{rid}")
            assert allowed, f"{rid} declared {entry}"


def test_killing_one_agent_stops_its_robot_and_the_others_go_on(tmp_path, router, children):
    endpoint, session = router
    ns = "kill"
    scenario = tmp_path / "two.toml"
    scenario.write_text("""
name = "two"
duration_s = 60
[world]
bounds = [-3.0, -3.0, 3.0, 3.0]
[[robots]]
id = "r1"
start = [-2.0, -1.0, 0.0]
goal = [2.0, -1.0]
[[robots]]
id = "r2"
start = [-2.0, 1.0, 0.0]
goal = [2.0, 1.0]
""")
    common = ["--connect", endpoint, "--namespace", ns]
    children.start("mocap", "mocap", "--source", "sim", *common)
    for rid, y in (("r1", -1.0), ("r2", 1.0)):
        children.start(rid, "agent", "--id", rid, "--goal", "2.0", str(y), *common)
    children.start("sim", "sim", str(scenario), *common)
    bus = Bus(session, KeySpace(ns))
    inbox = Inbox()
    bus.subscribe(inbox, bus.keys.sim_state(), WorldState, "state")

    def states(until: float) -> list[tuple[float, dict[str, tuple[float, float]]]]:
        """(sim time, {id: (speed, x)}) of every WorldState until the wall time ``until``."""
        seen = []
        while time.monotonic() < until:
            inbox.wait(0.1)
            for item in inbox.drain():
                if isinstance(item.msg, WorldState):
                    seen.append((item.msg.stamp, {b.id: (b.v, b.x) for b in item.msg.bodies}))
        return seen

    # kill r1 as soon as both drive (within 25 s): the 4 m trips take ~20 s at full speed,
    # so waiting out a fixed window could find r2 arrived, with nothing left to go on with
    deadline = time.monotonic() + 25
    moving = False
    while not moving and time.monotonic() < deadline:
        moving = any(s["r1"][0] > 0.05 and s["r2"][0] > 0.05
                     for _, s in states(time.monotonic() + 0.5))
    assert moving, children.log("sim") + children.log("r1")
    children.kill("r1")
    after = states(time.monotonic() + 3.0)
    killed_at = after[0][0]
    command_timeout = 0.5
    late = [s for t, s in after if t > killed_at + command_timeout + 0.1]
    assert late and all(s["r1"][0] == 0.0 for s in late), after
    # r1 stands still; r2 keeps driving towards its goal
    assert late[-1]["r1"][1] == late[0]["r1"][1]
    assert late[-1]["r2"][1] > late[0]["r2"][1] + 0.05, late
    bus.close()


def test_garbage_on_an_agents_keys_is_counted_and_never_moves_it(router, children):
    endpoint, session = router
    keys = KeySpace("fuzz")
    children.start("agent", "agent", "--id", "r1", "--goal", "1", "0", "--connect", endpoint,
                   "--namespace", "fuzz")
    bus = Bus(session, keys)
    inbox = Inbox()
    bus.subscribe(inbox, keys.robot_cmd_vel("r1"), Twist2D, "cmd", keep_every=1000)
    bus.subscribe(inbox, keys.robot_status("r1"), AgentStatus, "status")
    assert _wait_status(bus, "r1", timeout_s=30) is not None, children.log("agent")
    garbage = [b"", b"\x00" * 7, b"\xc1\xc1", encode(Goal(stamp=0.0, x=0.0, y=0.0)),
               encode(Pose2D(stamp=1.0, x=0.0, y=0.0, yaw=0.0))[:-2]]
    for i in range(40):
        session.put(keys.robot_scan("r1"), garbage[i % len(garbage)])
        session.put(keys.robot_pose("r1"), encode(Pose2D(stamp=1.0 + 0.01 * i, x=0.0, y=0.0,
                                                         yaw=0.0)))
        time.sleep(0.01)
    status = None
    commands: list[Twist2D] = []
    deadline = time.monotonic() + 30  # a loaded machine is slow, not lost
    while time.monotonic() < deadline:
        inbox.wait(0.2)
        for item in inbox.drain():
            if isinstance(item.msg, Twist2D):
                commands.append(item.msg)
            elif isinstance(item.msg, AgentStatus) and item.msg.rejected:
                status = item.msg
        if status is not None and sum(status.rejected.values()) >= 5:
            break
    bus.close()
    assert status is not None
    assert {"scan/malformed", "scan/wrong_type"} <= set(status.rejected), status.rejected
    assert commands and all(c.v == 0.0 and c.omega == 0.0 for c in commands)
