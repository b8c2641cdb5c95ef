"""``insetnav sim SCENARIO``: the simulated world on the bus.

Publishes each robot's LaserScan on ``NS/robot/ID/scan``, mocap frames of all
bodies on ``NS/mocap/frame``, ground truth on ``NS/sim/state``, events and a
clock; applies ``NS/robot/*/cmd_vel`` and ``NS/human/*/cmd_vel``.

People join and leave through liveliness tokens ``NS/alive/human/ID`` (see
:mod:`sim_world.people`). Human commands apply as they arrive, also in lockstep
(people do not answer the lockstep).

E-stops: ``NS/estop`` and ``NS/robot/ID/estop`` (latched) zero the robots' commands at once
and while engaged, a second line of defence behind the agents' own e-stop handling.

Real time (default): physics steps are paced by the wall clock.
Lockstep: each step publishes the mocap frame and waits until every live agent
has answered that pose (a Twist2D with ``answers_stamp`` equal to the frame
stamp), then publishes the scans due and waits for each one's PlanInfo, then
steps physics. The order is fixed, so a seeded run reproduces exactly.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
import zenoh

from schemas.bus import Bus, Inbox, RateLimitedLog, Received, open_bus
from schemas.connect import add_connect_args, options_from_args, stop_on_signals, zenoh_config
from schemas.keys import KeySpace
from schemas.messages import (
    BodyState,
    Clock,
    EStop,
    LaserScan,
    MocapBody,
    MocapFrame,
    PlanInfo,
    ProcessStatus,
    SimEvent,
    Twist2D,
    WorldState,
)
from schemas.scenario import Scenario, ScenarioError, load_scenario

from .build import lidar_spec, world_from_scenario
from .errors import SimError, UnknownBodyError
from .people import Liveness, People
from .world import World

__all__ = ["main", "register", "run"]

_log = logging.getLogger("insetnav.sim")

#: period (s, wall clock) of the ProcessStatus on NS/sim/status
STATUS_PERIOD_S = 1.0
#: a command beyond this multiple of a body's v_max or w_max is garbage, not a request to
#: go flat out: it is dropped (counted as ``out_of_range``) instead of clipped to the limit
ABSURD_COMMAND_FACTOR = 10.0


class SimNode:
    """Wires a :class:`World` to the bus; one instance per process."""

    def __init__(self, bus: Bus, scenario: Scenario, world: World, lockstep: bool,
                 out_dir: Path | None) -> None:
        self.bus = bus
        self.keys = bus.keys
        self.scenario = scenario
        self.world = world
        self.lockstep = lockstep
        self.out_dir = out_dir
        self.inbox = Inbox()
        self.live = Liveness(self.keys, self.inbox)
        self.robot_ids = [r.id for r in scenario.robots]
        self.estopped = False
        self.robot_estops: set[str] = set()
        self.rejected: Counter[str] = Counter()  # our own reasons; decoding's are in the inbox
        self._reject_log = RateLimitedLog(_log)
        self._started_wall = time.monotonic()
        self._next_status = self._started_wall
        spec = lidar_spec(scenario)
        self._scan_template = dict(
            angle_min=spec.angle_min, angle_max=spec.angle_max,
            angle_increment=spec.angle_increment, time_increment=0.0,
            scan_time=1.0 / scenario.sensor.rate_hz, range_min=spec.range_min,
            range_max=spec.range_max,
        )
        keys = self.keys
        # Lockstep matches answers by stamp, so none may be overwritten by a later command
        # (e.g. an agent's watchdog stop) before this loop has read it.
        backlog = 64 if lockstep else 0
        bus.subscribe(self.inbox, keys.robot_cmd_vel("*"), Twist2D, "cmd_vel",
                      keep_every=backlog)
        bus.subscribe(self.inbox, keys.human_cmd_vel("*"), Twist2D, "human_cmd_vel")
        if lockstep:  # plans only matter here as lockstep answers
            bus.subscribe(self.inbox, keys.robot_plan("*"), PlanInfo, "plan", keep_every=backlog)
        bus.subscribe(self.inbox, keys.estop(), EStop, "estop", latched=True)
        bus.subscribe(self.inbox, keys.robot_estop("*"), EStop, "robot_estop", latched=True)
        bus.watch_liveliness(keys.alive("agent", "*"), self.live.on_event)
        bus.watch_liveliness(keys.alive("human", "*"), self.live.on_event)
        self.scan_pubs = {rid: bus.publisher(keys.robot_scan(rid), LaserScan)
                          for rid in self.robot_ids}
        self.frame_pub = bus.publisher(keys.mocap_frame(), MocapFrame, express=True)
        self.state_pub = bus.publisher(keys.sim_state(), WorldState, drop_when_congested=True)
        self.event_pub = bus.publisher(keys.sim_events(), SimEvent)
        self.people = People(bus, scenario, world, self.live, self.event_pub)
        self.clock_pub = bus.publisher(keys.sim_clock(), Clock, drop_when_congested=True)
        self.status_pub = bus.publisher(keys.sim_status(), ProcessStatus,
                                        drop_when_congested=True)
        bus.liveliness_token(keys.alive("sim", "world"))
        mocap_hz = scenario.sim.lockstep_mocap_hz if lockstep else scenario.sim.mocap_hz
        self._frame_every = max(1, round(scenario.sim.physics_hz / mocap_hz))
        self._pending_scans: list[str] = []
        self._state_every = max(1, round(scenario.sim.physics_hz / scenario.sim.state_hz))
        self._frame_number = 0
        self._trajectory: list[tuple[float, str, float, float, float]] = []
        self._arrived: set[str] = set()
        self._last_answer: dict[str, float | None] = {}

    # -- inputs -----------------------------------------------------------------------
    def _apply(self, items: list[Received], answers_for: float | None) -> set[str]:
        """Apply commands; return the robots whose command answers ``answers_for``."""
        answered: set[str] = set()
        for item in items:
            msg = item.msg
            if msg is None:
                continue
            if isinstance(msg, EStop):
                self._on_estop(item, msg)
                continue
            if not isinstance(msg, Twist2D):
                continue
            robot = item.name == "cmd_vel"
            body_id = self.keys.robot_id_of(item.key) if robot else item.key.rsplit("/", 2)[-2]
            if body_id is None:
                continue
            if not robot and body_id not in self.people.joined:
                self._reject(f"{item.name}/not_joined", item.key)  # not (or no longer) here
                continue
            if robot:
                self._last_answer[body_id] = msg.answers_stamp
            if self.lockstep and robot and msg.answers_stamp != answers_for:
                continue  # only answers to this step's pose count in lockstep
            stopped = robot and (self.estopped or body_id in self.robot_estops)
            v, omega = (0.0, 0.0) if stopped else (msg.v, msg.omega)
            problem = self._command_problem(body_id, robot, msg)
            if problem is not None:
                self._reject(f"{item.name}/{problem}", item.key)
                continue
            try:
                self.world.set_command(body_id, v, omega)
            except SimError:
                self._reject(f"{item.name}/refused_by_world", item.key)
                continue
            if item.name == "cmd_vel":
                answered.add(body_id)
        return answered

    def _command_problem(self, body_id: str, robot: bool, msg: Twist2D) -> str | None:
        """Why a decoded command must not drive ``body_id`` (None: it may)."""
        try:
            spec = self.world.spec(body_id)
        except UnknownBodyError:
            return "unknown_body"
        if robot and spec.kind != "robot":
            return "not_a_robot"
        if (abs(msg.v) > ABSURD_COMMAND_FACTOR * spec.v_max
                or abs(msg.omega) > ABSURD_COMMAND_FACTOR * spec.w_max):
            return "out_of_range"
        return None

    def _reject(self, reason: str, key: str) -> None:
        self.rejected[reason] += 1
        self._reject_log.warning(reason, f"rejected a command on {key}: {reason} "
                                         f"({self.rejected[reason]} so far)")

    @property
    def rejected_commands(self) -> int:
        """Every command dropped after decoding, by the node or by the world."""
        return sum(self.rejected.values()) + self.world.rejected_commands

    def publish_status(self) -> None:
        """The 1 Hz ProcessStatus: inputs received, rejected by reason, what went out."""
        now = time.monotonic()
        if now < self._next_status:
            return
        self._next_status = now + STATUS_PERIOD_S
        rejected = self.inbox.rejected + self.rejected
        if self.world.rejected_commands:
            rejected["cmd_vel/ignored_by_world"] = self.world.rejected_commands
        self.status_pub.put(ProcessStatus(
            stamp=self.world.t, process="sim", uptime_s=now - self._started_wall,
            received=dict(self.inbox.received), rejected=dict(rejected),
            published={"mocap_frame": self._frame_number, "step": self.world.step_index}))

    def _on_estop(self, item: Received, msg: EStop) -> None:
        """Latch an e-stop; engaging one stops the robots it covers now, not at the timeout."""
        if item.name == "estop":
            self.estopped = msg.engaged
            covered = [r for r in self.world.ids if self.world.spec(r).kind == "robot"]
        else:
            rid = self.keys.robot_id_of(item.key)
            if rid is None:
                return
            (self.robot_estops.add if msg.engaged else self.robot_estops.discard)(rid)
            covered = [rid] if rid in self.world.ids else []
        if msg.engaged:
            _log.warning("e-stop engaged for %s: %s", covered, msg.reason)
            for rid in covered:
                self.world.set_command(rid, 0.0, 0.0)

    def _plans_answered(self, items: list[Received], stamp: float) -> set[str]:
        return {self.keys.robot_id_of(i.key) or "" for i in items
                if i.name == "plan" and isinstance(i.msg, PlanInfo) and i.msg.stamp == stamp}

    def _await(self, pending: set[str], kind: str, stamp: float, stop: threading.Event) -> None:
        """Lockstep: wait for ``kind`` answers of ``stamp`` from the live robots in ``pending``."""
        deadline = time.monotonic() + self.scenario.sim.lockstep_timeout_s
        while not stop.is_set():
            pending &= self.live.snapshot()
            if not pending:
                return
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                last = {rid: self._last_answer.get(rid) for rid in sorted(pending)}
                _log.warning("lockstep: no %s answer for t=%.3f from %s (last answers %s)",
                             kind, stamp, sorted(pending), last)
                return
            self.inbox.wait(remaining)
            items = self.inbox.drain()
            answered = self._apply(items, stamp)
            pending -= answered if kind == "cmd_vel" else self._plans_answered(items, stamp)

    # -- outputs ----------------------------------------------------------------------
    def _publish_frame(self) -> None:
        snap = self.world.snapshot()
        self._frame_number += 1
        bodies = [MocapBody(name=body_id, x=float(p[0]), y=float(p[1]), yaw=float(p[2]))
                  for body_id, p in zip(snap.ids, snap.poses, strict=True)]
        self.frame_pub.put(MocapFrame(stamp=self.world.t, frame_number=self._frame_number,
                                      bodies=bodies))

    def _publish_scans(self, due_scans: list[str]) -> list[str]:
        due = [rid for rid in due_scans if rid in self.scan_pubs]
        if not due:
            return due
        ranges = self.world.scans(due)
        for rid, row in zip(due, ranges, strict=True):
            self.scan_pubs[rid].put(LaserScan(stamp=self.world.t, ranges=row,
                                              **self._scan_template))
        return due

    def _publish_state(self) -> None:
        snap = self.world.snapshot()
        bodies = [
            BodyState(id=body_id, kind=kind, x=float(p[0]), y=float(p[1]), yaw=float(p[2]),
                      v=float(v), omega=float(w), vx=float(vel[0]), vy=float(vel[1]),
                      radius=float(r))
            for body_id, kind, p, v, w, vel, r in zip(
                snap.ids, snap.kinds, snap.poses, snap.speeds, snap.omegas,
                snap.velocities, snap.radii, strict=True)
        ]
        self.state_pub.put(WorldState(stamp=self.world.t, step=self.world.step_index,
                                      bodies=bodies))
        self.clock_pub.put(Clock(stamp=self.world.t, step=self.world.step_index,
                                 lockstep=self.lockstep))
        for body_id, kind, p in zip(snap.ids, snap.kinds, snap.poses, strict=True):
            self._trajectory.append((self.world.t, body_id, float(p[0]), float(p[1]),
                                     float(p[2])))
            if kind == "robot" and body_id not in self._arrived and self._reached(body_id):
                self._arrived.add(body_id)
                self.event_pub.put(SimEvent(stamp=self.world.t, kind="arrived", a=body_id))

    def _reached(self, body_id: str) -> bool:
        return self.world.metrics.reached(body_id)

    # -- the loop ---------------------------------------------------------------------
    def wait_for_agents(self, timeout_s: float, stop: threading.Event) -> None:
        """Lockstep start barrier: every scenario robot's agent alive (or timeout)."""
        deadline = time.monotonic() + timeout_s
        wanted = set(self.robot_ids)
        while not stop.is_set() and time.monotonic() < deadline:
            self.publish_status()
            if wanted <= self.live.snapshot():
                return
            self.inbox.wait(0.05)
            self.people.sync()
            self._apply(self.inbox.drain(), None)
        missing = sorted(wanted - self.live.snapshot())
        if missing:
            _log.warning("starting without agents for %s", missing)

    def step(self, stop: threading.Event) -> None:
        world = self.world
        self.publish_status()
        self.people.sync()
        frame_step = world.step_index % self._frame_every == 0
        if self.lockstep:
            # Scans wait for the next frame (at most one mocap period), so that every agent
            # has its pose at the scan stamp exactly and no step costs an extra round trip.
            self._pending_scans.extend(r for r in world.due_scans()
                                       if r not in self._pending_scans)
            if frame_step:
                self._publish_frame()
                self._await(set(self.robot_ids), "cmd_vel", world.t, stop)
                due = self._publish_scans(self._pending_scans)
                self._pending_scans = []
                if due:
                    self._await(set(due), "plan", world.t, stop)
        else:
            if frame_step:
                self._publish_frame()
            self._publish_scans(world.due_scans())
            self._apply(self.inbox.drain(), None)
        if world.step_index % self._state_every == 0:
            self._publish_state()
        for event in world.step():
            self.event_pub.put(SimEvent(stamp=event.t, kind="collision", a=event.a, b=event.b,
                                        value=event.relative_speed))

    def run(self, stop: threading.Event) -> str:
        """Step until all robots arrived, the duration passed, or ``stop``; return why."""
        start_wall = time.monotonic()
        while not stop.is_set():
            if self.world.all_arrived():
                return "finished"
            if self.world.t >= self.scenario.duration_s:
                return "timeout"
            self.step(stop)
            if not self.lockstep:
                self._pace(start_wall + self.world.t, stop)
        return "stopped"

    def _pace(self, due_wall: float, stop: threading.Event) -> None:
        """Real time: apply commands as they come until the wall clock reaches ``due_wall``."""
        while not stop.is_set():
            lag = due_wall - time.monotonic()
            if lag <= 0:
                return
            if self.inbox.wait(lag):
                self._apply(self.inbox.drain(), None)

    def finish(self, reason: str) -> dict:
        self._publish_state()
        self.event_pub.put(SimEvent(stamp=self.world.t, kind="finished" if reason == "finished"
                                    else "timeout", a="world", detail=reason))
        metrics = self.world.metrics.to_dict(
            planner={}, messages={"rejected": self.rejected_commands})
        if self.out_dir is not None:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            (self.out_dir / "world_metrics.json").write_text(json.dumps(metrics, indent=2))
            self._write_trajectory(self.out_dir / "trajectories.csv")
        return metrics

    def _write_trajectory(self, path: Path) -> None:
        with path.open("w") as out:
            out.write("t,id,x,y,yaw\n")
            for t, body_id, x, y, yaw in self._trajectory:
                out.write(f"{t:.4f},{body_id},{x:.6f},{y:.6f},{yaw:.6f}\n")


def main(config: zenoh.Config, keys: KeySpace, scenario: Scenario, *, lockstep: bool,
         out_dir: Path | None, stop: threading.Event, start_timeout_s: float = 30.0) -> int:
    rng = np.random.default_rng(scenario.seed)
    world = world_from_scenario(scenario, rng)
    with open_bus(config, keys) as bus:
        node = SimNode(bus, scenario, world, lockstep, out_dir)
        if lockstep:
            node.wait_for_agents(start_timeout_s, stop)
        started = time.monotonic()
        reason = node.run(stop)
        wall = time.monotonic() - started
        _log.info("stepped %.1f s sim time in %.1f s wall: %.2fx real time", world.t, wall,
                  world.t / wall if wall > 0 else float("inf"))
        metrics = node.finish(reason)
        time.sleep(0.2)  # let the last events leave before the session closes
    _log.info("sim %s after %.1f s sim time: %s", reason, world.t, metrics.get("success"))
    return 0 if reason in ("finished", "timeout") else 1


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("sim", help="run the simulated world of a scenario")
    parser.add_argument("scenario", help="scenario TOML file")
    parser.add_argument("--lockstep", action="store_true", default=None,
                        help="advance only when every agent answered (overrides the file)")
    parser.add_argument("--out", type=Path, help="folder for world_metrics.json and trajectories")
    parser.add_argument("--start-timeout", type=float, default=30.0,
                        help="lockstep: how long to wait for every agent to come up (s)")
    parser.add_argument("--log-level", default="INFO")
    add_connect_args(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(message)s")
    try:
        scenario = load_scenario(args.scenario)
    except (ScenarioError, OSError) as err:
        print(f"insetnav sim: {err}", file=sys.stderr)
        return 2
    if not 0.0 < args.start_timeout < float("inf"):
        print(f"insetnav sim: --start-timeout {args.start_timeout}: expected a number > 0 (s)",
              file=sys.stderr)
        return 2
    lockstep = scenario.lockstep if args.lockstep is None else args.lockstep
    options = options_from_args(args)
    stop = threading.Event()
    stop_on_signals(stop)
    return main(zenoh_config(options), KeySpace(options.namespace), scenario,
                lockstep=lockstep, out_dir=args.out, stop=stop,
                start_timeout_s=args.start_timeout)
