"""The whole simulated world, stepped at a fixed rate by the node.

Robots and teleoperated humans are unicycles driven by their last command (zeroed once it is
older than the command timeout); scripted humans walk their waypoints blindly, social humans
walk them under the social force model (:mod:`sim_world.people.social`), reacting to each other,
to every other body and to the static map. Sim time is
``step_index * dt`` (no accumulated rounding), so seeded runs reproduce exactly.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from schemas.angles import wrap_angle
from sim_world.bodies import BodySpec, WorldSnapshot
from sim_world.errors import DuplicateBodyError, SimError, UnknownBodyError, WorldConfigError
from sim_world.geometry import StaticMap, disc_clearance_to_map, free_spawn_pose
from sim_world.lidar.cast import cast_scans
from sim_world.lidar.spec import LidarSpec, ScanGeometry
from sim_world.lidar.sweep import PoseHistory, sweep_scans
from sim_world.monitor.certificate import CertificateMonitor
from sim_world.monitor.contract import ContractMonitor
from sim_world.monitor.contract import PlanLike as ContractPlan
from sim_world.monitor.deadlock import DeadlockEvent, DeadlockMonitor
from sim_world.monitor.metrics import CollisionEvent, MetricsAccumulator
from sim_world.people.social import Discs, make_social_force
from sim_world.people.walkers import waypoint_velocity
from sim_world.physics import unicycle_kernel

__all__ = ["BodySpec", "World", "WorldSnapshot"]

#: m: a social walker takes its next waypoint within max(this, its radius) of the current one
SOCIAL_REACH_M = 0.3
#: m/s: below this a social walker keeps its heading (no yaw jitter when standing)
_HEADING_SPEED = 0.05


class World:
    """Bodies in a static map, a LiDAR per robot, metrics for the robots."""

    def __init__(
        self,
        smap: StaticMap,
        bodies: Sequence[BodySpec],
        lidar: LidarSpec,
        physics_hz: float,
        scan_rate_hz: float,
        command_timeout_s: float,
        rng: np.random.Generator,
        scenario_name: str = "",
        seed: int = 0,
        contract: ContractMonitor | None = None,
        certificate: CertificateMonitor | None = None,
        deadlocks: DeadlockMonitor | None = None,
    ) -> None:
        if not (math.isfinite(physics_hz) and physics_hz > 0.0):
            raise WorldConfigError(f"physics_hz must be > 0, got {physics_hz}")
        if not (math.isfinite(scan_rate_hz) and 0.0 < scan_rate_hz <= physics_hz):
            raise WorldConfigError(
                f"scan_rate_hz must be in (0, physics_hz={physics_hz}], got {scan_rate_hz}"
            )
        if not (math.isfinite(command_timeout_s) and command_timeout_s >= 0.0):
            raise WorldConfigError(f"command_timeout_s must be >= 0, got {command_timeout_s}")
        self.smap = smap
        self.lidar = lidar
        self._scan_geometry: ScanGeometry | None = None  # built by the first scans call
        self.dt = 1.0 / physics_hz
        self.scan_period = 1.0 / scan_rate_hz
        # every body's poses over the last scan period, for a rotating LiDAR's beams
        self._history = PoseHistory(math.ceil(self.scan_period / self.dt) + 2)
        self.command_timeout_s = command_timeout_s
        self.step_index = 0
        self.rejected_commands = 0
        self._rng = rng
        self._specs: list[BodySpec] = []
        self._rows: dict[str, int] = {}  # body id -> row of every per-body array
        self._poses = np.empty((0, 3))
        self._commands = np.empty((0, 2))  # clipped [v, omega] per body
        self._stamps = np.empty(0)  # sim time each command was set, -inf: never
        self._stop_by = np.empty(0)  # sim time each command's certificate ends, inf: none
        self._speeds = np.empty(0)
        self._omegas = np.empty(0)
        self._velocities = np.empty((0, 2))
        self._walker_index: dict[str, int] = {}
        self._scan_phase: dict[str, float] = {}
        self._social_step = make_social_force()
        # per set of bodies, rebuilt by _reindex: ids, kinds, radii (m, read-only), the blind
        # walkers' (row, spec), rows of the social walkers and of the others, their v_max
        self._ids: tuple[str, ...] = ()
        self._kinds: tuple[str, ...] = ()
        self._radii = np.empty(0)
        self._a_max = np.empty(0)  # m/s^2 per body, inf: no limit
        self._walkers: list[tuple[int, BodySpec]] = []
        self._social_idx = self._others_idx = np.empty(0, dtype=np.int64)
        self._social_v_max = np.empty(0)
        self.metrics = MetricsAccumulator([], np.empty((0, 2)), np.empty(0), scenario_name, seed)
        #: the invariant-set contract checked on ground truth; plans come from the node
        self.contract = contract
        #: time each robot moved with no certified plan; plans come from the node
        self.certificate = certificate
        #: groups of robots stalled together; events not yet taken by the node
        self.deadlocks = deadlocks
        self._new_deadlocks: list[DeadlockEvent] = []
        for spec in bodies:
            self.add_body(spec)
        self._history.record(self.step_index, self._poses)
        self._account()

    # ---------------------------------------------------------------- bodies

    @property
    def t(self) -> float:
        return self.step_index * self.dt

    @property
    def ids(self) -> list[str]:
        return list(self._ids)

    def spec(self, body_id: str) -> BodySpec:
        return self._specs[self._index(body_id)]

    def add_body(self, spec: BodySpec) -> None:
        """Add a body at its start pose; raises on an id clash or an occupied/outside start."""
        if spec.id in self._rows:
            raise DuplicateBodyError(f"body {spec.id!r} already exists")
        x, y, yaw = spec.start
        self._check_free(spec.id, x, y, spec.radius)
        self._rows[spec.id] = len(self._specs)
        self._specs.append(spec)
        self._poses = np.vstack([self._poses, [x, y, float(wrap_angle(yaw))]])
        self._history.add_body(self._poses[-1])
        self._commands = np.vstack([self._commands, [0.0, 0.0]])
        self._stamps = np.append(self._stamps, -np.inf)
        self._stop_by = np.append(self._stop_by, np.inf)
        self._speeds = np.append(self._speeds, 0.0)
        self._omegas = np.append(self._omegas, 0.0)
        self._velocities = np.vstack([self._velocities, [0.0, 0.0]])
        if spec.walker is not None:
            self._walker_index[spec.id] = spec.walker.index
        self._reindex()
        if spec.kind == "robot":
            # unsynchronised sensors: each robot's scan instants are offset by its own phase
            self._scan_phase[spec.id] = float(self._rng.uniform(0.0, self.scan_period))
            if spec.id not in self.metrics.robot_ids:
                self.metrics.add_robot(spec.id, spec.goal, spec.goal_tolerance)
            else:
                self.metrics.set_goal(spec.id, spec.goal, spec.goal_tolerance)

    def remove_body(self, body_id: str) -> None:
        """Remove a body; a robot's metrics row is kept."""
        i = self._index(body_id)
        del self._specs[i]
        self._rows = {s.id: row for row, s in enumerate(self._specs)}
        self._poses = np.delete(self._poses, i, axis=0)
        self._history.remove_body(i)
        self._commands = np.delete(self._commands, i, axis=0)
        self._velocities = np.delete(self._velocities, i, axis=0)
        self._stamps = np.delete(self._stamps, i)
        self._stop_by = np.delete(self._stop_by, i)
        self._speeds = np.delete(self._speeds, i)
        self._omegas = np.delete(self._omegas, i)
        self._walker_index.pop(body_id, None)
        self._scan_phase.pop(body_id, None)
        self._reindex()
        if self.contract is not None:
            self.contract.drop_robot(body_id)
        if self.certificate is not None:
            self.certificate.drop_robot(body_id)

    def _reindex(self) -> None:
        """Rebuild what only changes when bodies come or go (ids, kinds, radii, walkers)."""
        specs = self._specs
        self._ids = tuple(s.id for s in specs)
        self._kinds = tuple(s.kind for s in specs)
        self._radii = np.array([s.radius for s in specs], dtype=np.float64)
        self._radii.setflags(write=False)
        self._a_max = np.array([s.a_max for s in specs], dtype=np.float64)
        self._walkers = [(i, s) for i, s in enumerate(specs)
                         if s.walker is not None and not s.social]
        social = [i for i, s in enumerate(specs) if s.social]
        self._social_idx = np.array(social, dtype=np.int64)
        self._others_idx = np.setdiff1d(np.arange(len(specs)), self._social_idx)
        self._social_v_max = np.array([specs[i].v_max for i in social], dtype=np.float64)

    def set_goal(self, body_id: str, goal: tuple[float, float] | None) -> None:
        """Change a robot's goal for the metrics (arrival is judged against it)."""
        spec = self.spec(body_id)
        if spec.kind != "robot":
            raise SimError(f"body {body_id!r} is not a robot")
        self.metrics.set_goal(body_id, goal, spec.goal_tolerance)

    def free_spawn(self, radius: float, rng: np.random.Generator) -> tuple[float, float, float]:
        """A free pose in the band within 4 radii of the bounds, facing the centre.

        Free means clear of every body and static obstacle by at least one radius.
        Raises WorldConfigError when no spot is found.
        """
        return free_spawn_pose(self.smap, self._poses[:, :2], self._radii, radius, rng)

    # ---------------------------------------------------------------- commands and stepping

    def set_command(self, body_id: str, v: float, omega: float,
                    stop_by: float | None = None) -> None:
        """Latest command for a driven body, stamped now and clipped to its limits.

        ``stop_by`` (sim time s, None: none) is when the certificate of the plan behind the
        command ends: from then on the body stands, and before it its speed is held to what
        it can brake from by then (:meth:`step`). Non-finite values, and commands to a
        scripted human, are ignored and counted in ``rejected_commands``.
        """
        i = self._index(body_id)
        spec = self._specs[i]
        if not (math.isfinite(v) and math.isfinite(omega)) or spec.walker is not None:
            self.rejected_commands += 1
            return
        # scalar clip: this runs for every command of every robot (numpy per call is ~40 us)
        self._commands[i, 0] = min(max(v, -spec.v_max), spec.v_max)
        self._commands[i, 1] = min(max(omega, -spec.w_max), spec.w_max)
        self._stamps[i] = self.t
        self._stop_by[i] = math.inf if stop_by is None else stop_by

    def step(self) -> list[CollisionEvent]:
        """Advance one physics step of dt; returns the collisions that started."""
        dt = self.dt
        stale = (self.t - self._stamps) > self.command_timeout_s  # never set: -inf, stale
        if np.count_nonzero(stale):
            speeds, omegas = np.where(stale, 0.0, self._commands.T)  # stale commands are zero
        else:
            speeds, omegas = self._commands.T.copy()
        if np.isfinite(self._stop_by).any():
            speeds, omegas = self._within_certificates(speeds, omegas, dt)
        speeds = self._accelerate(speeds, dt)
        old = self._poses
        new = unicycle_kernel(old, speeds, omegas, dt)
        vel = np.empty((len(speeds), 2))  # speed along the new heading, filled in place
        np.cos(new[:, 2], out=vel[:, 0])
        np.sin(new[:, 2], out=vel[:, 1])
        vel *= speeds[:, None]
        for i, spec in self._walkers:
            wv, self._walker_index[spec.id] = waypoint_velocity(
                old[i, :2], spec.walker, dt, self._walker_index[spec.id]
            )
            new[i, :2] = old[i, :2] + wv * dt
            speed = float(np.hypot(wv[0], wv[1]))
            # a walker faces where it walks and keeps its heading when standing
            yaw = math.atan2(wv[1], wv[0]) if speed > 0.0 else float(old[i, 2])
            new[i, 2] = yaw
            speeds[i] = speed
            omegas[i] = float(wrap_angle(yaw - old[i, 2])) / dt
            vel[i] = wv
        if self._social_idx.size:
            self._step_social(old, new, speeds, omegas, vel)
        self._poses, self._speeds, self._omegas, self._velocities = new, speeds, omegas, vel
        self.step_index += 1
        self._history.record(self.step_index, self._poses)
        return self._account()

    def _within_certificates(self, speeds: np.ndarray, omegas: np.ndarray,
                             dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Commanded speeds and yaw rates (K,) held to the commands' certificates: ``|v| <=
        a_max (stop_by - t - 2 dt)``, the ramp the drive can follow (one step behind) to
        stand still at ``stop_by``, and nothing at all from one step before it. Bodies
        without an acceleration limit stop at once, one step before their ``stop_by``."""
        left = self._stop_by - self.t - 2.0 * dt
        with np.errstate(invalid="ignore"):  # inf * 0 where a body has no limit: masked
            cap = np.where(left > 0.0, self._a_max * left, 0.0)
        speeds = np.copysign(np.minimum(np.abs(speeds), cap), speeds)
        omegas = np.where(self._stop_by - self.t <= dt, 0.0, omegas)
        return speeds, omegas

    def _accelerate(self, wanted: np.ndarray, dt: float) -> np.ndarray:
        """Forward speeds (K,) m/s after one step towards ``wanted`` at most a_max * dt away
        from the last step's; exactly ``wanted`` where that is within reach (so a body
        without a limit moves as commanded, to the bit)."""
        change = self._a_max * dt
        step = wanted - self._speeds
        return np.where(np.abs(step) <= change, wanted,
                        self._speeds + np.copysign(change, step))

    def _step_social(self, old: np.ndarray, new: np.ndarray, speeds: np.ndarray,
                     omegas: np.ndarray, vel: np.ndarray) -> None:
        """Move the social walkers (in place in new/speeds/omegas/vel, (K, ...) arrays).

        Everyone moves simultaneously: the walkers react to the state at the start of the
        step (``old`` poses, the velocities of the previous step)."""
        idx = self._social_idx
        others = self._others_idx
        radii = self._radii
        goals = np.empty((idx.size, 2))
        desired = np.empty(idx.size)
        for row, i in enumerate(idx):
            spec = self._specs[i]
            walker = spec.walker
            if walker is None:  # guaranteed by BodySpec
                raise SimError(f"social body {spec.id!r} without a walker")
            k = self._walker_index[spec.id]
            gap = walker.waypoints[k] - old[i, :2]
            if math.hypot(gap[0], gap[1]) <= max(SOCIAL_REACH_M, spec.radius):
                k = (k + 1) % len(walker.waypoints) if walker.loop else min(
                    k + 1, len(walker.waypoints) - 1)
                self._walker_index[spec.id] = k
            goals[row] = walker.waypoints[k]
            desired[row] = walker.speed
        people = Discs(old[idx, :2], self._velocities[idx], radii[idx])
        robots = Discs(old[others, :2], self._velocities[others], radii[others])
        v_max = self._social_v_max
        pos, v = self._social_step(people, goals, desired, v_max, robots, self.smap, self.dt)
        # nobody leaves the room, walls or not
        xmin, ymin, xmax, ymax = self.smap.bounds
        r = radii[idx]
        pos[:, 0] = np.clip(pos[:, 0], xmin + r, xmax - r)
        pos[:, 1] = np.clip(pos[:, 1], ymin + r, ymax - r)
        v = (pos - old[idx, :2]) / self.dt
        speed = np.hypot(v[:, 0], v[:, 1])
        yaw = np.where(speed > _HEADING_SPEED, np.arctan2(v[:, 1], v[:, 0]), old[idx, 2])
        new[idx, :2] = pos
        new[idx, 2] = yaw
        speeds[idx] = speed
        omegas[idx] = wrap_angle(yaw - old[idx, 2]) / self.dt
        vel[idx] = v

    def _account(self) -> list[CollisionEvent]:
        pos = self._poses[:, :2]  # ids, kinds, radii: the same objects, seen by identity
        if self.contract is not None:
            self.contract.on_step(self.t, self._ids, pos, self._radii)
        if self.certificate is not None:
            self.certificate.on_step(self.t, self._ids, self._kinds, self._speeds)
        if self.deadlocks is not None and self.deadlocks.due(self.t):
            rows = [i for i, kind in enumerate(self._kinds) if kind == "robot"]
            ids = [self._ids[i] for i in rows]
            self._new_deadlocks += self.deadlocks.on_step(
                self.t, ids, pos[rows], self._radii[rows],
                self.metrics.goal_distances(ids, pos[rows]))
        return self.metrics.update(self.t, self._ids, self._kinds, pos, self._velocities,
                                   self._radii, self.smap)

    def on_plan(self, robot_id: str, plan: ContractPlan) -> None:
        """A robot's agent adopted ``plan`` now (the contract is checked from the next step).

        Plans of a body that is not a robot here are ignored."""
        row = self._rows.get(robot_id)
        if row is None or self._specs[row].kind != "robot":
            return
        if self.certificate is not None:
            self.certificate.on_plan(robot_id, plan.stamp, holding=plan.radius == 0.0,
                                     escape=plan.status == "escape")
        if self.contract is not None:
            self.contract.on_plan(robot_id, plan, self.t)

    def report(self, planner: dict, messages: dict) -> dict:
        """metrics.json plus ``contract_violations`` and the ``contract`` detail
        (deploy/docs/contract.md, "Run outputs")."""
        out = self.metrics.to_dict(planner=planner, messages=messages)
        if self.contract is not None:
            contract = self.contract.summary()
            out["contract_violations"] = contract["contract_violations"]
            out["contract"] = contract
        if self.certificate is not None:
            out.update(self.certificate.summary())
        if self.deadlocks is not None:
            out.update(self.deadlocks.summary())
        return out

    def take_deadlocks(self) -> list[DeadlockEvent]:
        """Deadlocks found since the last call (each once)."""
        new, self._new_deadlocks = self._new_deadlocks, []
        return new

    # ---------------------------------------------------------------- sensing and state

    def due_scans(self) -> list[str]:
        """Robots with a scan instant in (t - dt, t]."""
        t, dt, period = self.t, self.dt, self.scan_period
        # count of scan instants up to a time; a robot is due when the count just grew
        return [
            rid
            for rid, phase in self._scan_phase.items()
            if math.floor((t - phase) / period) != math.floor((t - dt - phase) / period)
        ]

    def scans(self, robot_ids: Sequence[str]) -> np.ndarray:
        """(R, B) float32 ranges (m, REP-117) of the given robots, stamped now: at the current
        poses, or with ``lidar.sweep_time > 0`` each beam where everything was at its own time
        (:mod:`sim_world.lidar.sweep`: the last beam now, the others before)."""
        idx = np.array([self._index(r) for r in robot_ids], dtype=np.int64)
        geo = self._scan_geometry
        if geo is None or not geo.fits(self.lidar, self.smap):
            # per-map beam and segment quantities, rebuilt if lidar or smap is replaced
            geo = self._scan_geometry = ScanGeometry.build(self.lidar, self.smap)
        if self.lidar.sweep_time > 0.0:
            return sweep_scans(self._history, self.step_index, self.dt, idx, self._radii,
                               self.lidar, self.smap, self._rng, geo)
        discs = np.empty((len(self._specs), 3))
        discs[:, :2] = self._poses[:, :2]
        discs[:, 2] = self._radii
        return cast_scans(self._poses[idx], self.lidar, discs, idx, self.smap, self._rng, geo)

    def snapshot(self) -> WorldSnapshot:
        return WorldSnapshot(
            t=self.t,
            ids=self._ids,
            kinds=self._kinds,
            poses=self._poses.copy(),
            velocities=self._velocities.copy(),
            speeds=self._speeds.copy(),
            omegas=self._omegas.copy(),
            radii=self._radii.copy(),
        )

    def all_arrived(self) -> bool:
        """Every tracked robot has reached its goal (False with no robots)."""
        return self.metrics.all_reached()

    # ---------------------------------------------------------------- helpers

    def _index(self, body_id: str) -> int:
        row = self._rows.get(body_id)
        if row is None:
            raise UnknownBodyError(f"no body {body_id!r}")
        return row

    def _check_free(self, body_id: str, x: float, y: float, radius: float) -> None:
        xmin, ymin, xmax, ymax = self.smap.bounds
        if not (xmin + radius <= x <= xmax - radius and ymin + radius <= y <= ymax - radius):
            raise WorldConfigError(f"body {body_id!r} at ({x}, {y}) is not inside the bounds")
        pos = np.array([[x, y]])
        if disc_clearance_to_map(pos, np.array([radius]), self.smap)[0] < 0.0:
            raise WorldConfigError(f"body {body_id!r} at ({x}, {y}) overlaps a static obstacle")
        for s, p in zip(self._specs, self._poses, strict=True):
            if math.hypot(x - p[0], y - p[1]) < radius + s.radius:
                raise WorldConfigError(f"body {body_id!r} overlaps body {s.id!r}")
