"""The paper's decoupled baseline (Sec. IV-B): a straight line planned once, tracked by pure
pursuit, with a reactive LiDAR avoidance layer on top.

Same sensors (the robot's own scan and pose) and the same actuator limits as the
invariant-set navigator (``|v| <= v_max``, ``|omega| <= w_max``, forward only, as pure
pursuit is). The line from the robot's position at the first plan after a goal to that
goal is never replanned: the avoidance layer bends the motion away from close obstacles
and pure pursuit pulls the robot back onto the line, which is what the paper blames for the
decoupled strategy's high path curvature.

Pure functions take arrays and return values; :class:`DecoupledNavigator` only keeps the
line, the goal and the newest scan points (world frame) between calls, and offers the
same interface as :class:`agent.navigator.Navigator` so the runtime drives either.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from agent.baselines.params import DecoupledParams, decoupled_gain_problems
from agent.errors import InvalidParamsError
from agent.navigator import goal_reached, sense, validate_pose
from agent.params import NavigatorParams
from agent.planner import PlanResult, validate_goal
from agent.scan import ScanInput

__all__ = [
    "DecoupledController",
    "DecoupledNavigator",
    "avoid",
    "free_travel",
    "lookahead_point",
    "make_decoupled_controller",
    "pure_pursuit",
]

_EMPTY = np.zeros(0)
_TWO_PI = 2.0 * math.pi


def _check_gains(g: DecoupledParams) -> None:
    problems = decoupled_gain_problems(g)
    if problems:
        raise InvalidParamsError(problems[0])


def lookahead_point(position: np.ndarray, start: np.ndarray, goal: np.ndarray,
                    lookahead: float) -> np.ndarray:
    """The pursuit target (2,) m: ``lookahead`` beyond the closest point of the segment.

    position, start, goal (2,) m world frame. The closest point of the segment start-goal
    to the robot is moved ``lookahead`` along the segment towards the goal, never past it.
    """
    seg = goal - start
    length = math.hypot(seg[0], seg[1])
    if length == 0.0:
        return goal.copy()
    u = seg / length
    along = float(np.clip((position - start) @ u, 0.0, length))
    s = along + lookahead
    return goal.copy() if s >= length else start + s * u


#: m: a pursuit target closer than this is where the robot is
_AT_TARGET_M = 1e-9


def pure_pursuit(pose: np.ndarray, target: np.ndarray, goal_distance: float, v_max: float,
                 w_max: float, gains: DecoupledParams) -> tuple[float, float]:
    """(v m/s, omega rad/s) along the circular arc from pose (3,) through target (2,).

    The arc is tangent to the heading: curvature ``kappa = 2 sin(alpha) / l`` with alpha
    the bearing of the target from the heading and l its distance. Beyond
    ``turn_in_place_rad`` the robot turns on the spot. Speed ``min(v_max, k_goal *
    goal_distance)``, lowered so that ``|v kappa| <= w_max``; never negative.
    """
    dx, dy = target[0] - pose[0], target[1] - pose[1]
    dist = math.hypot(dx, dy)
    if not dist > _AT_TARGET_M:
        # at the target; much closer, 2 sin(alpha) / l overflows (below ~1e-308 m) and
        # the command would be NaN
        return 0.0, 0.0
    # math.remainder (exact), not wrap_angle: wrap_angle's rounding changes the runs' bits
    alpha = math.remainder(math.atan2(dy, dx) - float(pose[2]), _TWO_PI)
    if abs(alpha) > gains.turn_in_place_rad:
        return 0.0, float(np.clip(gains.k_heading * alpha, -w_max, w_max))
    kappa = 2.0 * math.sin(alpha) / dist
    v = min(v_max, gains.k_goal * goal_distance)
    if abs(v * kappa) > w_max:
        v = w_max / abs(kappa)
    return v, float(np.clip(v * kappa, -w_max, w_max))


def free_travel(points: np.ndarray, headings: np.ndarray, half_width: float) -> np.ndarray:
    """How far (K,) m a disc of radius half_width at the origin moves along each heading
    (K,) rad before it touches one of points (M, 2) m (robot frame): 0 if a point is
    already inside the disc, inf if none is in the way."""
    c, s = np.cos(headings)[:, None], np.sin(headings)[:, None]
    x = c * points[:, 0] + s * points[:, 1]  # (K, M) along the heading
    y = -s * points[:, 0] + c * points[:, 1]  # (K, M) across it
    # |(x - t, y)| = half_width at t = x -+ depth: the disc meets the point at x - depth
    # (already overlaps it if that is < 0 < x + depth; never meets it if x + depth <= 0)
    depth = np.sqrt(np.maximum(half_width * half_width - y * y, 0.0))
    in_way = (np.abs(y) < half_width) & (x + depth > 0.0)
    travel = np.where(in_way, x - depth, np.inf)
    return np.maximum(travel.min(axis=1, initial=np.inf), 0.0)


def avoid(points: np.ndarray, v: float, omega: float, desired: float, goal_distance: float,
          r_body: float, v_max: float, w_max: float, gains: DecoupledParams,
          side: float = -1.0) -> tuple[float, float]:
    """The reactive layer on the pursuit command (v m/s, omega rad/s).

    points (M, 2) m in the robot frame (x forward); desired (rad, robot frame) the bearing
    pure pursuit steers to; goal_distance (m). The forward speed is at most ``v_max`` times
    where the free travel straight ahead lies between stop_m and slow_m (0 below stop_m).
    The desired bearing is kept while its free travel reaches slow_m (or the goal, if
    nearer); otherwise the robot steers to the candidate heading nearest to it among the
    free ones, else among those with more than stop_m of free travel, turning on the spot
    beyond turn_in_place_rad; with neither it stops and turns towards the heading with the
    most free travel. Headings on the other side of ``desired`` than ``side`` (the sign of
    the last turn, -1 right) count hysteresis_rad farther, so that a robot boxed in
    symmetrically keeps turning one way instead of dithering.
    """
    if points.shape[0] == 0:
        return v, omega
    width = r_body + gains.corridor_m
    ahead, along_desired = free_travel(points, np.array([0.0, desired]), width)
    factor = min(1.0, max(0.0, (ahead - gains.stop_m) / (gains.slow_m - gains.stop_m)))
    if along_desired >= min(gains.slow_m, goal_distance):
        return min(v, v_max * factor), omega
    n = round(math.pi / gains.heading_step_rad)
    headings = np.arange(-n, n + 1) * (math.pi / n)
    travel = free_travel(points, headings, width)
    free = travel >= gains.slow_m
    if not free.any():
        free = travel > gains.stop_m
    if free.any():
        # [-pi, pi) by np.remainder, not schemas.angles.wrap_angle: the two round
        # differently and break ties at pi the other way, which changes the baseline's runs
        offset = np.remainder(headings[free] - desired + np.pi, 2.0 * np.pi) - np.pi
        cost = np.abs(offset) + np.where(offset * side < 0.0, gains.hysteresis_rad, 0.0)
        heading = float(headings[free][np.argmin(cost)])
    else:
        heading = float(headings[np.argmax(travel)])
        factor = 0.0
    omega_out = float(np.clip(gains.k_heading * heading, -w_max, w_max))
    if abs(heading) > gains.turn_in_place_rad:
        return 0.0, omega_out
    return v_max * factor, omega_out


DecoupledController = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float],
                               tuple[float, float]]


def make_decoupled_controller(r_body: float, v_max: float, w_max: float,
                              gains: DecoupledParams) -> DecoupledController:
    """Validate limits and gains once; return
    ``(pose, start, goal, points_world, side) -> (v, omega)``.

    pose (3,) [x, y, yaw]; start, goal (2,) m; points_world (M, 2) m obstacle points in
    the world frame; side the sign of the last turn (see :func:`avoid`). The command keeps
    ``0 <= v <= v_max`` and ``|omega| <= w_max``.
    """
    for name, value in (("r_body", r_body), ("v_max", v_max), ("w_max", w_max)):
        if not (math.isfinite(value) and value > 0.0):
            raise InvalidParamsError(f"{name} must be finite and > 0, got {value}")
    _check_gains(gains)

    def control(pose: np.ndarray, start: np.ndarray, goal: np.ndarray,
                points_world: np.ndarray, side: float) -> tuple[float, float]:
        target = lookahead_point(pose[:2], start, goal, gains.lookahead_m)
        goal_distance = math.hypot(goal[0] - pose[0], goal[1] - pose[1])
        v, omega = pure_pursuit(pose, target, goal_distance, v_max, w_max, gains)
        desired = math.remainder(math.atan2(target[1] - pose[1], target[0] - pose[0])
                                 - float(pose[2]), _TWO_PI)  # exact, as in pure_pursuit
        c, s = math.cos(pose[2]), math.sin(pose[2])
        rel = points_world - pose[:2]
        local = np.stack([c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]], axis=1)
        return avoid(local, v, omega, desired, goal_distance, r_body, v_max, w_max, gains,
                     side)

    return control


class DecoupledNavigator:
    """Goal, line and newest obstacle points of one robot; the Navigator interface.

    on_scan stores the scan's points (world frame, at the pose of the scan's stamp) that
    are close enough to matter; on_pose runs pursuit plus avoidance against them. Without
    a stored scan (none yet, or after :meth:`hold`) the command is zero.
    """

    #: no people rule here (agent/lookahead.py drives_towards is the invariant set's)
    stops_towards_people = 0

    def __init__(self, params: NavigatorParams, gains: DecoupledParams | None = None) -> None:
        self._p = params
        self._gains = params.decoupled if gains is None else gains
        self._control = make_decoupled_controller(params.r_body, params.v_max, params.w_max,
                                                  self._gains)
        # points beyond this surface distance change neither the speed nor the heading
        self._reach = params.r_body + self._gains.corridor_m + self._gains.slow_m
        self._goal: np.ndarray | None = None
        self._start: np.ndarray | None = None  # the line's start (m), fixed once planned
        self._points: np.ndarray | None = None  # (M, 2) m world frame
        self._target: np.ndarray | None = None
        self._side = -1.0  # sign of the last turn, for the avoidance hysteresis

    @property
    def goal(self) -> np.ndarray | None:
        return None if self._goal is None else self._goal.copy()

    @property
    def line_start(self) -> np.ndarray | None:
        """Start (2,) m of the straight line, planned once per goal (None before the plan)."""
        return None if self._start is None else self._start.copy()

    @property
    def waypoint_world(self) -> np.ndarray | None:
        """The pursuit target (2,) m at the last scan, or None."""
        return None if self._target is None or self._points is None else self._target.copy()

    @property
    def radius(self) -> float:
        """No invariant set: always 0."""
        return 0.0

    def set_goal(self, goal_xy: np.ndarray) -> None:
        """Set the goal (2,) m; the line is planned at the next scan. Raises InvalidGoalError."""
        self._goal = validate_goal(goal_xy).copy()
        self._start = None

    def hold(self) -> None:
        """Forget the scan: on_pose returns (0, 0) until the next one."""
        self._points = None

    def arrived(self, pose: np.ndarray) -> bool:
        return goal_reached(self._goal, pose, self._p.goal_tolerance)

    def on_scan(self, scan: ScanInput, pose_at_stamp: np.ndarray,
                stamp: float) -> PlanResult | None:
        """Store the scan's nearby points; None without a goal; raises InvalidScanError."""
        sensed = sense(scan, pose_at_stamp, self._goal, self._p, self.hold)
        if sensed is None:
            return None
        pose, ms = sensed
        if self._start is None:
            self._start = pose[:2].copy()
        pts = ms.points[np.hypot(ms.points[:, 0], ms.points[:, 1]) <= self._reach]
        c, s = math.cos(pose[2]), math.sin(pose[2])
        self._points = np.stack([pose[0] + c * pts[:, 0] - s * pts[:, 1],
                                 pose[1] + s * pts[:, 0] + c * pts[:, 1]], axis=1)
        self._target = lookahead_point(pose[:2], self._start, self._goal,
                                       self._gains.lookahead_m)
        rel = self._target - pose[:2]
        local = np.array([c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1]])
        status = "latched" if np.array_equal(self._target, self._goal) else "ok"
        return PlanResult(_EMPTY, _EMPTY, local, 0.0, status, False)

    def on_pose(self, pose: np.ndarray, stamp: float | None = None) -> tuple[float, float]:
        """(v m/s, omega rad/s); (0, 0) with no goal, no scan, or arrived."""
        p = validate_pose(pose)
        if self._goal is None or self._start is None or self._points is None:
            return 0.0, 0.0
        if self.arrived(p):
            return 0.0, 0.0
        v, omega = self._control(p, self._start, self._goal, self._points, self._side)
        if omega != 0.0:
            self._side = math.copysign(1.0, omega)
        return v, omega
