"""The dynamic window approach as ROS 2 Nav2's DWB runs it by default (``--policy dwa``).

The global path is the straight line from the robot's position at the first plan after a
goal to that goal, never replanned: the paper's decoupled method as most users would build
it from Nav2. Each scan, every twist of the dynamic window (vx_samples x vtheta_samples
around the last command, see :func:`agent.baselines.dwa_critics.velocity_samples`) is
rolled out over sim_time and scored by DWB's default critics with the default scales:

    total = BaseObstacle.scale * cost + 0.5 * (PathDist.scale * path_dist
            + GoalDist.scale * goal_dist + PathAlign.scale * path_align
            + GoalAlign.scale * goal_align)

(L1 distances in m of the trajectory's end, or of its nose forward_point_distance ahead
for the Align critics: path_dist to the part of the line within
``min(local_costmap_width / 2, prune_distance)`` of the robot, goal_dist to the far end of
that part, the "local goal", which is the goal itself once it is that close; cost the
inflation cost of the end's distance to the nearest sensed point. See
:mod:`agent.baselines.dwa_critics` for how each critic maps onto the sensed points.) A
trajectory whose footprint touches a sensed point is invalid (DWB: lethal cost). The
lowest total among the valid trajectories wins, as in DWB; when none is valid the robot
stops, as DWB does when it finds no legal trajectory. Oscillation rejects
rotations that reverse an in-place turn until the robot has moved on. RotateToGoal, with
xy_goal_tolerance = goal_tolerance (Nav2 sets it equal to the goal checker's) and a goal
without a heading, only acts once the robot has arrived, where the command is zero anyway.
GoalAlign aims at the local goal moved forward_point_distance further along the bearing
from the robot to the goal; PathAlign stops counting within its forward_point_distance of
the goal.

The obstacles are the sensed points taken as static (DWB's costmap has no velocities):
that is what users get from Nav2 by default. A reading below range_min, which Nav2's
costmap would keep marked where the obstacle was last seen, blocks its whole beam between
the footprint and range_min (:func:`agent.baselines.dwa_critics.blind_zone_points`). The
command is held until the next scan.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from agent.baselines.dwa_critics import (
    OscillationTrend,
    blind_zone_points,
    debrief_oscillation,
    end_poses,
    inflation_cost,
    l1_distance_to_segment,
    local_plan,
    nearest_distance,
    oscillation_allows,
    path_clearance,
    sample_window,
    velocity_samples,
)
from agent.navigator import goal_reached, sense, validate_pose
from agent.params import NavigatorParams
from agent.planner import PlanResult, validate_goal
from agent.scan import ScanInput

__all__ = ["DwaChoice", "DwaNavigator", "DwaPlanner", "make_dwa_planner"]

_EMPTY = np.zeros(0)
#: MapGridCritic weighs a cell by resolution * 0.5 * scale: 0.5 * scale per metre
_GRID_WEIGHT = 0.5
#: m: the blind-zone obstacle of a reading below range_min starts this far outside the
#: footprint (so that turning on the spot stays valid) and is sampled this densely (a
#: 12 mm gap lets the footprint disc reach s^2 / (8 r) = 0.13 mm between two samples)
_BLIND_GAP_M = 0.001
_BLIND_SPACING_M = 0.012


@dataclass(frozen=True)
class DwaChoice:
    """One DWB cycle: the command (v m/s, omega rad/s), the end (2,) m of its trajectory in
    the robot frame, whether any trajectory was valid, and the pruned length (m) of the line.
    """

    v: float
    omega: float
    end: np.ndarray
    valid: bool
    pruned: float


DwaPlanner = Callable[[np.ndarray, np.ndarray, tuple[float, float], np.ndarray, np.ndarray,
                       float, OscillationTrend], DwaChoice]


def make_dwa_planner(params: NavigatorParams) -> DwaPlanner:
    """Fix the limits once; return ``(points, pose, current, start, goal, pruned, trend) ->
    DwaChoice``.

    points (M, 2) m sensed obstacles in the robot frame at pose (3,) world [x, y, yaw];
    current (v, omega) the last command (the dynamic window's centre); start, goal (2,) m
    world frame, the line; pruned (m) its length DWB has already pruned; trend the
    OscillationCritic state. The command keeps ``0 <= v <= min(max_vel_x, v_max)`` and
    ``|omega| <= min(max_vel_theta, w_max)``.
    """
    d = params.dwa
    v_top = min(d.max_vel_x, params.v_max)
    w_top = min(d.max_vel_theta, params.w_max)
    horizon = d.sim_time_s
    window_s = horizon if d.acceleration_time_s is None else d.acceleration_time_s
    inscribed = params.r_inflated
    plan_radius = min(0.5 * d.local_costmap_width, d.prune_distance)

    def plan(points: np.ndarray, pose: np.ndarray, current: tuple[float, float],
             start: np.ndarray, goal: np.ndarray, pruned: float,
             trend: OscillationTrend) -> DwaChoice:
        linear = velocity_samples(current[0], 0.0, v_top, d.acc_lim_x, d.decel_lim_x,
                                  window_s, d.vx_samples)
        angular = velocity_samples(current[1], -w_top, w_top, d.acc_lim_theta,
                                   d.decel_lim_theta, window_s, d.vtheta_samples)
        v, omega = sample_window(linear, angular)
        ends = end_poses(v, omega, horizon)  # robot frame
        valid = oscillation_allows(omega, trend)
        valid &= path_clearance(v, omega, horizon, points, inscribed) > inscribed
        # beyond inflation_radius the cost is 0: inf there is as good as the distance
        cost = inflation_cost(nearest_distance(ends[:, :2], points, d.inflation_radius),
                              inscribed, d.inflation_radius, d.cost_scaling_factor)

        c, s = math.cos(pose[2]), math.sin(pose[2])
        end_w = np.stack([pose[0] + c * ends[:, 0] - s * ends[:, 1],
                          pose[1] + s * ends[:, 0] + c * ends[:, 1]], axis=1)
        heading = np.stack([np.cos(pose[2] + ends[:, 2]), np.sin(pose[2] + ends[:, 2])],
                           axis=1)
        begin, local_goal, pruned_out = local_plan(pose[:2], start, goal, plan_radius,
                                                   pruned)
        to_goal = goal - pose[:2]
        bearing = math.atan2(to_goal[1], to_goal[0])
        goal_nose = local_goal + d.goal_align_forward_point_distance * np.array(
            [math.cos(bearing), math.sin(bearing)])
        total = d.base_obstacle_scale * cost
        total += _GRID_WEIGHT * d.path_dist_scale * l1_distance_to_segment(
            end_w, begin, local_goal)
        total += _GRID_WEIGHT * d.goal_dist_scale * np.abs(end_w - local_goal).sum(axis=1)
        if math.hypot(to_goal[0], to_goal[1]) > d.path_align_forward_point_distance:
            nose = end_w + d.path_align_forward_point_distance * heading
            total += _GRID_WEIGHT * d.path_align_scale * l1_distance_to_segment(
                nose, begin, local_goal)
        nose = end_w + d.goal_align_forward_point_distance * heading
        total += _GRID_WEIGHT * d.goal_align_scale * np.abs(nose - goal_nose).sum(axis=1)

        if not valid.any():
            return DwaChoice(0.0, 0.0, np.zeros(2), False, pruned_out)
        best = int(np.argmin(np.where(valid, total, np.inf)))  # first of equals, as DWB
        return DwaChoice(float(v[best]), float(omega[best]), ends[best, :2].copy(), True,
                         pruned_out)

    return plan


class DwaNavigator:
    """Goal, line, command and critic memory of one robot; the Navigator interface.

    on_scan runs one DWB cycle at the scan's pose and stores the chosen command; on_pose
    returns it until the next scan (zero with no goal, no scan, after :meth:`hold`, when
    no trajectory was valid, or once arrived within goal_tolerance).
    """

    #: no people rule here (agent/lookahead.py drives_towards is the invariant set's)
    stops_towards_people = 0

    def __init__(self, params: NavigatorParams) -> None:
        self._p = params
        self._plan = make_dwa_planner(params)
        self._goal: np.ndarray | None = None
        self._start: np.ndarray | None = None  # the line's start (m), fixed once planned
        self._pruned = 0.0  # m of the line DWB has pruned
        self._trend = OscillationTrend()
        self._command: tuple[float, float] | None = None  # None: nothing to execute
        self._last_command = (0.0, 0.0)  # the dynamic window's centre
        self._waypoint: np.ndarray | None = None  # end of the chosen trajectory, world

    @property
    def goal(self) -> np.ndarray | None:
        return None if self._goal is None else self._goal.copy()

    @property
    def line_start(self) -> np.ndarray | None:
        """Start (2,) m of the straight line, planned once per goal (None before the plan)."""
        return None if self._start is None else self._start.copy()

    @property
    def command(self) -> tuple[float, float] | None:
        """The (v, omega) chosen at the last scan, None without one."""
        return self._command

    @property
    def waypoint_world(self) -> np.ndarray | None:
        """End (2,) m world frame of the chosen trajectory at the last scan, or None."""
        return None if self._waypoint is None else self._waypoint.copy()

    @property
    def radius(self) -> float:
        """No invariant set: always 0."""
        return 0.0

    def set_goal(self, goal_xy: np.ndarray) -> None:
        """Set the goal (2,) m; the line is planned at the next scan. Raises InvalidGoalError."""
        self._goal = validate_goal(goal_xy).copy()
        self._start = None
        self._pruned = 0.0
        self._trend = OscillationTrend()  # DWB resets its critics with a new plan

    def hold(self) -> None:
        """Forget the command: on_pose returns (0, 0) until the next scan."""
        self._command = None
        self._last_command = (0.0, 0.0)
        self._waypoint = None

    def arrived(self, pose: np.ndarray) -> bool:
        return goal_reached(self._goal, pose, self._p.goal_tolerance)

    def on_scan(self, scan: ScanInput, pose_at_stamp: np.ndarray,
                stamp: float) -> PlanResult | None:
        """One DWB cycle; None without a goal; raises InvalidScanError (holding first)."""
        sensed = sense(scan, pose_at_stamp, self._goal, self._p, self.hold)
        if sensed is None:
            return None
        pose, ms = sensed
        if self._start is None:
            self._start = pose[:2].copy()
        if self.arrived(pose):
            return self._adopt(pose, 0.0, 0.0, np.zeros(2), "latched")
        # near the goal by DWB's own measure: PathAlign lets go of the line there
        near_goal = math.hypot(*(self._goal - pose[:2])) <= (
            self._p.dwa.path_align_forward_point_distance)
        points = self._with_blind_zone(scan, ms.points)
        choice = self._plan(points, pose, self._last_command, self._start, self._goal,
                            self._pruned, self._trend)
        self._pruned = choice.pruned
        d = self._p.dwa
        self._trend = debrief_oscillation(self._trend, choice.v, choice.omega, pose,
                                          d.x_only_threshold, d.oscillation_reset_dist,
                                          d.oscillation_reset_angle)
        status = "holding" if not choice.valid else ("latched" if near_goal else "ok")
        return self._adopt(pose, choice.v, choice.omega, choice.end, status)

    def _with_blind_zone(self, scan: ScanInput, points: np.ndarray) -> np.ndarray:
        """points (M, 2) plus the blind-zone obstacles of the readings below range_min."""
        inner = self._p.r_inflated + _BLIND_GAP_M
        if self._p.range_min <= inner:
            return points  # the reading's point at range_min is in the footprint already
        ranges = np.asarray(scan.ranges, dtype=float)  # checked by measurement_points
        too_close = (ranges == -np.inf) | ((ranges >= 0.0) & (ranges < self._p.range_min))
        if not too_close.any():
            return points
        blind = blind_zone_points(scan.angles()[too_close], inner, self._p.range_min,
                                  _BLIND_SPACING_M)
        return np.concatenate([points, blind])

    def _adopt(self, pose: np.ndarray, v: float, omega: float, end: np.ndarray,
               status: str) -> PlanResult:
        self._command = (v, omega)
        self._last_command = (v, omega)
        c, s = math.cos(pose[2]), math.sin(pose[2])
        self._waypoint = np.array([pose[0] + c * end[0] - s * end[1],
                                   pose[1] + s * end[0] + c * end[1]])
        return PlanResult(_EMPTY, _EMPTY, end.copy(), 0.0, status, False)

    def on_pose(self, pose: np.ndarray, stamp: float | None = None) -> tuple[float, float]:
        """(v m/s, omega rad/s): the command of the last scan; (0, 0) without one or arrived."""
        p = validate_pose(pose)
        if self._goal is None or self._command is None or self.arrived(p):
            return 0.0, 0.0
        return self._command
