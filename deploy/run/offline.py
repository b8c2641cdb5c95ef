"""A whole scenario in one process, without zenoh: the lockstep protocol, in-process.

Each robot gets the same :class:`agent.runtime.AgentRuntime` that its agent process
runs, fed the same messages in the same order as ``insetnav up --lockstep``
(mocap frame -> pose -> command; due scans -> plans; one physics step), so a
suite of seeds can be swept in seconds. It is a tool for evaluation sweeps and
tests; the product runs one process per robot.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import numpy as np

from agent.params import params_from_mapping
from agent.runtime import AgentRuntime
from deploy.run.launcher import agent_params
from mocap_bridge.convert import FrameFilter
from schemas.messages import LaserScan, MocapFrame, PlanInfo, Pose2D, Twist2D
from schemas.scenario import Scenario
from sim_world.build import lidar_spec, world_from_scenario
from sim_world.inject import FrameDelivery, ScanDelivery
from sim_world.ledger import AnswerLedger
from sim_world.monitor.metrics import planner_compute
from sim_world.wire import SensorWire
from sim_world.world import World

__all__ = ["DeliveryObserver", "OfflineResult", "run_offline"]

#: Told of every message an agent was handed, after it answered: the robot's id, the message
#: (a pose or a scan), the command a pose was answered with (None for a scan) and the plan the
#: message completed (None if none). Read-only: it must not change what the agents get.
DeliveryObserver = Callable[[str, Pose2D | LaserScan, Twist2D | None, PlanInfo | None], None]


@dataclass
class OfflineResult:
    metrics: dict
    compute_ms: list[float] = field(default_factory=list)
    statuses: dict[str, int] = field(default_factory=dict)
    wall_s: float = 0.0
    faults: dict[str, int] = field(default_factory=dict)
    #: what the agents rejected, by reason, summed over the robots
    rejected: dict[str, int] = field(default_factory=dict)
    #: rows (t, id, x, y, yaw) as sim_world writes trajectories.csv, with keep_trajectory
    trajectory: list[tuple[str, ...]] = field(default_factory=list)


def _deliver_frame(item: FrameDelivery, runtimes: Mapping[str, AgentRuntime], world: World,
                   frames: FrameFilter,
                   observer: DeliveryObserver | None) -> list[tuple[str, PlanInfo]]:
    """Hand one mocap frame to the agents as the bridge would; the plans it completed."""
    plans: list[tuple[str, PlanInfo]] = []
    frame = MocapFrame(stamp=item.stamp, frame_number=item.frame_number, bodies=[])
    if not frames.accept(frame):  # the mocap bridge's rule
        return plans
    for name, (x, y, yaw), hidden in zip(item.names, item.poses, item.occluded, strict=True):
        runtime = runtimes.get(name)
        if runtime is None or hidden:
            continue
        pose = Pose2D(stamp=item.stamp, x=float(x), y=float(y), yaw=float(yaw))
        cmd, plan = runtime.on_pose(pose)
        if observer is not None:
            observer(name, pose, cmd, plan)
        world.set_command(name, cmd.v, cmd.omega, cmd.stop_by)
        if plan is not None:
            plans.append((name, plan))
    return plans


def run_offline(scenario: Scenario, *, params_override: Mapping[str, object] | None = None,
                pose_noise_std: float = 0.0, keep_trajectory: bool = False,
                observer: DeliveryObserver | None = None) -> OfflineResult:
    """Run ``scenario`` to its end (all arrived or ``duration_s``) and return its metrics.

    ``observer`` (off by default) sees every pose and scan an agent was handed, with its
    answers, in delivery order (:mod:`deploy.bench.scan_sequence` records runs with it)."""
    started = time.perf_counter()
    rng = np.random.default_rng(scenario.seed)
    noise_rng = np.random.default_rng(scenario.seed + 1)
    world = world_from_scenario(scenario, rng)
    spec = lidar_spec(scenario)
    scan_fields = dict(angle_min=spec.angle_min, angle_max=spec.angle_max,
                       angle_increment=spec.angle_increment, time_increment=spec.time_increment,
                       scan_time=1.0 / scenario.sensor.rate_hz, range_min=spec.range_min,
                       range_max=spec.range_max)
    runtimes: dict[str, AgentRuntime] = {}
    for robot in scenario.robots:
        params = params_from_mapping({**agent_params(scenario, robot), **(params_override or {})})
        runtimes[robot.id] = AgentRuntime(robot.id, params, time.perf_counter,
                                          goal=(robot.goal[0], robot.goal[1]))
    wire = SensorWire.for_scenario(scenario, lockstep=True)  # the schedule sim_world runs
    frames = FrameFilter()
    ledger = AnswerLedger()
    unadopted: list[tuple[str, PlanInfo]] = []
    state_every = max(1, round(scenario.sim.physics_hz / scenario.sim.state_hz))
    result = OfflineResult(metrics={})
    statuses: dict[str, int] = {}
    while not world.all_arrived() and world.t < scenario.duration_s:
        t = world.t
        due = wire.lockstep_scans(world.step_index, (r for r in world.due_scans()
                                                     if r in runtimes))
        if wire.frame_due(world.step_index):
            snap = world.snapshot()
            poses = snap.poses.copy()
            if pose_noise_std > 0.0:
                poses[:, :2] += noise_rng.normal(0.0, pose_noise_std, (len(poses), 2))
            wire.capture_frame(t, snap.ids, poses)
        if due:
            wire.capture_scans(t, due, world.scans(due))
        released = wire.released(t)
        plans: list[tuple[str, PlanInfo]] = []
        for item in released:
            if isinstance(item, ScanDelivery):
                ledger.hold(item)  # out once the pose at its stamp is (AnswerLedger)
            else:
                for rid, plan in unadopted:  # plans take effect with a frame, as in sim_world
                    world.on_plan(rid, plan)
                unadopted.clear()
                plans += _deliver_frame(item, runtimes, world, frames, observer)
                ledger.frame(item, runtimes)
        for item in ledger.ready():
            scan = LaserScan(stamp=item.stamp, ranges=item.ranges, **scan_fields)
            plan = runtimes[item.robot_id].on_scan(scan)
            if observer is not None:
                observer(item.robot_id, scan, None, plan)
            plans += [(item.robot_id, plan)] if plan is not None else []
        unadopted += plans
        for _, plan in plans:
            statuses[plan.status] = statuses.get(plan.status, 0) + 1
            if plan.compute_ms > 0:
                result.compute_ms.append(plan.compute_ms)
        if keep_trajectory and world.step_index % state_every == 0:
            snap = world.snapshot()
            result.trajectory.extend(
                (f"{t:.4f}", body_id, f"{p[0]:.6f}", f"{p[1]:.6f}", f"{p[2]:.6f}")
                for body_id, p in zip(snap.ids, snap.poses, strict=True))
        world.step()
    planner = {**planner_compute(result.compute_ms),
               "deadline_misses": sum(r.stats.deadline_misses for r in runtimes.values()),
               "stops_towards_people": sum(r.navigator.stops_towards_people
                                           for r in runtimes.values())}
    for runtime in runtimes.values():
        for reason, n in runtime.rejected.items():
            result.rejected[reason] = result.rejected.get(reason, 0) + n
    rejected = sum(result.rejected.values())
    result.metrics = world.report(planner=planner, messages={"rejected": rejected})
    result.statuses = statuses
    result.faults = dict(wire.injector.counts) if wire.injector is not None else {}
    result.wall_s = time.perf_counter() - started
    return result
