"""Process faults driven by the test, in real time over loopback zenoh, judged by ground truth.

An agent killed with SIGKILL and restarted, the router killed and restarted on the same
port, sim_world killed, and people joining and leaving twenty times: the robots stop (by
the sim's command timeout) or hold, every process comes back, the run completes. A
process started before its router waits for it, and a signal still ends it. Bounds
are derived from the scenario's ``[sim]`` table and the agent's parameters, with slack
for a loaded two-core machine; each test prints what it measured.
"""

from __future__ import annotations

import csv
import signal
import time
from pathlib import Path

import pytest
import zenoh

from agent.params import NavigatorParams
from schemas.bus import Bus
from schemas.connect import RETRY, free_port
from schemas.keys import KeySpace
from schemas.lifecycle import STUCK_EXIT_S
from schemas.messages import Twist2D
from schemas.scenario import Scenario, load_scenario
from sim_world.people.membership import RECONNECT_GRACE_S

from .conftest import Children, client_config, read_json
from .ground_truth import Truth
from .lab_fixture import wait_listening

pytestmark = pytest.mark.integration

ROBOTS = ("r1", "r2")
#: s: a process of ours starts (imports, session) within this on a loaded machine
STARTUP_S = 20.0
#: s: scheduling slack on a loaded two-core machine, added to every derived bound
SLACK_S = 0.35


def _scenario(tmp_path: Path, name: str, half_m: float = 1.0,
              duration_s: float = 60.0) -> tuple[Path, Scenario]:
    """Two robots side by side, each driving ``2 * half_m`` east in a 4 m room."""
    text = f"""
name = "{name}"
seed = 11
duration_s = {duration_s}
[world]
bounds = [-2.0, -2.0, 2.0, 2.0]
[[robots]]
id = "r1"
start = [{-half_m}, -0.6, 0.0]
goal = [{half_m}, -0.6]
[[robots]]
id = "r2"
start = [{-half_m}, 0.6, 0.0]
goal = [{half_m}, 0.6]
"""
    path = tmp_path / f"{name}.toml"
    path.write_text(text)
    return path, load_scenario(path)


def _agent(children: Children, name: str, scenario: Scenario, rid: str, common: list[str],
           params: Path | None = None) -> None:
    gx, gy = next(r.goal for r in scenario.robots if r.id == rid)
    extra = ["--params", str(params)] if params is not None else []
    children.start(name, "agent", "--id", rid, "--goal", str(gx), str(gy), *extra, *common)


def _start(children: Children, path: Path, scenario: Scenario, out: Path, common: list[str],
           params: Path | None = None) -> None:
    children.start("mocap", "mocap", "--source", "sim", *common)
    for rid in ROBOTS:
        _agent(children, rid, scenario, rid, common, params)
    children.start("sim", "sim", str(path), "--out", str(out), *common)


def _logs(children: Children) -> str:
    return "\n".join(f"--- {n}\n{children.log(n)[-3000:]}" for n in children.procs)


def _finished(children: Children, out: Path, timeout_s: float) -> dict:
    sim = children.procs["sim"]
    sim.wait(timeout_s)
    assert sim.returncode == 0, _logs(children)
    metrics = read_json(out / "world_metrics.json")
    assert metrics["success"] is True, (metrics, _logs(children))
    assert metrics["n_collisions"] == 0
    assert all(metrics["robots"][rid]["reached"] for rid in ROBOTS)
    return metrics


def _stop_bound(scenario: Scenario) -> float:
    """Sim seconds within which a robot with no fresh command must stand: the command
    timeout, one physics step to apply it, one state period to be seen."""
    sim = scenario.sim
    return sim.command_timeout_s + 1.0 / sim.physics_hz + 1.0 / sim.state_hz


def _rows(path: Path) -> list[tuple[float, str, float, float]]:
    with path.open() as f:
        return [(float(r["t"]), r["id"], float(r["x"]), float(r["y"]))
                for r in csv.DictReader(f)]


def test_an_agent_killed_mid_run_stops_its_robot_then_resumes_and_arrives(
        tmp_path, router, children):
    endpoint, session = router
    path, scenario = _scenario(tmp_path, "kill_agent")
    out = tmp_path / "run"
    common = ["--connect", endpoint, "--namespace", "pf1"]
    _start(children, path, scenario, out, common)
    truth = Truth(Bus(session, KeySpace("pf1")), list(ROBOTS), commands=False)
    # mid-run: r1 drives and is a quarter of the way along
    assert truth.until(lambda: truth.moving("r1") and truth.bodies(truth.states[-1])
                       ["r1"][0] > -0.5, STARTUP_S + 15), _logs(children)
    killed_wall = time.monotonic()
    killed_sim = truth.sim_t()
    children.kill("r1")
    truth.during(_stop_bound(scenario) + 1.5)
    after = [s for s in truth.states if s.wall > killed_wall]
    stopped = [s for s in after if truth.bodies(s)["r1"][2] == 0.0]
    assert stopped, "r1 never stopped after its agent was killed"
    latency = stopped[0].msg.stamp - killed_sim  # type: ignore[attr-defined]
    assert latency <= _stop_bound(scenario) + SLACK_S, latency
    # and it stays stopped while its agent is gone; r2 drives on
    late = [s for s in after if s.msg.stamp > killed_sim + _stop_bound(scenario) + SLACK_S]
    assert late and all(truth.bodies(s)["r1"][2] == 0.0 for s in late)
    assert truth.bodies(late[-1])["r2"][0] > truth.bodies(after[0])["r2"][0]
    restarted = time.monotonic()
    _agent(children, "r1_again", scenario, "r1", common)
    assert truth.until(lambda: truth.moving("r1", after_wall=restarted), STARTUP_S), \
        _logs(children)
    resumed = time.monotonic() - restarted
    metrics = _finished(children, out, 60)
    print(f"\nkill -9 agent: robot stopped {latency:.3f} s (sim) after the kill "
          f"(bound {_stop_bound(scenario):.2f} + {SLACK_S}); restarted agent moved it "
          f"again {resumed:.1f} s (wall) after its start; makespan {metrics['makespan_s']} s")


def test_the_router_killed_and_restarted_stops_the_robots_and_everyone_reconnects(
        tmp_path, children):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    router = children.start("router", "router", "--listen", endpoint)
    wait_listening(port, router)
    path, scenario = _scenario(tmp_path, "kill_router")
    out = tmp_path / "run"
    common = ["--connect", endpoint, "--namespace", "pf2"]
    _start(children, path, scenario, out, common)
    script = tmp_path / "stand.txt"
    script.write_text("0.0 0.0 0.0\n")
    outage_s = 3.0
    with zenoh.open(client_config(endpoint)) as session:
        bus = Bus(session, KeySpace("pf2"))
        truth = Truth(bus, list(ROBOTS), commands=False)
        # two people stand by the wall: h1 stays through the outage, h2 quits during it
        for hid, x in (("h1", -1.5), ("h2", 1.5)):
            children.start(hid, "human", "--id", hid, "--spawn", str(x), "1.6", "0",
                           "--script", str(script), "--wait", "30", *common)
        assert truth.until(lambda: truth.moving("r1") and truth.moving("r2") and all(
            truth.event("joined", h) for h in ("h1", "h2")), STARTUP_S + 15), _logs(children)
        truth.during(1.0)
        killed_sim = truth.sim_t()
        children.kill("router")
        killed = time.monotonic()
        time.sleep(0.5)
        children.kill("h2")
        time.sleep(outage_s - 0.5)
        again = children.start("router2", "router", "--listen", endpoint)
        wait_listening(port, again)
        back = time.monotonic()
        assert truth.until(lambda: any(s.wall > back for s in truth.states), 15), \
            _logs(children)
        states_back = next(s.wall for s in truth.states if s.wall > back) - back
        assert truth.until(lambda: all(truth.moving(r, after_wall=back) for r in ROBOTS),
                           20), _logs(children)
        moving_back = time.monotonic() - back
        # every agent reports again through the new router
        assert truth.until(lambda: all(truth.statuses_of(r, after_wall=back) for r in ROBOTS),
                           5)
        # h2's leave is decided once the people had the grace to come back; h1 stayed
        assert truth.until(lambda: truth.event("left", "h2") is not None,
                           RECONNECT_GRACE_S + 10), _logs(children)
        h2_gone = next(e.wall for e in truth.events if e.msg.kind == "left") - back  # type: ignore[attr-defined]
        assert truth.until(lambda: "h2" not in truth.bodies(truth.states[-1]), 2)
        metrics = _finished(children, out, 60)
        bus.close()
    h1 = [e.msg.kind for e in truth.events if e.msg.a == "h1"]  # type: ignore[attr-defined]
    assert h1 == ["joined"], h1  # neither removed nor re-added: not teleported
    assert truth.bodies(truth.states[-1])["h1"][:2] == pytest.approx((-1.5, 1.6), abs=0.01)
    # ground truth from the sim's own record: both robots stand from the command timeout
    # after the router died until it was back (the sim kept stepping, with no commands)
    window = (killed_sim + _stop_bound(scenario) + SLACK_S, killed_sim + 0.8 * outage_s)
    still: dict[str, set[tuple[float, float]]] = {r: set() for r in ROBOTS}
    for t, rid, x, y in _rows(out / "trajectories.csv"):
        if rid in still and window[0] <= t <= window[1]:
            still[rid].add((x, y))
    assert all(len(p) == 1 for p in still.values()), still
    print(f"\nrouter kill -9 + restart after {outage_s} s (wall outage "
          f"{back - killed:.2f} s): robots still over sim t in [{window[0]:.2f}, "
          f"{window[1]:.2f}]; states back {states_back:.2f} s and both robots moving "
          f"{moving_back:.2f} s after the new router listened; a person who quit during "
          f"the outage removed {h2_gone:.2f} s after (grace {RECONNECT_GRACE_S} s), one who "
          f"stayed kept in place; makespan {metrics['makespan_s']} s")


def test_killing_sim_world_makes_the_agents_hold_and_report_stale_input(
        tmp_path, router, children):
    endpoint, session = router
    path, scenario = _scenario(tmp_path, "kill_sim")
    common = ["--connect", endpoint, "--namespace", "pf3"]
    _start(children, path, scenario, tmp_path / "run", common)
    truth = Truth(Bus(session, KeySpace("pf3")), list(ROBOTS))
    assert truth.until(lambda: truth.moving("r1") and truth.moving("r2"), STARTUP_S + 15), \
        _logs(children)
    children.kill("sim")
    killed = time.monotonic()
    params = NavigatorParams()
    # the watchdog's zero command: no input for pose_timeout, noticed within a loop tick
    hold_bound = params.pose_timeout_s + 0.05 + SLACK_S
    status_bound = hold_bound + 1.0  # AgentStatus is published at 1 Hz

    def reported() -> bool:
        return all(any(s.state == "stale" for s in truth.statuses_of(r, killed))
                   for r in ROBOTS)

    assert truth.until(reported, status_bound + 2 * SLACK_S), \
        [truth.statuses_of(r, killed) for r in ROBOTS]
    truth.during(1.0)
    for rid in ROBOTS:
        cmds = truth.commands_of(rid, killed)
        assert cmds, f"{rid} sent no command after the sim died"
        last = cmds[-1].msg
        assert isinstance(last, Twist2D) and (last.v, last.omega) == (0.0, 0.0), last
        moving = [c for c in cmds if c.wall > killed + hold_bound
                  and (c.msg.v, c.msg.omega) != (0.0, 0.0)]  # type: ignore[attr-defined]
        assert not moving, moving
        assert children.procs[rid].poll() is None, f"agent {rid} exited"
        assert "holding at zero velocity: no valid scan for" in children.log(rid)
    zero_after = max(next(c.wall for c in truth.commands_of(r, killed)
                          if (c.msg.v, c.msg.omega) == (0.0, 0.0)) for r in ROBOTS)  # type: ignore[attr-defined]
    stale_after = max(next(s.wall for s in truth.statuses
                           if s.wall > killed and s.key.endswith(f"/{r}/status")
                           and s.msg.state == "stale") for r in ROBOTS)  # type: ignore[attr-defined]
    print(f"\nkill -9 sim_world: zero command from every agent {zero_after - killed:.2f} s "
          f"after (bound {hold_bound:.2f}); 'stale' in AgentStatus {stale_after - killed:.2f} s "
          f"after (bound {status_bound:.2f})")


def test_twenty_people_join_and_leave_during_a_run_without_leaking_bodies(
        tmp_path, router, children):
    endpoint, session = router
    path, scenario = _scenario(tmp_path, "people", half_m=1.4, duration_s=120.0)
    params = tmp_path / "slow.toml"
    params.write_text("v_max = 0.15\n")  # a run long enough for twenty visits
    out = tmp_path / "run"
    common = ["--connect", endpoint, "--namespace", "pf4"]
    _start(children, path, scenario, out, common, params)
    truth = Truth(Bus(session, KeySpace("pf4")), list(ROBOTS), commands=False)
    assert truth.until(lambda: truth.moving("r1"), STARTUP_S + 15), _logs(children)
    script = tmp_path / "stand.txt"
    script.write_text("0.0 0.0 0.0\n")  # stand where the sim put them
    join_s, leave_s = [], []
    waves = [[f"h{4 * w + i + 1}" for i in range(4)] for w in range(5)]

    def arrive(ids: list[str]) -> float:
        for hid in ids:
            children.start(hid, "human", "--id", hid, "--script", str(script), "--wait", "30",
                           *common)
        return time.monotonic()

    started = arrive(waves[0])
    for k, ids in enumerate(waves):
        assert truth.until(lambda ids=ids: all(truth.event("joined", h) for h in ids),
                           STARTUP_S), _logs(children)
        join_s.append(time.monotonic() - started)
        assert truth.until(
            lambda ids=ids: set(ids) <= set(truth.bodies(truth.states[-1])), 2)
        if k + 1 < len(waves):
            started = arrive(waves[k + 1])  # they start up while these leave
        left_at = time.monotonic()
        for i, hid in enumerate(ids):  # half killed outright, half asked to quit
            children.kill(hid, signal.SIGKILL if i % 2 else signal.SIGTERM)
        assert truth.until(lambda ids=ids: all(truth.event("left", h) for h in ids), 5), \
            _logs(children)
        assert truth.until(
            lambda ids=ids: not set(ids) & set(truth.bodies(truth.states[-1])), 2)
        leave_s.append(time.monotonic() - left_at)
    assert children.procs["sim"].poll() is None, "the run ended before the last visit"
    metrics = _finished(children, out, 90)
    joins = [e.msg for e in truth.events if e.msg.kind == "joined"]  # type: ignore[attr-defined]
    leaves = [e.msg for e in truth.events if e.msg.kind == "left"]  # type: ignore[attr-defined]
    assert len(joins) == 20 and len(leaves) == 20, (joins, leaves)
    assert not [e for e in leaves if e.detail.startswith("refused")]
    final = truth.bodies(truth.states[-1])
    assert set(final) == set(ROBOTS), final  # no body left behind
    most = max(len(truth.bodies(s)) for s in truth.states)
    assert most <= len(ROBOTS) + 8  # a wave and the next one, at most
    print(f"\n20 joins/leaves in 5 overlapping waves of 4: join confirmed {min(join_s):.1f}-"
          f"{max(join_s):.1f} s after start, gone {min(leave_s):.2f}-{max(leave_s):.2f} s "
          f"after the kill; at most {most} bodies; makespan {metrics['makespan_s']} s, "
          f"{metrics['n_collisions']} collisions")


def test_a_process_started_before_its_router_waits_for_it_and_a_signal_still_ends_it(
        tmp_path, children):
    port = free_port()
    endpoint = f"tcp/127.0.0.1:{port}"
    common = ["--connect", endpoint, "--namespace", "pf5", "--goal", "1", "0"]
    early = children.start("early", "agent", "--id", "r1", *common)
    stuck = children.start("stuck", "agent", "--id", "r2", *common)
    deadline = time.monotonic() + STARTUP_S
    while time.monotonic() < deadline and not all(
            "connecting" in children.log(n) for n in ("early", "stuck")):
        time.sleep(0.05)
    time.sleep(0.5)  # both are inside zenoh.open, with no router anywhere
    assert early.poll() is None and stuck.poll() is None, children.log("early")
    signalled = time.monotonic()
    stuck.send_signal(signal.SIGTERM)
    stuck.wait(STUCK_EXIT_S + 5)
    ended = time.monotonic() - signalled
    assert stuck.returncode == 128 + signal.SIGTERM, children.log("stuck")
    assert "while waiting for the zenoh router" in children.log("stuck")
    router = children.start("router", "router", "--listen", endpoint)
    wait_listening(port, router)
    up = time.monotonic()
    deadline = up + STARTUP_S
    while "agent r1 up" not in children.log("early") and time.monotonic() < deadline:
        time.sleep(0.05)
    assert "agent r1 up" in children.log("early"), children.log("early")
    connected = time.monotonic() - up
    # the retry period caps how long a waiting client lags behind its router
    assert connected <= RETRY["period_max_ms"] / 1e3 + 2.0, connected
    print(f"\nSIGTERM ended a process waiting for its router in {ended:.2f} s "
          f"(bound {STUCK_EXIT_S} s + slack); a waiting agent connected {connected:.2f} s "
          f"after the router listened")
