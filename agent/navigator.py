"""One agent's whole pipeline in the world frame: pure, no I/O, no clock.

on_scan plans in the scan frame at the scan's stamp and adopts W in the world
frame; on_pose runs the controller against the adopted W. The forward/reverse
latch is taken at the first pose after adoption, i.e. when the robot actually
starts towards W, so ``|sigma| <= pi/2`` and the omega bound hold even when the
robot turned a little between the scan stamp and the plan.

With a static map (``params.route``, :mod:`agent.route`) the planner's goal is the route's
point (the farthest point of the global route in sight, the real goal once it is in
sight); "arrived" and the latch onto the goal still use the real goal. Without a map the
route runs over what the robot's own scans have shown to be static
(:mod:`agent.route.observed`, ``route.observe``). The route only chooses the goal: the
invariant set still decides every waypoint.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from agent.controller import choose_reverse, make_controller
from agent.errors import InvalidPoseError, InvalidScanError
from agent.lookahead import PeopleInReach, PeopleWatch, drives_towards, movers_in_scan_frame
from agent.params import NavigatorParams
from agent.planner import Planner, PlanResult, validate_goal
from agent.route.known import make_map_points, make_on_map
from agent.route.observed import ObservedRoute, make_observed_route
from agent.route.parked import make_parked_layer
from agent.route.plan import Route, make_route
from agent.scan import MeasurementSet, ScanInput, measurement_points

__all__ = ["Navigator", "goal_reached", "sense", "validate_pose"]


def validate_pose(pose: np.ndarray) -> np.ndarray:
    """The pose as a finite float (3,) ``[x, y, yaw]`` array, or :class:`InvalidPoseError`."""
    try:
        p = np.asarray(pose, dtype=float)
    except (TypeError, ValueError) as err:
        raise InvalidPoseError(f"pose is not numeric: {err}") from None
    if p.shape != (3,) or not all(math.isfinite(x) for x in p.tolist()):
        raise InvalidPoseError(f"pose must be a finite [x, y, yaw], got {p.tolist()}")
    return p


def goal_reached(goal: np.ndarray | None, pose: np.ndarray, tolerance: float) -> bool:
    """True when the robot centre of ``pose`` (3,) is within ``tolerance`` m of ``goal`` (2,)
    (False without a goal); every policy's arrival test."""
    if goal is None:
        return False
    p = validate_pose(pose)
    return math.hypot(p[0] - goal[0], p[1] - goal[1]) <= tolerance


def sense(scan: ScanInput, pose_at_stamp: np.ndarray, goal: np.ndarray | None,
          params: NavigatorParams,
          hold: Callable[[], None]) -> tuple[np.ndarray, MeasurementSet] | None:
    """The baselines' first step on a scan: the validated pose (3,) and the scan's
    measurements, or None without a goal. On an invalid scan ``hold()`` is called (no
    motion until the next good scan) and the InvalidScanError propagates."""
    pose = validate_pose(pose_at_stamp)
    if goal is None:
        return None
    try:
        return pose, measurement_points(scan, params)
    except InvalidScanError:
        hold()
        raise


class Navigator:
    """Goal, adopted waypoint and latch of one robot; see the module docstring."""

    def __init__(self, params: NavigatorParams) -> None:
        self._p = params
        self._planner = Planner(params)
        # the map's route; without a map, the route over the scans (None: neither)
        self._observed = make_observed_route(params.route, params.r_inflated,
                                             params.range_min, params.range_max)
        map_route = None if self._observed is not None else make_route(params.route,
                                                                          params.r_inflated)
        self._route: Route | ObservedRoute | None = (
            self._observed if self._observed is not None else map_route)
        # robots parked on their goals, put on the map route (agent/route/parked.py)
        self._parked = make_parked_layer(params.route, map_route, params.r_inflated,
                                         params.range_min, params.range_max)
        self._on_map = make_on_map(params.route)  # returns on the map's walls: None, no map
        self._map_points = make_map_points(params.route)  # the map as obstacles: None, none
        self._target: np.ndarray | None = None  # what the planner aimed at last (world)
        k1, k2 = params.gains()
        self._control = make_controller(
            k1, k2, k0=params.k0, forward_only=params.forward_only, v_max=params.v_max,
            w_max=params.w_max
        )
        # once W is the goal itself: full speed on the line to it (agent/controller.py's
        # approach gain). Only there: between robots, a short W driven at full speed makes the
        # robot harder to predict for the others (swap8, 10 seeds: 192 bodies entering a
        # certified disc against 34; deploy/docs/comparison.md, "The final approach")
        self._approach_control = make_controller(
            k1, k2, k0=params.k0, approach_gain=params.approach,
            forward_only=params.forward_only, v_max=params.v_max, w_max=params.w_max
        )
        # m: a W this close behind the robot is not reversed to. Within the sensing error
        # (range noise and pose error, agent/margin.py) positions cannot be told apart, and a
        # robot that drove past a short W during the plan's latency only creeps back on noise
        # (seen: 1 cm/s towards a person walking into it from behind). Short of W it drives
        # on however close: squeezing through a door takes such steps
        self._dead_band = params.margin_budget.sensing
        self._goal: np.ndarray | None = None
        self._w: np.ndarray | None = None  # adopted waypoint, world frame (m)
        self._r0 = 0.0
        self._latched_goal = False
        self._reverse: bool | None = None  # None until the first pose after adoption
        self._holding = False
        # the people of the last scan who could reach the robot within one certificate
        self._people = PeopleInReach.none()
        self._people_watch = PeopleWatch(params.v_max, params.certified_horizon)
        #: commands whose speed was dropped because it drove towards a person in reach
        self.stops_towards_people = 0

    @property
    def goal(self) -> np.ndarray | None:
        return None if self._goal is None else self._goal.copy()

    @property
    def target(self) -> np.ndarray | None:
        """(2,) m world frame: the goal the planner got at the last scan (the route's
        point, or the real goal), or None before the first plan of a goal."""
        return None if self._target is None else self._target.copy()

    @property
    def waypoint_world(self) -> np.ndarray | None:
        """Adopted W (2,) m world frame, or None (no plan yet, or after :meth:`hold`)."""
        return None if self._w is None else self._w.copy()

    @property
    def radius(self) -> float:
        """R0 (m) of the adopted invariant disc; 0 when none is adopted."""
        return self._r0 if self._w is not None else 0.0

    def set_goal(self, goal_xy: np.ndarray) -> None:
        """Set the goal (2,) m world frame; raises InvalidGoalError."""
        self._goal = validate_goal(goal_xy).copy()
        self._target = None
        self._planner.reset()
        if self._route is not None:
            self._route.set_goal(self._goal)

    def hold(self) -> None:
        """Forget the adopted W: on_pose returns (0, 0) until the next plan."""
        self._w = None
        self._r0 = 0.0
        self._reverse = None
        self._holding = False
        self._latched_goal = False

    def arrived(self, pose: np.ndarray) -> bool:
        """True when the robot centre is within goal_tolerance of the goal."""
        return goal_reached(self._goal, pose, self._p.goal_tolerance)

    def on_scan(
        self, scan: ScanInput, pose_at_stamp: np.ndarray, stamp: float
    ) -> PlanResult | None:
        """Plan on a scan with the pose (3,) world at its stamp; None when there is no goal.

        On an invalid scan the navigator holds (W = the robot's position, no motion)
        and the InvalidScanError propagates.
        """
        pose = validate_pose(pose_at_stamp)
        if self._goal is None:
            return None
        target, is_goal, to_go = self._goal, True, None
        if self._observed is not None:
            self._observed.observe(scan, pose, stamp)
        if self._parked is not None:
            self._parked.observe(scan, pose, stamp)
        if self._route is not None:
            step = self._route.update(pose[:2])
            if step.changed:
                # the stall detector measures progress towards the planner's goal: a new
                # route point is new progress to make, not a stall
                self._planner.reset()
            target, is_goal = step.point, step.is_goal
            to_go = None if is_goal else step.to_go_m
        self._target = target
        c, s = math.cos(pose[2]), math.sin(pose[2])
        dx, dy = target[0] - pose[0], target[1] - pose[1]
        goal_scan = np.array([c * dx + s * dy, -s * dx + c * dy])
        scan = self._known_static(scan, pose)
        self._people = self._people_watch.update(scan.tracks, stamp)
        try:
            movers = movers_in_scan_frame(scan.tracks, pose, self._p.perception.static_speed_mps)
            walls = (None if self._map_points is None
                     else self._map_points(pose, self._p.range_max))
            result = self._planner.plan(scan, goal_scan, stamp, movers, to_go, walls)
        except InvalidScanError:
            self._adopt(pose[:2].copy(), 0.0, holding=True)
            raise
        if result.status == "holding":
            self._adopt(pose[:2].copy(), 0.0, holding=True)
            return result
        wx, wy = result.waypoint
        w = np.array([pose[0] + c * wx - s * wy, pose[1] + s * wx + c * wy])
        self._adopt(w, result.radius, holding=False)
        # the planner returns its goal itself when it latches
        w_scan = result.waypoint
        if w_scan[0] == goal_scan[0] and w_scan[1] == goal_scan[1]:
            self._w = target.copy()  # exactly the target, free of frame round trips
            # only the real goal stops the robot on arrival; a route point is a way point
            self._latched_goal = is_goal
        return result

    def _known_static(self, scan: ScanInput, pose: np.ndarray) -> ScanInput:
        """``scan`` with the returns on the static map's walls and obstacles marked static
        (not moving, not unconfirmed, not a body): the map knows they do not move."""
        if self._on_map is None or scan.moving is None:
            return scan
        ranges = np.asarray(scan.ranges, dtype=float)
        finite = np.isfinite(ranges)
        if not finite.any():
            return scan
        angles = scan.angles() + pose[2]
        pts = np.stack([pose[0] + ranges[finite] * np.cos(angles[finite]),
                        pose[1] + ranges[finite] * np.sin(angles[finite])], axis=1)
        known = np.zeros(ranges.shape[0], dtype=bool)
        known[finite] = self._on_map(pts)
        if not known.any():
            return scan
        keep = ~known

        def cleared(flags: np.ndarray | None) -> np.ndarray | None:
            return None if flags is None else np.asarray(flags, dtype=bool) & keep

        velocities = (None if scan.velocities is None
                      else np.where(known[:, None], 0.0, scan.velocities))
        return replace(scan, velocities=velocities, moving=cleared(scan.moving),
                       unconfirmed=cleared(scan.unconfirmed), bodies=cleared(scan.bodies))

    def _adopt(self, w: np.ndarray, r0: float, holding: bool) -> None:
        self._w = w
        self._r0 = r0
        self._reverse = None
        self._holding = holding
        self._latched_goal = False

    def on_pose(self, pose: np.ndarray, stamp: float | None = None) -> tuple[float, float]:
        """(v m/s, omega rad/s) against the adopted W; (0, 0) with no W, holding, arrived,
        or W behind the robot within the sensing error. With the pose's ``stamp`` (s), the
        speed is 0 (the turn goes on) while it would drive towards a person who could reach
        the robot within one certificate: near people the robot may stand, turn, or move
        away or across, never into them (deploy/docs/navigator.md)."""
        p = validate_pose(pose)
        if self._w is None or self._holding or self._r0 == 0.0:
            return 0.0, 0.0
        if self._latched_goal and self.arrived(p):
            return 0.0, 0.0
        if self._reverse is None:
            self._reverse = choose_reverse(p, self._w, self._p.forward_only)
        if self._reverse and math.hypot(p[0] - self._w[0], p[1] - self._w[1]) <= self._dead_band:
            return 0.0, 0.0
        control = self._approach_control if self._latched_goal else self._control
        v, omega = control(p, self._w, self._reverse)
        if stamp is not None and drives_towards(p, v, stamp, self._people, self._p.r_body):
            # v = 0 keeps dR/dt = 0: the robot stays in its disc while it turns
            self.stops_towards_people += 1
            return 0.0, omega
        return v, omega
