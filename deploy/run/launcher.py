"""``insetnav up``: a whole simulated crowd on this machine, one OS process per robot.

Opens an embedded zenoh router on loopback, starts sim_world, the mocap bridge
and one agent process per robot, publishes the goals (latched), shows a live
dashboard, stops when every robot arrived or the scenario timed out (or a child
failed, or Ctrl-C), shuts every child down and writes the run folder. With ``[sim] patrol``
it also sends each robot that arrived its next goal (see :class:`Patrol`).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import threading
import time
from dataclasses import dataclass
from datetime import datetime
from importlib import resources
from pathlib import Path
from typing import get_args

import numpy as np
import tomli_w
import zenoh

from agent.errors import InvalidParamsError
from agent.params import Policy, params_from_mapping
from deploy.run.dashboard import RunView, render
from deploy.run.patrol import Patrol
from deploy.run.processes import ProcessGroup, insetnav_argv
from deploy.run.router import router_config
from schemas.bus import Bus, Inbox
from schemas.connect import DEFAULT_NAMESPACE
from schemas.errors import SchemaError, UsageError
from schemas.faults import load_faults
from schemas.keys import KeySpace, validate_namespace
from schemas.lifecycle import stop_on_signals
from schemas.messages import AgentStatus, Goal, SimEvent, WorldState
from schemas.scenario import (
    RobotConfig,
    Scenario,
    ScenarioError,
    circle_swap_scenario,
    load_scenario,
)

__all__ = ["Patrol", "RunPlan", "agent_params", "prepare_run", "register", "run",
           "run_session", "write_scenario"]

DEFAULT_SCENARIO = "reshuffle5"


def scenario_path(name_or_path: str) -> Path:
    """A file path, or the name of a ready scenario in ``deploy/scenarios``."""
    path = Path(name_or_path)
    if path.exists() or path.suffix == ".toml":
        return path
    return Path(str(resources.files("deploy") / "scenarios" / f"{name_or_path}.toml"))


def agent_params(scenario: Scenario, robot: RobotConfig) -> dict[str, object]:
    """Navigator parameters for one robot: its body and sensor, the room's static map (walls
    and fixed obstacles, never robots or people: agents share nothing) for its route, then
    the scenario's [agent]. Keys of an [agent.route] table win over the derived ones (its
    ``segments`` or ``circles`` replace the room's; ``enabled = false`` turns the route off)."""
    resolved = robot.resolved(scenario.robot_defaults)
    world = scenario.world
    segments = [[float(v) for v in row] for row in world.segments().tolist()]
    if world.walls:
        xmin, ymin, xmax, ymax = world.bounds
        segments += [[xmin, ymin, xmax, ymin], [xmax, ymin, xmax, ymax],
                     [xmax, ymax, xmin, ymax], [xmin, ymax, xmin, ymin]]
    circles = [[float(v) for v in row] for row in world.circles().tolist()]
    derived: dict[str, object] = {
        "r_body": resolved.radius, "v_max": resolved.v_max, "w_max": resolved.w_max,
        "goal_tolerance": resolved.goal_tolerance, "a_max": resolved.a_max,
        "range_min": scenario.sensor.range_min,
        "range_max": scenario.sensor.range_max, "scan_rate_hz": scenario.sensor.rate_hz,
        "route": {"segments": segments, "circles": circles},
    }
    merged = {**derived, **scenario.agent}
    # each robot's own random stream (agent/liveness.py): reproducible per scenario seed and
    # robot index, and different between robots
    index = next((i for i, r in enumerate(scenario.robots) if r.id == robot.id), 0)
    merged["rng_seed"] = int(np.random.SeedSequence((scenario.seed, index)).generate_state(1)[0])
    route = scenario.agent.get("route")
    if isinstance(route, dict):  # anything else: params_from_mapping names the bad key
        merged["route"] = {"segments": segments, "circles": circles, **route}
    params_from_mapping(merged)  # fail here, before anything starts, naming the bad key
    return merged


@dataclass(frozen=True)
class RunPlan:
    scenario: Scenario
    out_dir: Path
    port: int
    namespace: str
    headless: bool
    wall_timeout_s: float
    record: bool = True


def write_scenario(scenario: Scenario, path: Path, drop: tuple[str, ...] = ()) -> Path:
    """``scenario`` as the TOML file that runs it again (its robots already expanded, so no
    ``generate`` table), without the top-level tables named in ``drop``; returns ``path``."""
    data = scenario.model_dump(mode="json", exclude_none=True)
    for key in ("generate", *drop):
        data.pop(key, None)
    path.write_text(tomli_w.dumps(data))
    return path


def prepare_run(scenario: Scenario, out_dir: Path) -> Path:
    """Write the resolved scenario and each robot's parameter file into the run folder."""
    out_dir.mkdir(parents=True, exist_ok=True)
    scenario_file = write_scenario(scenario, out_dir / "scenario.toml")
    params_dir = out_dir / "params"
    params_dir.mkdir(exist_ok=True)
    for robot in scenario.robots:
        (params_dir / f"{robot.id}.toml").write_text(tomli_w.dumps(agent_params(scenario, robot)))
    return scenario_file


def _planner_summary(world: dict, statuses: dict[str, AgentStatus]) -> dict:
    """sim_world counts every plan's compute time (it receives every PlanInfo anyway); the
    agents' statuses say how many plans missed their deadline and how many commands the
    people rule stopped."""
    planner = {"plans": 0, "compute_ms_median": 0.0, "compute_ms_p99": 0.0,
               **world.get("planner", {})}
    planner["deadline_misses"] = int(sum(s.deadline_misses for s in statuses.values()))
    planner["stops_towards_people"] = int(sum(s.stops_towards_people for s in statuses.values()))
    return planner


def run_session(plan: RunPlan, stop: threading.Event) -> int:
    """Run one session end to end; return the exit code (0: all arrived, no collision)."""
    scenario = plan.scenario
    keys = KeySpace(plan.namespace)
    scenario_file = prepare_run(scenario, plan.out_dir)
    endpoint = f"tcp/127.0.0.1:{plan.port}"
    connect = ["--connect", endpoint, "--namespace", plan.namespace]
    group = ProcessGroup(plan.out_dir / "logs")
    view = RunView(scenario.name, [r.id for r in scenario.robots],
                   {r.id: tuple(r.goal) for r in scenario.robots}, scenario.lockstep)
    outcome = "stopped"
    with zenoh.open(router_config(endpoint)) as session:
        bus = Bus(session, keys)
        inbox = Inbox()
        if not plan.headless or scenario.sim.patrol:  # the dashboard and the patrol read it
            bus.subscribe(inbox, keys.sim_state(), WorldState, "state")
        bus.subscribe(inbox, keys.sim_events(), SimEvent, "event", keep_every=4096)
        bus.subscribe(inbox, keys.robot_status("*"), AgentStatus, "status")
        goal_pubs = {r.id: bus.latched_publisher(keys.robot_goal(r.id), Goal)
                     for r in scenario.robots}
        goals = {r.id: _goal_text(r) for r in scenario.robots}
        for robot in scenario.robots:
            tolerance = robot.resolved(scenario.robot_defaults).goal_tolerance
            gx, gy = (float(v) for v in goals[robot.id])
            goal_pubs[robot.id].put(Goal(stamp=0.0, x=gx, y=gy, tolerance=tolerance))
        patrol = Patrol(scenario, goal_pubs, goals) if scenario.sim.patrol else None
        try:
            if plan.record:
                _start_recorder(group, bus, plan.out_dir, scenario_file, connect)
            group.start("mocap_bridge", insetnav_argv("mocap", "--source", "sim", *connect))
            for robot in scenario.robots:
                group.start(f"agent_{robot.id}", insetnav_argv(
                    "agent", "--id", robot.id, "--goal", *goals[robot.id],
                    "--params", str(plan.out_dir / "params" / f"{robot.id}.toml"), *connect))
            group.start("sim_world", insetnav_argv(
                "sim", str(scenario_file), "--out", str(plan.out_dir),
                *(["--lockstep"] if scenario.lockstep else []), *connect))
            outcome = _monitor(plan, inbox, group, view, stop, patrol)
        finally:
            group.stop(["sim_world"], timeout_s=10.0)
            group.stop([n for n in group.children if n.startswith("agent_")])
            _drain(inbox, view, settle_s=0.5)
            group.stop(["recorder"], timeout_s=30.0)  # flushes and closes run.mcap
            group.shutdown()
            bus.close()
    code = _write_metrics(plan, view, outcome, patrol)
    if plan.record and (plan.out_dir / RECORDING).exists():
        _report(plan.out_dir)
    return code


#: the recording in a run folder
RECORDING = "run.mcap"


def _start_recorder(group: ProcessGroup, bus: Bus, out_dir: Path, scenario_file: Path,
                    connect: list[str], timeout_s: float = 30.0) -> None:
    """Start ``insetnav record`` and wait until it listens, so the run is recorded whole."""
    group.start("recorder", insetnav_argv("record", "--out", str(out_dir / RECORDING),
                                          "--scenario", str(scenario_file), "--force",
                                          *connect))
    token = bus.keys.alive("recorder", "mcap")
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and not group.failed():
        if bus.alive(token, timeout_s=0.5):
            return
        time.sleep(0.1)
    print("insetnav up: the recorder did not come up; running without a recording",
          file=sys.stderr)


def _report(out_dir: Path) -> None:
    """Figures of the run (trajectories, x-y-t, clearance, planner) from its recording."""
    from deploy.errors import ReportError
    from deploy.record.report import report_run  # matplotlib only when there is a report

    try:
        written = report_run(out_dir)
    except (ReportError, OSError, ValueError) as err:
        print(f"insetnav up: no figures: {err}", file=sys.stderr)
        return
    print("figures: " + ", ".join(p.name for p in written if p.suffix == ".png"))


def _goal_text(robot: RobotConfig) -> tuple[str, str]:
    """The goal as fixed-point text: what the agent gets on its command line and, parsed
    back, in the latched Goal, so both are the same float (lockstep stays deterministic)."""
    return (format(robot.goal[0], ".9f"), format(robot.goal[1], ".9f"))


def _drain(inbox: Inbox, view: RunView, settle_s: float) -> None:
    deadline = time.monotonic() + settle_s
    while time.monotonic() < deadline:
        inbox.wait(0.05)
        _absorb(inbox, view)


def _absorb(inbox: Inbox, view: RunView) -> str | None:
    """Fold new samples into the view; return "finished"/"timeout" when the sim says so."""
    ended = None
    for item in inbox.drain():
        msg = item.msg
        if isinstance(msg, WorldState):
            view.world = msg
        elif isinstance(msg, AgentStatus):
            view.statuses[msg.robot_id] = msg
        elif isinstance(msg, SimEvent):
            if msg.kind == "collision":
                view.collisions.append(msg)
            elif msg.kind == "arrived":
                view.arrived.add(msg.a)
            elif msg.kind in ("finished", "timeout"):
                ended = msg.kind
    return ended


def _monitor(plan: RunPlan, inbox: Inbox, group: ProcessGroup, view: RunView,
             stop: threading.Event,
             patrol: Patrol | None) -> str:
    started = time.monotonic()
    live = None
    if not plan.headless:
        from rich.live import Live

        live = Live(render(view), refresh_per_second=4, transient=False)
        live.start()
    try:
        # Every 0.1 s, not on every sample: this process is the router, and the dashboard,
        # the patrol and the end of the run need no more than that.
        while not stop.wait(0.1):
            view.wall_elapsed_s = time.monotonic() - started
            ended = _absorb(inbox, view)
            if patrol is not None and view.world is not None:
                patrol.update(view.world, view)
            if live is not None:
                live.update(render(view))
            if ended is not None:
                return ended
            failed = group.failed()
            if failed:
                name, code = failed[0]
                print(f"insetnav up: {name} exited with code {code}; see "
                      f"{plan.out_dir / 'logs' / (name + '.log')}", file=sys.stderr)
                return "failed"
            if view.wall_elapsed_s > plan.wall_timeout_s:
                print(f"insetnav up: no end after {plan.wall_timeout_s:.0f} s wall time",
                      file=sys.stderr)
                return "wall_timeout"
        return "interrupted"
    finally:
        if live is not None:
            live.stop()


def _write_metrics(plan: RunPlan, view: RunView, outcome: str,
                   patrol: Patrol | None) -> int:
    world_file = plan.out_dir / "world_metrics.json"
    if not world_file.exists():
        print(f"insetnav up: the run ended ({outcome}) before sim_world wrote its metrics",
              file=sys.stderr)
        return 1
    metrics = json.loads(world_file.read_text())
    metrics["planner"] = _planner_summary(metrics, view.statuses)
    rejected = metrics.get("messages", {}).get("rejected", 0)
    rejected += sum(sum(s.rejected.values()) for s in view.statuses.values())
    metrics["messages"] = {"rejected": int(rejected)}
    if patrol is not None:
        metrics["patrol"] = patrol.summary()
    (plan.out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))
    robots = metrics["robots"]
    arrived = sum(1 for r in robots.values() if r["reached"])
    print(f"{plan.scenario.name}: {arrived}/{len(robots)} arrived, "
          f"{metrics['n_collisions']} collisions, makespan {_seconds(metrics['makespan_s'])}, "
          f"min clearance {metrics['min_clearance_m']:.3f} m, "
          f"plan {metrics['planner']['compute_ms_median']:.2f} ms median -> {plan.out_dir}")
    latencies = [s.latency_ms_median for s in view.statuses.values() if s.latency_ms_median > 0]
    if latencies:
        worst = max(s.latency_ms_p99 for s in view.statuses.values())
        print(f"planner {metrics['planner']['compute_ms_median']:.2f} ms median, "
              f"{metrics['planner']['compute_ms_p99']:.2f} ms p99 over "
              f"{metrics['planner']['plans']} plans; scan-to-command in the agents "
              f"{float(np.median(latencies)):.2f} ms median (of agent medians), "
              f"{worst:.2f} ms worst agent p99")
    if patrol is not None:
        print(f"patrol: laps {patrol.summary()['laps']}")
    # a patrol has no "finished": it ends at duration_s by design
    ended = outcome == "finished" or (patrol is not None and outcome == "timeout")
    return 0 if metrics["success"] and ended else 1


def _seconds(value: float | None) -> str:
    return "-" if value is None else f"{value:.2f} s"


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("up", help="run a simulated crowd locally")
    parser.add_argument("scenario", nargs="?", default=None,
                        help=f"scenario file or ready scenario name (default {DEFAULT_SCENARIO})")
    parser.add_argument("--agents", type=int, metavar="N", help="a circle swap of N robots")
    parser.add_argument("--headless", action="store_true", help="no live dashboard")
    parser.add_argument("--no-record", dest="record", action="store_false",
                        help="no run.mcap recording and no figures")
    parser.add_argument("--lockstep", action="store_true", help="deterministic lockstep mode")
    parser.add_argument("--out", type=Path, help="run folder (default runs/NAME-TIME)")
    parser.add_argument("--timeout", type=float, metavar="S", help="give up after S s sim time")
    parser.add_argument("--seed", type=int, help="override the scenario's seed")
    parser.add_argument("--port", type=int, default=7447, help="router port on 127.0.0.1")
    parser.add_argument("--namespace", default=DEFAULT_NAMESPACE, help="key-space prefix")
    parser.add_argument("--policy", choices=get_args(Policy),
                        help="navigation policy of every agent (overrides the scenario's "
                        "[agent] policy; default invariant_set)")
    parser.add_argument("--faults", type=Path, metavar="FILE",
                        help="switch on fault injection from a TOML fault table "
                        "(replaces the scenario's [faults]; see schemas/faults.py)")
    parser.set_defaults(func=run)


def _load(args: argparse.Namespace) -> Scenario:
    if args.agents is not None:
        if args.scenario is not None:
            raise ScenarioError("insetnav up", "--agents", "give a scenario or --agents, not both")
        scenario = circle_swap_scenario(args.agents, seed=args.seed or 0)
    else:
        scenario = load_scenario(scenario_path(args.scenario or DEFAULT_SCENARIO))
    update: dict[str, object] = {}
    if args.lockstep:
        update["lockstep"] = True
    if args.timeout is not None:
        update["duration_s"] = args.timeout
    if args.seed is not None:
        update["seed"] = args.seed
    if args.policy is not None:
        update["agent"] = {**scenario.agent, "policy": args.policy}
    if args.faults is not None:
        update["faults"] = load_faults(args.faults)
    return scenario.model_copy(update=update) if update else scenario


def _argument_problem(args: argparse.Namespace) -> str | None:
    """Why the command line cannot start a run (None: it can); checked before anything starts."""
    if args.agents is not None and not 1 <= args.agents <= 256:
        return f"--agents {args.agents}: expected 1..256 robots"
    if args.timeout is not None and not 0.0 < args.timeout < math.inf:
        return f"--timeout {args.timeout}: expected a finite number of seconds > 0"
    if args.seed is not None and not 0 <= args.seed < 2**63:
        return f"--seed {args.seed}: expected an integer >= 0"
    if not 0 < args.port < 65536:
        return f"--port {args.port}: not a port"
    try:
        validate_namespace(args.namespace)
    except SchemaError as err:
        return f"--namespace: {err}"
    if args.out is not None and args.out.exists() and not args.out.is_dir():
        return f"--out {args.out}: exists and is not a folder"
    return None


def run(args: argparse.Namespace) -> int:
    problem = _argument_problem(args)
    if problem is not None:
        raise UsageError(problem)
    try:
        scenario = _load(args)
    except (ScenarioError, ValueError) as err:
        raise UsageError(str(err)) from err
    for robot in scenario.robots:
        try:
            agent_params(scenario, robot)
        except InvalidParamsError as err:
            raise UsageError(f"scenario {scenario.name!r}, [agent] of robot {robot.id}: "
                             f"{err}") from err
    out_dir = args.out or Path("runs") / f"{scenario.name}-{datetime.now():%Y%m%d-%H%M%S}"
    # Lockstep may run slower than real time when the machine is loaded; allow for it.
    wall_timeout = scenario.duration_s * (6.0 if scenario.lockstep else 1.5) + 60.0
    plan = RunPlan(scenario, out_dir, args.port, args.namespace, args.headless, wall_timeout,
                   record=args.record)
    stop = threading.Event()
    stop_on_signals(stop)
    return run_session(plan, stop)
