"""One agent's behaviour between decoded messages and messages to publish.

No zenoh here: :mod:`agent.node` feeds decoded messages in and publishes what
comes out, so this state machine is tested without a network. Dynamics use the
message stamps only; the injected ``clock`` (seconds, monotonic) measures
compute time and latency and drives the watchdog that stops the robot when
input stops arriving at all.

Safety rules, in order: an engaged e-stop, no goal, an invalid or missing scan,
a pose that is stale, out of order or missing at the scan stamp, each give a
zero command; the robot moves only on a fresh plan and a fresh pose. A command made
on a plan carries the stamp of that plan's scan (``plan_stamp``) and the end of its
certificate (``stop_by``, enforced by the receiver); stops and holds carry None.

Input checks beyond decoding (counted in ``rejected`` as ``<input>/<reason>``): a pose or
goal with |x| or |y| beyond ``WORLD_LIMIT_M`` (``out_of_range``); a pose whose stamp is not
newer than the newest (``out_of_order``) or leaps more than 10 s ahead of it (``stamp_jump``,
see :mod:`agent.pose_buffer`, which also recovers from a real mocap restart); a scan whose
angle_min is outside [-2 pi, 2 pi] (``out_of_range``: no LiDAR reports that). A refused
pose is answered with a zero command; a restarted pose time base drops the adopted waypoint.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from functools import partial

import numpy as np

from schemas.messages import (
    WORLD_LIMIT_M,
    AgentStatus,
    EStop,
    Goal,
    LaserScan,
    PlanInfo,
    Pose2D,
    Twist2D,
)

from .certificate import braking_limit, certificate_end, certified_at
from .errors import InvalidGoalError, InvalidScanError
from .params import NavigatorParams
from .perception.pipeline import Perception
from .planner import PlanResult
from .policy import make_navigator
from .pose_buffer import PoseBuffer
from .pose_jumps import JumpDetector
from .reports import RuntimeStats, agent_status, holding_info, plan_info
from .scan import ScanInput
from .scan_frame import ScanFramer

__all__ = ["MAX_SCAN_LEAD_S", "AgentRuntime", "PendingPlan", "RuntimeStats"]

#: a plan's PlanInfo, built when called (each once, before the next plan is made)
PendingPlan = Callable[[], PlanInfo]

#: s: a scan stamped further ahead of the newest pose than this is refused (a pose dropout
#: in the lab lasts well under it; a bad clock does not)
MAX_SCAN_LEAD_S = 2.0


def _in_world(x: float, y: float) -> bool:
    return abs(x) <= WORLD_LIMIT_M and abs(y) <= WORLD_LIMIT_M


def _built(plan: PendingPlan | None) -> PlanInfo | None:
    return None if plan is None else plan()


class AgentRuntime:
    """The agent of one robot: plans on scans, controls on poses, stops on bad input."""

    def __init__(self, robot_id: str, params: NavigatorParams, clock: Callable[[], float],
                 goal: tuple[float, float] | None = None) -> None:
        self.robot_id = robot_id
        self.params = params
        self._clock = clock
        self.navigator = make_navigator(params)
        # the decoupled baseline reacts to raw points and never reads tracked motion
        self.perception = (Perception(params.perception)
                           if params.perception.enabled and params.policy != "decoupled"
                           else None)
        self._n_moving = 0
        self.poses = PoseBuffer()
        self._framer = ScanFramer(params.clearance_radius, params.range_max)
        self.rejected: Counter[str] = Counter()
        self.stats = RuntimeStats()
        self.goal: tuple[float, float] | None = None
        self.goal_tolerance = params.goal_tolerance
        self.estops: dict[str, bool] = {}
        self._pending_scan: tuple[LaserScan, float] | None = None
        self._last_scan_stamp: float | None = None
        self._jumps = JumpDetector(params)
        self._plan_stamp: float | None = None   # scan stamp of the adopted waypoint
        # scan stamp of the plan the navigator executes (commands' plan_stamp); unlike
        # _plan_stamp (staleness of the dynamics) None once the navigator dropped it
        self._executing: float | None = None
        # when the scan of the newest plan arrived, until its first command is out (latency)
        self._plan_wall: float | None = None
        self._last_input_wall: float | None = None
        self._last_cmd: tuple[float, float] = (0.0, 0.0)
        self._pose_interval = 0.0  # s between the two newest poses (commands hold that long)
        self._check_adoption = False  # the next control checks the robot is inside its disc
        self._seq = 0
        self._state = "waiting"
        if goal is not None:
            self._set_goal(goal[0], goal[1], params.goal_tolerance)

    # -- inputs ---------------------------------------------------------------------
    def on_goal(self, msg: Goal) -> None:
        if not _in_world(msg.x, msg.y):
            self.rejected["goal/out_of_range"] += 1
            return
        self._set_goal(msg.x, msg.y, msg.tolerance)

    def _set_goal(self, x: float, y: float, tolerance: float) -> None:
        if self.goal == (x, y) and self.goal_tolerance == tolerance:
            return  # the latched goal delivered again (history, reconnect): nothing new
        try:
            self.navigator.set_goal(np.array([x, y], dtype=float))
        except InvalidGoalError:
            self.rejected["goal/invalid_goal"] += 1
            return
        self.goal = (x, y)
        self.goal_tolerance = tolerance

    def on_estop(self, scope: str, msg: EStop) -> None:
        self.estops[scope] = msg.engaged
        if msg.engaged:
            self._hold()

    @property
    def estopped(self) -> bool:
        return any(self.estops.values())

    def on_scan(self, msg: LaserScan) -> PlanInfo | None:
        """Plan on the newest scan; if the pose at its stamp has not arrived yet, wait for it.

        A scan not newer than the last one received (a duplicate, or one overtaken on the
        wire) is dropped unanswered: planning on it would replace a newer plan by an older
        view of the world.
        """
        if not abs(msg.angle_min) <= 2.0 * math.pi:
            self.rejected["scan/out_of_range"] += 1
            return None
        if self._last_scan_stamp is not None and msg.stamp <= self._last_scan_stamp:
            self.rejected["scan/out_of_order"] += 1
            return None
        newest = self.poses.newest_stamp
        if newest is None or msg.stamp > newest + MAX_SCAN_LEAD_S:
            # Not ordered against anything yet, or stamped far ahead of every pose (a forged
            # or corrupt clock): taking its stamp as the order would freeze the robot.
            if newest is not None:
                self.rejected["scan/stamp_jump"] += 1
                return None
        else:
            self._last_scan_stamp = msg.stamp
        self._pending_scan = (msg, self._clock())
        self._last_input_wall = self._pending_scan[1]
        return _built(self._try_plan())

    def on_pose(self, msg: Pose2D) -> tuple[Twist2D, PlanInfo | None]:
        """Control against the adopted waypoint; also completes a scan waiting for this pose."""
        cmd, plan = self.on_pose_deferred(msg)
        return cmd, _built(plan)

    def on_pose_deferred(self, msg: Pose2D) -> tuple[Twist2D, PendingPlan | None]:
        """:meth:`on_pose`, with the PlanInfo of a plan made now built when called: the
        command can be published first (building a 361-direction PlanInfo takes ~25 us)."""
        self._last_input_wall = self._clock()
        if not _in_world(msg.x, msg.y):
            self.rejected["pose/out_of_range"] += 1
            return self._command(msg.stamp, 0.0, 0.0), None
        if not self._plausible(msg):
            return self._command(msg.stamp, 0.0, 0.0), self._drop_pending_scan(msg.stamp)
        previous = self.poses.newest_stamp
        verdict = self.poses.offer(msg.stamp, msg.x, msg.y, msg.yaw)
        if verdict is None and previous is not None:
            # a command holds until the next pose: the braking ramp ends one interval early
            self._pose_interval = min(msg.stamp - previous, self.params.pose_timeout_s)
        if verdict == "rebased":  # a new time base: plans of the old one are not fresh
            self._plan_stamp = self._pending_scan = None
            self._last_scan_stamp = None
            self._hold()
        elif verdict is not None:
            self.rejected[f"pose/{verdict}"] += 1
            return self._command(msg.stamp, 0.0, 0.0), None
        plan = self._try_plan()
        return self._control(msg), plan

    def _plausible(self, msg: Pose2D) -> bool:
        """False for a mocap glitch (agent/pose_jumps.py), dropped and answered with a stop;
        a jump that lasted is the robot's real place: the history restarts there and the
        plan is dropped."""
        last = self.poses.newest()
        verdict = self._jumps.judge(msg.stamp, msg.x, msg.y, self.poses.newest_stamp,
                                    None if last is None else (last[0], last[1]))
        if verdict == "ok":
            return True
        if verdict == "implausible":
            self.rejected["pose/implausible_jump"] += 1
            return False
        self.rejected["pose/relocalised"] += 1
        self.poses = PoseBuffer()
        self._hold()
        self._plan_stamp = None
        return True

    def watchdog(self) -> Twist2D | None:
        """A zero command when no input at all arrived within the pose timeout (wall clock)."""
        if self._last_input_wall is None:
            return None
        if self._clock() - self._last_input_wall <= self.params.pose_timeout_s:
            return None
        # Only the command stops; the waypoint stays, since staleness for the dynamics is
        # judged on stamps in _control (so lockstep runs stay deterministic).
        self._state = "stale"
        if self._last_cmd == (0.0, 0.0):
            return None
        return self._command(self.poses.newest_stamp or 0.0, 0.0, 0.0, answers=False)

    # -- planning -------------------------------------------------------------------
    def _hold(self) -> None:
        """The navigator forgets its plan: the commands that follow execute none."""
        self.navigator.hold()
        self._executing = None

    def _drop_pending_scan(self, glitch_stamp: float) -> PendingPlan | None:
        """A scan waiting for the pose that just came as a glitch is answered holding: the
        robot's place at that instant is unknown (lockstep can rely on one answer per scan
        once a pose at or after its stamp was delivered)."""
        if self._pending_scan is None or self._pending_scan[0].stamp > glitch_stamp:
            return None
        return self._no_pose_answer(self._pending_scan[0].stamp)

    def _no_pose_answer(self, stamp: float) -> PendingPlan | None:
        self._pending_scan = None
        self.rejected["scan/no_pose_at_stamp"] += 1
        self._hold()
        self._state = "holding"
        newest = self.poses.newest()
        return None if newest is None else partial(self._holding_info, stamp, newest)

    def _try_plan(self) -> PendingPlan | None:
        if self._pending_scan is None:
            return None
        scan, arrived_wall = self._pending_scan
        newest = self.poses.newest_stamp
        if newest is None:
            return None
        # a pose at or after the stamp that came as a glitch settles it as well (no pose)
        seen = max(newest, self._jumps.glitch_stamp or newest)
        if scan.stamp > seen and scan.stamp - newest <= self.params.pose_timeout_s:
            return None  # the pose for this instant is still on its way
        self._pending_scan = None
        pose = (self.poses.at(scan.stamp, self.params.pose_timeout_s)
                if scan.stamp <= newest else None)
        if pose is None:
            # Answered (holding) like every consumed scan, so lockstep never waits for it.
            return self._no_pose_answer(scan.stamp)
        return self._plan(scan, pose, arrived_wall)

    def _plan(self, scan: LaserScan, pose: np.ndarray, arrived_wall: float) -> PendingPlan:
        """Every consumed scan is answered with a PlanInfo (lockstep waits for it)."""
        started = self._clock()
        framed = self._framer.deskewed(
            scan.ranges, scan.angle_min, scan.angle_increment, scan.time_increment, scan.stamp,
            lambda t: self.poses.at(t, self.params.pose_timeout_s), pose)
        if framed is None:  # no pose for the older beams: plan on the scan as measured
            self.rejected["scan/not_deskewed"] += 1
            framed = (np.asarray(scan.ranges, dtype=np.float64), None, None)
        ranges, beam_angles, ages = framed
        scan_input = ScanInput(ranges=ranges, angle_min=scan.angle_min,
                               angle_increment=scan.angle_increment, beam_angles=beam_angles)
        if self.perception is not None:
            # Tracks must follow every scan, with or without a goal.
            motion = self.perception.update(ranges, scan_input.angles(), pose, scan.stamp,
                                            scan.range_min, scan.range_max)
            scan_input = ScanInput(ranges=ranges, angle_min=scan.angle_min,
                                   angle_increment=scan.angle_increment,
                                   velocities=motion.velocities, moving=motion.moving,
                                   unconfirmed=motion.unconfirmed,
                                   bodies=motion.track_id >= 0,
                                   tracks=self.perception.tracks, beam_angles=beam_angles)
            self._n_moving = int(np.count_nonzero(motion.moving))
        scan_input = self._framer.finish(scan_input, ages, pose)
        if self.goal is None or self.estopped:
            return partial(self._holding_info, scan.stamp, pose)
        try:
            result = self.navigator.on_scan(scan_input, pose, scan.stamp)
        except InvalidScanError:
            self.rejected["scan/invalid_scan"] += 1
            self._executing = None  # the navigator holds: it executes no scan's plan
            self._state = "holding"
            return partial(self._holding_info, scan.stamp, pose)
        finished = self._clock()
        if result is None:
            return partial(self._holding_info, scan.stamp, pose)
        compute_ms = (finished - started) * 1e3
        self.stats.plans += 1
        self.stats.compute_ms.append(compute_ms)
        if finished - arrived_wall > 1.0 / self.params.scan_rate_hz:
            self.stats.deadline_misses += 1
        self._plan_stamp = scan.stamp
        # a "holding" plan (no free disc: stay) is this scan's answer all the same
        self._executing = scan.stamp
        self._plan_wall = arrived_wall
        self._state = "holding" if result.status == "holding" else "navigating"
        # the baselines have no disc to be inside of
        self._check_adoption = (result.status != "holding"
                                and self.params.policy == "invariant_set")
        waypoint = self.navigator.waypoint_world
        return partial(self._plan_info, scan.stamp, pose, result, compute_ms,
                       None if waypoint is None else (float(waypoint[0]), float(waypoint[1])),
                       self._n_moving)

    def _holding_info(self, stamp: float, pose: np.ndarray) -> PlanInfo:
        self._seq += 1
        return holding_info(self._seq, stamp, pose)

    def _plan_info(self, stamp: float, pose: np.ndarray, result: PlanResult, compute_ms: float,
                   waypoint: tuple[float, float] | None, n_moving: int) -> PlanInfo:
        self._seq += 1
        return plan_info(self._seq, stamp, pose, result, compute_ms, waypoint, n_moving)

    # -- control --------------------------------------------------------------------
    def _control(self, pose_msg: Pose2D) -> Twist2D:
        stamp = pose_msg.stamp
        # a plan is executed only while it is certified: to its scan stamp plus the period at
        # full speed, then braking to a stop by the end of the certified horizon
        scan_fresh = certified_at(self._plan_stamp, stamp, self.params)
        if self.estopped:
            self._state = "estop"
            return self._command(stamp, 0.0, 0.0)
        if self.goal is None:
            self._state = "waiting"
            return self._command(stamp, 0.0, 0.0)
        if not scan_fresh:
            if self._plan_stamp is not None:
                self._state = "stale"
                self._hold()
            return self._command(stamp, 0.0, 0.0)
        pose = np.array([pose_msg.x, pose_msg.y, pose_msg.yaw])
        if self._check_adoption:
            self._check_adoption = False
            self._check_inside(pose)
        v, omega = self.navigator.on_pose(pose, stamp)
        v = self._braked(v, stamp)
        if self.navigator.arrived(pose):
            self._state = "arrived"
        elif self._state in ("stale", "arrived", "estop", "waiting"):
            self._state = "navigating"
        # the receiver enforces the certificate's end too: a command that arrives late, or
        # is the last before the poses stop, cannot drive the robot past it
        stop_by = certificate_end(self._plan_stamp, self.params)
        cmd = self._command(stamp, v, omega, plan_stamp=self._executing, stop_by=stop_by)
        if self._plan_wall is not None:
            self.stats.latency_ms.append((self._clock() - self._plan_wall) * 1e3)
            self._plan_wall = None
        return cmd

    def _check_inside(self, pose: np.ndarray) -> None:
        """The sim's contract check, on the agent's own pose: at the first pose after a plan
        the robot must still be inside its disc but for what the margin allows (it drove on
        between the scan and now)."""
        w = self.navigator.waypoint_world
        if w is None:
            return
        offset = math.hypot(pose[0] - w[0], pose[1] - w[1]) - self.navigator.radius
        if offset > self.params.margin:
            self.stats.outside_disc_at_adoption += 1

    def _braked(self, v: float, stamp: float) -> float:
        """``v`` (m/s) capped by the braking ramp that reaches 0 when the certificate ends.

        ``|v| <= a_max * (t_end - latency_s - t - dt_pose)`` with ``t_end`` the plan's stamp
        plus the certified horizon, ``latency_s`` the allowance for a command taking effect
        after the pose it answers, and ``dt_pose`` the pose interval (this command holds until
        the next pose): no cap during the period, then a stop at a_max.
        Only the speed is scaled, with its sign: ``dR/dt = -|v| |cos psi|`` stays <= 0, so
        the robot brakes inside the plan's disc (deploy/docs/safety.md)."""
        if self._plan_stamp is None:
            return 0.0
        limit = braking_limit(self._plan_stamp, stamp, self._pose_interval, self.params)
        if abs(v) <= limit:
            return v
        self.stats.braking_commands += 1
        return math.copysign(max(limit, 0.0), v)

    def _command(self, stamp: float, v: float, omega: float, answers: bool = True,
                 plan_stamp: float | None = None, stop_by: float | None = None) -> Twist2D:
        if not (math.isfinite(v) and math.isfinite(omega)):
            v, omega = 0.0, 0.0
        self._last_cmd = (v, omega)
        return Twist2D(stamp=stamp, v=v, omega=omega, answers_stamp=stamp if answers else None,
                       plan_stamp=plan_stamp, stop_by=stop_by)

    # -- reporting ------------------------------------------------------------------
    def status(self, rejected_on_wire: Counter[str]) -> AgentStatus:
        pose = self.poses.newest()
        distance = None
        if pose is not None and self.goal is not None:
            distance = math.hypot(pose[0] - self.goal[0], pose[1] - self.goal[1])
        return agent_status(self.stats, stamp=self.poses.newest_stamp or 0.0,
                            robot_id=self.robot_id, state=self._state, goal=self.goal,
                            distance_to_goal=distance, speed=abs(self._last_cmd[0]),
                            rejected=self.rejected + rejected_on_wire,
                            stops_towards_people=self.navigator.stops_towards_people)
