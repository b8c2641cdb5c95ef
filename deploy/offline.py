"""A whole scenario in one process, without zenoh: the lockstep protocol, in-process.

Each robot gets the same :class:`agent.runtime.AgentRuntime` that its agent process
runs, fed the same messages in the same order as ``insetnav up --lockstep``
(mocap frame -> pose -> command; due scans -> plans; one physics step), so a
suite of seeds can be swept in seconds. It is a tool for evaluation sweeps and
tests; the product runs one process per robot.
"""

from __future__ import annotations

import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from agent.params import params_from_mapping
from agent.runtime import AgentRuntime
from schemas.messages import LaserScan, Pose2D
from schemas.scenario import Scenario
from sim_world.build import lidar_spec, world_from_scenario

from .launcher import agent_params

__all__ = ["OfflineResult", "run_offline"]


@dataclass
class OfflineResult:
    metrics: dict
    compute_ms: list[float] = field(default_factory=list)
    statuses: dict[str, int] = field(default_factory=dict)
    wall_s: float = 0.0


def run_offline(scenario: Scenario, *, params_override: Mapping[str, object] | None = None,
                pose_noise_std: float = 0.0) -> OfflineResult:
    """Run ``scenario`` to its end (all arrived or ``duration_s``) and return its metrics."""
    started = time.perf_counter()
    rng = np.random.default_rng(scenario.seed)
    noise_rng = np.random.default_rng(scenario.seed + 1)
    world = world_from_scenario(scenario, rng)
    spec = lidar_spec(scenario)
    scan_fields = dict(angle_min=spec.angle_min, angle_max=spec.angle_max,
                       angle_increment=spec.angle_increment, time_increment=0.0,
                       scan_time=1.0 / scenario.sensor.rate_hz, range_min=spec.range_min,
                       range_max=spec.range_max)
    runtimes: dict[str, AgentRuntime] = {}
    for robot in scenario.robots:
        params = params_from_mapping({**agent_params(scenario, robot), **(params_override or {})})
        runtimes[robot.id] = AgentRuntime(robot.id, params, time.perf_counter,
                                          goal=(robot.goal[0], robot.goal[1]))
    frame_every = max(1, round(scenario.sim.physics_hz / scenario.sim.mocap_hz))
    result = OfflineResult(metrics={})
    statuses: dict[str, int] = {}
    while not world.all_arrived() and world.t < scenario.duration_s:
        t = world.t
        if world.step_index % frame_every == 0:
            snap = world.snapshot()
            for body_id, pose in zip(snap.ids, snap.poses, strict=True):
                runtime = runtimes.get(body_id)
                if runtime is None:
                    continue
                x, y, yaw = pose
                if pose_noise_std > 0.0:
                    dx, dy = noise_rng.normal(0.0, pose_noise_std, 2)
                    x, y = x + dx, y + dy
                cmd, _ = runtime.on_pose(Pose2D(stamp=t, x=float(x), y=float(y), yaw=float(yaw)))
                world.set_command(body_id, cmd.v, cmd.omega)
        due = [rid for rid in world.due_scans() if rid in runtimes]
        if due:
            for rid, row in zip(due, world.scans(due), strict=True):
                plan = runtimes[rid].on_scan(LaserScan(stamp=t, ranges=row, **scan_fields))
                if plan is not None:
                    statuses[plan.status] = statuses.get(plan.status, 0) + 1
                    if plan.compute_ms > 0:
                        result.compute_ms.append(plan.compute_ms)
        world.step()
    values = np.asarray(result.compute_ms)
    planner = {
        "plans": int(values.size),
        "compute_ms_median": float(np.median(values)) if values.size else 0.0,
        "compute_ms_p99": float(np.percentile(values, 99)) if values.size else 0.0,
        "deadline_misses": sum(r.stats.deadline_misses for r in runtimes.values()),
    }
    rejected = sum(sum(r.rejected.values()) for r in runtimes.values())
    result.metrics = world.metrics.to_dict(planner=planner, messages={"rejected": rejected})
    result.statuses = statuses
    result.wall_s = time.perf_counter() - started
    return result
