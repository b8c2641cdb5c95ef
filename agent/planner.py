"""One planning instance: D for every direction, then the waypoint W (paper Algorithm 1).

Pure apart from the stall detector's memory (the best distance to the goal seen
and when) and the jam resolver's (agent/liveness.py: retreat, random backoff, resume).
Everything is in the scan frame at the scan's stamp.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from agent.constraints import compute_D, direction_basis
from agent.controller import choose_reverse
from agent.errors import InvalidGoalError
from agent.liveness import JamPhase, JamResolver
from agent.lookahead import PERSON_SPEED_FACTOR, Movers, contact_times, dodge_move
from agent.params import NavigatorParams
from agent.scan import MeasurementSet, ScanInput, measurement_points, with_static_points
from agent.waypoint import closest_on_rays, side_step
from schemas.angles import wrap_angle

__all__ = ["STATUSES", "PlanResult", "Planner", "validate_goal"]

#: every value of PlanResult.status
STATUSES = ("ok", "latched", "holding", "margin_relaxed", "stalled", "escape", "dodge")

_ORIGIN_POSE = np.zeros(3)
#: longest move (m) the stall fallback takes in one planning instance
_SIDE_STEP_M = 0.5


@dataclass(frozen=True)
class PlanResult:
    """Outcome of one planning instance, in the scan frame.

    directions (N,) rad: the beam angles followed by the exact goal bearing; D (N,) m
    in the same order; waypoint (2,) m; radius R0 = |waypoint| (m); status one of
    :data:`STATUSES`; reverse: the direction latched for this waypoint.
    """

    directions: np.ndarray
    D: np.ndarray
    waypoint: np.ndarray
    radius: float
    status: str
    reverse: bool

    @property
    def mode(self) -> str:
        """``"reverse"`` or ``"forward"``."""
        return "reverse" if self.reverse else "forward"


def validate_goal(goal: np.ndarray) -> np.ndarray:
    """The goal as a finite float (2,) array, or :class:`InvalidGoalError`."""
    try:
        g = np.asarray(goal, dtype=float)
    except (TypeError, ValueError) as err:
        raise InvalidGoalError(f"goal is not numeric: {err}") from None
    if g.shape != (2,):
        raise InvalidGoalError(f"goal must have shape (2,), got {g.shape}")
    if not (math.isfinite(g[0]) and math.isfinite(g[1])):
        raise InvalidGoalError(f"goal must be finite, got {g.tolist()}")
    return g


#: where (m beyond r_body) the margin-free retry puts a reading below range_min
_BLIND_ZONE_GAP_M = 0.005
#: clearance (m) the margin-free retry still keeps: D is a supremum, so r_body alone
#: would let the robot end exactly on the obstacle's surface
_RELAXED_GAP_M = 0.002
#: half-width (rad) of the sector ahead in which a moving body triggers the yield rule
_YIELD_SECTOR = math.pi / 3


def _mover_ahead(ms: MeasurementSet, bearing: float, distance: float) -> bool:
    """A point of a tracked body (moving or not) within ``distance`` near the goal bearing.

    Static structure never triggers the yield rule: going round it is the greedy
    rule's and the stall fallback's job, and yielding to a wall can pin a robot.
    """
    movers = ms.moving | ms.unconfirmed
    if ms.bodies is not None:
        movers = movers | ms.bodies
    if not np.count_nonzero(movers):
        return False
    pts = ms.points[movers]
    near = np.hypot(pts[:, 0], pts[:, 1]) <= distance
    rel = np.arctan2(pts[:, 1], pts[:, 0]) - bearing
    rel = wrap_angle(rel)
    return bool(np.count_nonzero(near & (np.abs(rel) <= _YIELD_SECTOR)))


def _close_points(ms: MeasurementSet, radius: float, horizon: float) -> np.ndarray:
    """(K, 2) m: the points within ``radius`` of the robot now, or, on a moving body, at
    their closest approach within ``horizon`` s (where they are then)."""
    pts = ms.points
    t = np.zeros(pts.shape[0])
    if np.count_nonzero(ms.moving):
        v = ms.velocities
        w = v[:, 0] * v[:, 0] + v[:, 1] * v[:, 1]
        safe = np.where(w > 0.0, w, 1.0)
        t = np.where(w > 0.0, np.clip(-(pts[:, 0] * v[:, 0] + pts[:, 1] * v[:, 1]) / safe,
                                      0.0, horizon), 0.0)
        pts = pts + t[:, None] * v
    near = pts[:, 0] * pts[:, 0] + pts[:, 1] * pts[:, 1] <= radius * radius
    return pts[near]


def _blind_zone_pulled_in(ms: MeasurementSet, range_min: float, r_body: float) -> MeasurementSet:
    """Points read at range_min or closer moved in to ``r_body + gap`` along their beam."""
    norms = np.hypot(ms.points[:, 0], ms.points[:, 1])
    blind = norms <= range_min * (1.0 + 1e-9)
    if not np.count_nonzero(blind):
        return ms
    scale = np.where(blind, (r_body + _BLIND_ZONE_GAP_M) / np.maximum(norms, 1e-12), 1.0)
    return replace(ms, points=ms.points * scale[:, None])


class Planner:
    """Computes D and W per scan; remembers the stall detector's progress and the jam state.

    rng: the Generator of the jam resolver's random waits (None: one seeded with
    ``params.rng_seed``, so that a seeded run reproduces).
    """

    def __init__(self, params: NavigatorParams, rng: np.random.Generator | None = None) -> None:
        self._p = params
        self._best: float | None = None  # smallest |W - T| (m) since the last progress
        self._best_stamp = 0.0  # scan stamp (s) at which it was reached
        self._stall_since: float | None = None  # stamp the side-biased rule took over
        self._jam = JamResolver(params, np.random.default_rng(params.rng_seed)
                                if rng is None else rng)

    @property
    def jam_phase(self) -> JamPhase:
        """``"clear"``, or the jam resolver's ``"retreat"`` / ``"wait"`` (agent/liveness.py)."""
        return self._jam.phase

    def reset(self) -> None:
        """Forget stall progress (new goal, or a new route point).

        A retreat or wait in progress goes on: the others rely on this robot keeping out of
        the way for its drawn time, and cutting it short would bring the symmetry back.
        """
        self._best = None
        self._stall_since = None
        self._jam.goal_changed()

    def plan(self, scan: ScanInput, goal: np.ndarray, stamp: float,
             movers: Movers | None = None, to_go: float | None = None,
             map_points: np.ndarray | None = None) -> PlanResult:
        """Plan on one scan; goal (2,) m in the scan frame, stamp (s) of the scan; movers:
        the tracked moving bodies in the scan frame, for the look-ahead and the escape
        (None: neither, the paper's rule alone); to_go (m): when ``goal`` is a route's way
        point, the route's length left to the real goal, which the jam detector measures
        progress by (a way point handed over just ahead of the robot shows none; None:
        ``goal`` is the real goal); map_points (K, 2) m in the scan frame: the static map's
        geometry, static obstacles beside the scan's returns (None: none).

        Raises InvalidScanError / InvalidGoalError; never returns NaN.
        """
        p = self._p
        g = validate_goal(goal)
        if to_go is not None and not (math.isfinite(to_go) and to_go >= 0.0):
            raise InvalidGoalError(f"to_go must be finite and >= 0, got {to_go!r}")
        ms = measurement_points(scan, p)
        if map_points is not None:
            ms = with_static_points(ms, map_points)
        bearing = math.atan2(g[1], g[0])
        directions = np.concatenate((scan.angles(), (bearing,)))
        goal_idx = directions.shape[0] - 1
        # the beams' rows are fixed per scan layout; only the goal bearing's is new
        basis = np.concatenate([scan.basis(), direction_basis(directions[goal_idx:])])

        # bodies called static may creep below the static threshold: they are grown by it
        creep = (p.perception.static_speed_mps * p.certified_horizon
                 if p.perception.enabled else 0.0)

        def d_for(points: MeasurementSet, radius: float) -> np.ndarray:
            return compute_D(
                points, directions, radius, p.certified_horizon, p.velocity_mode, p.v_max_obstacle,
                p.range_max, basis=basis, static_creep_m=creep,
            )

        status = "ok"
        # Never plan an obstacle into the LiDAR's blind zone: a reading below range_min
        # is only known to be "at range_min or closer", so once inside it the robot
        # would creep on an optimistic range.
        D = d_for(ms, p.clearance_radius)
        if not np.maximum.reduce(D) > 0.0:
            # The margin-free retry lets a crowded robot move away, never closer: a
            # too-close point is put where it may really be, just outside the body.
            D = d_for(_blind_zone_pulled_in(ms, p.range_min, p.r_body),
                      p.r_body + _RELAXED_GAP_M)
            # ... and only away from everything that is (or within the horizon comes) closer
            # than the clearance: no ray with a positive component towards any of it
            close = _close_points(ms, p.clearance_radius, p.certified_horizon)
            if close.shape[0]:
                towards = (basis[:, :2] @ close.T > 0.0).any(axis=1)
                D = np.where(towards, 0.0, D)
            status = "margin_relaxed"
        if not np.maximum.reduce(D) > 0.0:
            self._stall_since = None
            escape = self._escape(ms, directions, basis, bearing, movers)
            if escape is not None:
                return escape
            return PlanResult(directions, D, np.zeros(2), 0.0, "holding", False)

        goal_norm = float(math.hypot(g[0], g[1]))
        if D[goal_idx] >= goal_norm:
            dodged = self._dodge(D, directions, basis, bearing, movers, goal_idx, goal_norm)
            if dodged is not None:
                return dodged
            # exact latch: W = T itself, not s*u with its rounding
            waypoint, dist = g.copy(), 0.0
            status = "latched" if status == "ok" else status
        else:
            aim = g
            if (p.yield_angle_deg > 0.0 and D[goal_idx] < min(goal_norm, p.yield_distance_m)
                    and _mover_ahead(ms, bearing, p.yield_distance_m + p.r_inflated)):
                # Blocked close ahead: aim a little to the right of the goal. Every robot
                # doing so on its own turns a face-to-face jam into a roundabout.
                c, s_ = math.cos(-math.radians(p.yield_angle_deg)), math.sin(
                    -math.radians(p.yield_angle_deg))
                aim = np.array([c * g[0] - s_ * g[1], s_ * g[0] + c * g[1]])
            allowed = self._clear_ahead(D, aim, basis, movers)
            n, s, _ = closest_on_rays(directions, D, aim, basis=basis, allowed=allowed)
            dodged = (self._dodge(D, directions, basis, bearing, movers, n, s)
                      if allowed is None else None)
            if dodged is not None:
                return dodged
            if status == "margin_relaxed" and s == 0.0:
                # crowded, and no move away from the close points gains towards the goal:
                # back away as far as the relaxed set allows
                n, s = int(D.argmax()), float(D.max())
            waypoint = s * np.array([math.cos(directions[n]), math.sin(directions[n])])
            dist = float(math.hypot(g[0] - waypoint[0], g[1] - waypoint[1]))

        step = self._stall_fallback(ms, directions, basis, D, bearing, goal_norm, to_go,
                                    dist, stamp)
        if step is not None:
            n, s = step
            waypoint = s * np.array([math.cos(directions[n]), math.sin(directions[n])])
            status = "stalled"

        reverse = choose_reverse(_ORIGIN_POSE, waypoint, p.forward_only)
        radius = float(math.hypot(waypoint[0], waypoint[1]))
        return PlanResult(directions, D, waypoint, radius, status, reverse)

    def _clear_ahead(self, D: np.ndarray, aim: np.ndarray, basis: np.ndarray,
                     movers: Movers | None) -> np.ndarray | None:
        """Rays whose greedy waypoint is a move that stays clear of the fast movers over the
        look-ahead, or None (every ray: the paper's rule).

        Fast: more than 1.5 v_max, movers the robot cannot get away from within its own
        certificate (people walking); the fleet's robots (at most v_max) are left to the
        certificate and the right-of-way rule, so that robots never wait for each other to
        pass. None when no waypoint meets a fast mover, and when every move does: then the
        certified rule alone, and the escape once no disc is left. (Taking the move that
        meets them latest instead sent robots sideways into other walkers' lines:
        hall_straight seed 0, 54 contacts with it, 23 without; deploy/docs/navigator.md.)
        Only a choice among certified waypoints (each within its D), so the one-period
        certificate is untouched."""
        p = self._p
        if movers is None or p.lookahead_s <= 0.0:
            return None
        fast = movers.faster_than(PERSON_SPEED_FACTOR * p.v_max)
        if len(fast) == 0:
            return None
        reach = np.minimum(np.maximum(aim[0] * basis[:, 0] + aim[1] * basis[:, 1], 0.0), D)
        ttc = contact_times(basis, reach, fast, p.r_inflated, p.v_max, p.lookahead_s)
        if np.isinf(ttc).all():
            return None
        # a move, not a wait: standing still is what gets the robot walked into
        clear = np.isinf(ttc) & (reach > 0.0)
        return clear if clear.any() else None

    def _dodge(self, D: np.ndarray, directions: np.ndarray, basis: np.ndarray, bearing: float,
               movers: Movers | None, n: int, s: float) -> PlanResult | None:
        """The plan of :func:`agent.lookahead.dodge_move` out of the way of this scan's
        people, when the dodge is on (``dodge_step_m`` > 0) and the greedy waypoint (ray
        ``n``, ``s`` m) meets one; else None."""
        p = self._p
        if movers is None or p.lookahead_s <= 0.0 or p.dodge_step_m <= 0.0:
            return None
        move = dodge_move(basis, directions, D, bearing, movers.people(p.v_max), (n, s), p)
        if move is None:
            return None
        k, reach = move
        waypoint = reach * np.array([math.cos(directions[k]), math.sin(directions[k])])
        return PlanResult(directions, D, waypoint, reach, "dodge",
                          choose_reverse(_ORIGIN_POSE, waypoint, p.forward_only))

    def _escape(self, ms: MeasurementSet, directions: np.ndarray, basis: np.ndarray,
                bearing: float, movers: Movers | None) -> PlanResult | None:
        """No certified disc: the move that keeps the static constraints and puts off the
        predicted contact with the movers longest, or None (hold) when none puts it off.

        Static constraints: every point not on a moving track (walls, standing bodies and
        tracks whose velocity is not trusted yet) bounds the move as in the paper's static
        rule; only the movers are left out of the disc, so the move is certified against
        what stands, not against who walks (deploy/docs/navigator.md)."""
        p = self._p
        if movers is None or len(movers) == 0 or p.escape_step_m <= 0.0:
            return None
        keep = ~ms.moving
        static = MeasurementSet(points=ms.points[keep],
                                velocities=np.zeros((int(np.count_nonzero(keep)), 2)),
                                moving=np.zeros(int(np.count_nonzero(keep)), dtype=bool),
                                unconfirmed=np.zeros(int(np.count_nonzero(keep)), dtype=bool))
        d_static = compute_D(static, directions, p.clearance_radius,
                             p.certified_horizon, p.velocity_mode, p.v_max_obstacle,
                             p.range_max, basis=basis)
        reach = np.minimum(d_static, p.escape_step_m)
        if not np.maximum.reduce(reach) > 0.0:
            return None
        ttc = contact_times(basis, reach, movers, p.r_inflated, p.v_max, p.lookahead_s)
        stay = contact_times(basis[:1], np.zeros(1), movers, p.r_inflated, p.v_max,
                             p.lookahead_s)[0]
        ttc = np.where(reach > 0.0, ttc, -np.inf)
        best = float(ttc.max())
        if not best > stay:
            return None
        # among the moves that put contact off longest: the longest, towards the goal
        rel = wrap_angle(directions - bearing)
        score = np.where(ttc >= best, reach * (2.0 + np.cos(rel)), -np.inf)
        n = int(score.argmax())
        waypoint = reach[n] * np.array([math.cos(directions[n]), math.sin(directions[n])])
        reverse = choose_reverse(_ORIGIN_POSE, waypoint, p.forward_only)
        return PlanResult(directions, d_static, waypoint, float(reach[n]), "escape", reverse)

    def _stall_fallback(self, ms: MeasurementSet, directions: np.ndarray, basis: np.ndarray,
                        D: np.ndarray, bearing: float, goal_norm: float,
                        to_go: float | None, dist: float,
                        stamp: float) -> tuple[int, float] | None:
        """Ray and distance (m) of the stall fallback's waypoint, or None (the greedy W);
        goal_norm (m): to the planner's goal; to_go (m): the route's length left to the real
        goal when the planner's goal is a way point (None: it is the real goal).

        A jam (no progress for two stall_time_s with a tracked body in the way) is the jam
        resolver's: retreat, random wait, resume (agent/liveness.py). Any other stall gets
        the right side step for stall_time_s. Every waypoint is ``s u_n`` with ``s <= D_n``.
        """
        if dist == 0.0 and to_go is None:
            self._jam.abort(stamp, goal_norm)  # the goal is in reach: nothing to resolve
            self._stalled(dist, stamp)
            return None
        # a way point in reach is no goal: robots jam in the door their route points through
        was_jammed = self._jam.phase != "clear"
        jam = self._jam.update(stamp, ms, basis, D, bearing,
                               goal_norm if to_go is None else to_go)
        if jam is not None:
            return jam.n, jam.s
        if was_jammed:
            # the jam is over: the greedy rule gets a fresh stall_time_s from here
            self._best, self._best_stamp, self._stall_since = dist, stamp, None
            return None
        if self._stalled(dist, stamp):
            return side_step(directions, D, bearing, _SIDE_STEP_M)
        return None

    def _stalled(self, dist: float, stamp: float) -> bool:
        """Update the stall detector with the greedy |W - T|; True while the fallback is on."""
        p = self._p
        if self._best is None or stamp < self._best_stamp or dist < self._best - p.stall_progress_m:
            self._best, self._best_stamp, self._stall_since = dist, stamp, None
            return False
        if dist == 0.0:
            return False
        if self._stall_since is None:
            if stamp - self._best_stamp < p.stall_time_s:
                return False
            self._stall_since = stamp
        if stamp - self._stall_since >= p.stall_time_s:
            # the fallback had its turn without progress: give the greedy rule another
            self._best, self._best_stamp, self._stall_since = dist, stamp, None
            return False
        return True
