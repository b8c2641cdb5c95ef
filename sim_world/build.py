"""From a validated scenario to a :class:`~sim_world.world.World` (pure)."""

from __future__ import annotations

import math

import numpy as np

from schemas.scenario import CircleObstacle, HumanConfig, Scenario
from sim_world.errors import WorldConfigError
from sim_world.geometry import make_static_map
from sim_world.lidar.spec import LidarSpec
from sim_world.monitor.certificate import CertificateMonitor
from sim_world.monitor.contract import ContractMonitor
from sim_world.monitor.deadlock import DeadlockMonitor
from sim_world.people.walkers import WaypointWalker
from sim_world.world import BodySpec, World

__all__ = ["HUMAN_W_MAX", "certified_horizon_s", "human_spec", "lidar_spec", "world_from_scenario"]

#: rad/s: a person turns on the spot in about half a second
HUMAN_W_MAX = 4.0 * math.pi


def lidar_spec(scenario: Scenario) -> LidarSpec:
    """The scenario's LiDAR; a rotating one sweeps its beams over one scan period."""
    sensor = scenario.sensor
    return LidarSpec(
        beams=sensor.beams, range_min=sensor.range_min, range_max=sensor.range_max,
        fov=math.radians(sensor.fov_deg), noise_std=sensor.noise_std, dropout=sensor.dropout,
        sweep_time=1.0 / sensor.rate_hz if sensor.rotating else 0.0, spin=sensor.spin,
    )


def human_spec(human: HumanConfig, v_max: float,
               start: tuple[float, float, float] | None = None) -> BodySpec:
    """A human body: blind waypoint walker, social force walker, or teleoperated.

    ``start`` overrides the scenario's pose (a teleop human joining at its own spawn);
    without either, raises WorldConfigError (a bare teleop slot has no pose).
    v_max m/s caps every human (sim_world's human speed limit).
    """
    pose = start if start is not None else human.initial_pose()
    if pose is None:
        raise WorldConfigError(f"human {human.id!r} has no start pose")
    walker = None
    if human.mode != "teleop":
        walker = WaypointWalker(np.asarray(human.waypoints, dtype=float), human.speed,
                                human.loop)
    return BodySpec(id=human.id, kind="human", radius=human.radius, start=tuple(pose),
                    v_max=v_max, w_max=HUMAN_W_MAX, walker=walker,
                    social=human.mode == "social")


def certified_horizon_s(scenario: Scenario) -> float:
    """How long after a plan moving points stay out of its disc (s), as the agents plan it.

    One scan period plus the latency allowance (agent/params.py ``latency_s``, 0.05 s unless
    the scenario's [agent] sets it; or its ``horizon_s``), plus the time the slowest-braking
    robot needs to stop from v_max at a_max, plus the latency allowance again for commands
    taking effect after their pose: the formula of agent/params.py ``certified_horizon``."""
    agent = scenario.agent
    latency = float(agent.get("latency_s", 0.05))
    horizon = agent.get("horizon_s")
    if horizon is None:
        horizon = 1.0 / scenario.sensor.rate_hz + latency
    braking = max((r.v_max / r.a_max for r in scenario.resolved_robots()), default=0.0)
    return float(horizon) + braking + latency


def world_from_scenario(scenario: Scenario, rng: np.random.Generator) -> World:
    world = scenario.world
    circles = [(o.x, o.y, o.r) for o in world.obstacles if isinstance(o, CircleObstacle)]
    segments = [(o.x1, o.y1, o.x2, o.y2) for o in world.obstacles
                if not isinstance(o, CircleObstacle)]
    smap = make_static_map(tuple(world.bounds), world.walls, circles, segments)
    defaults = scenario.robot_defaults
    bodies: list[BodySpec] = []
    for robot in scenario.robots:
        bodies.append(BodySpec(
            id=robot.id, kind="robot",
            radius=robot.radius if robot.radius is not None else defaults.radius,
            start=tuple(robot.start),
            v_max=robot.v_max if robot.v_max is not None else defaults.v_max,
            w_max=robot.w_max if robot.w_max is not None else defaults.w_max,
            goal=tuple(robot.goal),
            goal_tolerance=(robot.goal_tolerance if robot.goal_tolerance is not None
                            else defaults.goal_tolerance),
            a_max=robot.a_max if robot.a_max is not None else defaults.a_max,
        ))
    bodies.extend(human_spec(h, scenario.sim.human_v_max) for h in scenario.humans
                  if h.mode != "teleop")
    certified = certified_horizon_s(scenario)
    contract = ContractMonitor(certified, scenario.sim.contract_tolerance_m, smap)
    return World(
        smap, bodies, lidar_spec(scenario), physics_hz=scenario.sim.physics_hz,
        scan_rate_hz=scenario.sensor.rate_hz, command_timeout_s=scenario.sim.command_timeout_s,
        rng=rng, scenario_name=scenario.name, seed=scenario.seed, contract=contract,
        certificate=CertificateMonitor(certified),
        deadlocks=DeadlockMonitor(scenario.sim.deadlock_s),
    )
