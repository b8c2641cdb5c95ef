"""ORCA as one robot without communication runs it: RVO2 (via ``pyrvo``) on the robot's own
scan and tracks, then a heading-tracking conversion to the unicycle's (v, omega).

ORCA: J. van den Berg, S. J. Guy, M. Lin, D. Manocha, "Reciprocal n-body collision
avoidance", ISRR 2009 (Springer STAR 70, 2011); the library is its reference
implementation. Nothing here reimplements it: every planning step builds an RVO2 simulator
in a frame centred on the robot with the world's axes (RVO2 computes in float32, which
keeps millimetres only near the origin) and holds

* the robot: radius ``r_inflated`` (body plus margin), maximum speed ``v_max``, current
  velocity = the holonomic velocity it was told to follow since the last scan, preferred
  velocity towards the goal, turned ``symmetry_break_rad`` to the right
  (:func:`preferred_velocity`; see :class:`agent.baselines.params.OrcaParams`);
* one agent per track of the robot's own perception within ``neighbor_dist_m``, at the
  sensed position, velocity and radius; never anything another robot sent. Their
  preferred velocity is their sensed velocity: no neighbour is assumed to steer for this
  robot's sake. RVO2's ORCA lines still give this robot only half of each avoidance
  (the reciprocal share is fixed in the library), which is what ORCA assumes and is exactly
  right only against another ORCA robot; against a body that does not avoid it is the
  baseline's known weakness, kept as it is;
* the scan's static structure (beams not on a tracked body) as two-vertex obstacles
  (:func:`static_segments`): RVO2 closes every vertex list into a polygon, so a wall is
  given as the chords of its returns (simplified within ``wall_tolerance_m``), each a
  segment RVO2 sees from both sides. A reading at range_min or closer (the LiDAR's blind
  zone) is put just inside the robot's radius (:func:`blind_zone_pulled_in`).

One ``doStep`` with the scan period as time step yields the velocity held until the next
scan. Converting it to a unicycle command (:func:`unicycle_command`) is the usual heading
tracking of holonomic crowd-navigation policies: drive at the velocity's projection on the
heading, turn towards it at ``k_heading`` rad/s per rad of error, on the spot beyond
``turn_in_place_rad``. It is the tracking law of Kanayama et al., "A stable tracking
control method for an autonomous mobile robot" (ICRA 1990) with zero position error, its
orientation term ``v_r k sin(e)`` replaced by ``k e`` so that a slow velocity is still
turned to.
ORCA's collision-freedom holds for the holonomic velocity only; the unicycle deviates from
it while turning, which Alonso-Mora et al., "Optimal reciprocal collision avoidance for
multiple non-holonomic robots" (DARS 2010) bound by enlarging the radius (NH-ORCA). This
baseline does not: the margin beyond r_body is its only allowance for the tracking error.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pyrvo

from agent.errors import InvalidParamsError
from agent.navigator import goal_reached, sense, validate_pose
from agent.params import NavigatorParams
from agent.planner import PlanResult, validate_goal
from agent.scan import ScanInput

__all__ = [
    "OrcaNavigator",
    "UnicycleConverter",
    "blind_zone_pulled_in",
    "make_unicycle_converter",
    "neighbour_agents",
    "orca_velocity",
    "preferred_velocity",
    "simplified_chain",
    "static_segments",
    "unicycle_command",
]

_EMPTY = np.zeros(0)
_TWO_PI = 2.0 * math.pi
#: m/s: an ORCA velocity below this is "stand still" (far below the base's resolution)
_STILL_MPS = 1e-3
#: m: a reading at range_min or closer is put this far inside the robot's ORCA radius
_BLIND_INSIDE_M = 1e-3


def preferred_velocity(position: np.ndarray, goal: np.ndarray, v_max: float,
                       slowdown_s: float, right_bias_rad: float = 0.0) -> np.ndarray:
    """Velocity (2,) m/s towards goal (2,) m from position (2,) m, both world frame,
    turned right_bias_rad clockwise.

    Speed ``min(v_max, distance / slowdown_s)``: full speed until ``v_max * slowdown_s``
    from the goal, then slowing so that no step overshoots it; zero at the goal.
    """
    delta = np.asarray(goal, dtype=float) - np.asarray(position, dtype=float)
    dist = math.hypot(delta[0], delta[1])
    if dist == 0.0:
        return np.zeros(2)
    c, s = math.cos(right_bias_rad), math.sin(right_bias_rad)
    toward = np.array([c * delta[0] + s * delta[1], -s * delta[0] + c * delta[1]])
    return toward * (min(v_max, dist / slowdown_s) / dist)


def _segment_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance (S,) m from the origin to the segments a (S, 2) - b (S, 2)."""
    ab = b - a
    length_sq = np.einsum("ij,ij->i", ab, ab)
    t = np.clip(-np.einsum("ij,ij->i", a, ab) / np.where(length_sq > 0.0, length_sq, 1.0),
                0.0, 1.0)
    closest = a + t[:, None] * ab
    return np.hypot(closest[:, 0], closest[:, 1])


def simplified_chain(chain: np.ndarray, tol: float) -> np.ndarray:
    """Vertices (V, 2) of a polyline within tol (m) of every point of chain (N, 2) m.

    Iterative end-point fit (Ramer-Douglas-Peucker): a piece is split at the point
    farthest from its chord (the segment, not its line) while that distance exceeds tol.
    The vertices are a subset of the chain's points in order, first and last kept; a
    closed piece (first == last) is always split.
    """
    n = chain.shape[0]
    if n <= 2:
        return chain
    xs, ys = chain[:, 0], chain[:, 1]
    xl, yl = xs.tolist(), ys.tolist()
    keep = np.zeros(n, dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, n - 1)]
    tol_sq = tol * tol
    while stack:  # scalar chord, numpy only over the piece: this runs per split
        a, b = stack.pop()
        if b - a < 2:
            continue
        cx, cy = xl[b] - xl[a], yl[b] - yl[a]
        ix, iy = xs[a + 1:b] - xl[a], ys[a + 1:b] - yl[a]
        length_sq = cx * cx + cy * cy
        if length_sq > 0.0:
            # distance to the chord as a segment: a point beyond its ends is not covered
            t = np.minimum(np.maximum((ix * cx + iy * cy) / length_sq, 0.0), 1.0)
            ix, iy = ix - t * cx, iy - t * cy
        dist_sq = ix * ix + iy * iy
        m = int(dist_sq.argmax())
        if dist_sq[m] > tol_sq or length_sq == 0.0:
            keep[a + 1 + m] = True
            stack.extend(((a, a + 1 + m), (a + 1 + m, b)))
    return chain[keep]


def static_segments(points: np.ndarray, static: np.ndarray, full_turn: bool, join_gap: float,
                    reach: float, beam_spacing: float, tol: float) -> np.ndarray:
    """Obstacle segments (S, 2, 2) m for RVO2 from scan points in beam order.

    points (M, 2) m relative to the robot (any fixed axes); static (M,) bool: the points
    that are structure, not a tracked body. Consecutive static points (the last and the
    first too when the scan is a full turn) at most ``join_gap`` apart form a chain: a gap
    the robot cannot pass anyway loses no free space. Each chain is simplified within tol
    (m, :func:`simplified_chain`; RVO2's obstacle preprocessing grows faster than the
    square of the segment count) and given as its chords. A static point in no chain
    becomes a segment across its beam as wide as the beam's footprint (range times
    ``beam_spacing`` rad). Only segments within ``reach + tol`` (m) of the robot are
    returned (a point within reach may lie tol from its chord): RVO2 ignores obstacles
    beyond ``time_horizon_obst * v_max + radius``.
    """
    m = points.shape[0]
    if m == 0:
        return np.zeros((0, 2, 2))
    # a segment within reach has both ends within reach + join_gap: only those can matter
    static = static & (np.hypot(points[:, 0], points[:, 1]) <= reach + join_gap)
    nxt = np.roll(np.arange(m), -1)
    link = static & static[nxt] & (np.hypot(*(points[nxt] - points).T) <= join_gap)
    if not full_turn or m == 1:
        link[-1] = False
    linked_in = np.roll(link, 1)  # linked_in[i]: point i - 1 is joined to point i
    pieces = []
    starts = np.flatnonzero(link & ~linked_in).tolist()
    if not starts and link.all():
        starts = [0]  # one closed ring all round the robot: break it open at beam 0
    link_l = link.tolist()
    for first in starts:
        idx = [first]
        j = first
        while link_l[j]:
            j = (j + 1) % m
            idx.append(j)
            if j == first:
                break
        vertices = simplified_chain(points[idx], tol)
        pieces.append(np.stack([vertices[:-1], vertices[1:]], axis=1))
    alone = static & ~link & ~linked_in
    if np.count_nonzero(alone):
        p = points[alone]
        rng = np.maximum(np.hypot(p[:, 0], p[:, 1]), 1e-9)
        half = 0.5 * np.maximum(rng * beam_spacing, 1e-3)  # >= 1 mm: RVO2 divides by it
        across = np.stack([-p[:, 1], p[:, 0]], axis=1) * (half / rng)[:, None]
        pieces.append(np.stack([p - across, p + across], axis=1))
    if not pieces:
        return np.zeros((0, 2, 2))
    seg = np.concatenate(pieces)
    return seg[_segment_distance(seg[:, 0], seg[:, 1]) <= reach + tol]


def blind_zone_pulled_in(points: np.ndarray, range_min: float, inside: float) -> np.ndarray:
    """points (M, 2) m (robot at the origin) with those read at range_min or closer moved
    in along their beam to ``min(range_min, inside)`` m.

    Such a reading only says "range_min or closer" (REP-117), and it stays the same while
    the robot closes in, so taken at range_min ORCA would let the robot creep into what it
    cannot see. Just inside the robot's ORCA radius, RVO2 treats it as a contact and never
    picks a velocity towards it.
    """
    norms = np.hypot(points[:, 0], points[:, 1])
    blind = norms <= range_min * (1.0 + 1e-9)
    if not np.count_nonzero(blind):
        return points
    target = max(min(range_min, inside), 1e-3)
    scale = np.where(blind, target / np.maximum(norms, 1e-12), 1.0)
    return points * scale[:, None]


def neighbour_agents(scan: ScanInput, position: np.ndarray, neighbor_dist: float,
                     max_trusted_speed: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(positions (K, 2) m relative to position (2,), velocities (K, 2) m/s, radii (K,) m)
    of the scan's tracks (world frame) whose centre is within neighbor_dist of the robot.

    A velocity is used only for a confirmed track not faster than max_trusted_speed; other
    tracks are present at zero velocity (their estimate is not trusted yet).
    """
    tracks = scan.tracks
    if tracks is None or tracks.positions.shape[0] == 0:
        return np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0)
    rel = np.asarray(tracks.positions, dtype=float) - position
    vel = np.asarray(tracks.velocities, dtype=float)
    radii = np.asarray(tracks.radii, dtype=float)
    near = np.hypot(rel[:, 0], rel[:, 1]) <= neighbor_dist
    near &= np.isfinite(rel).all(axis=1) & np.isfinite(radii) & (radii > 0.0)
    trusted = (np.asarray(tracks.confirmed, dtype=bool) & np.isfinite(vel).all(axis=1)
               & (np.hypot(vel[:, 0], vel[:, 1]) <= max_trusted_speed))
    vel = np.where(trusted[:, None], vel, 0.0)
    return rel[near], vel[near], radii[near]


def orca_velocity(velocity: np.ndarray, preferred: np.ndarray, radius: float, v_max: float,
                  neighbours: tuple[np.ndarray, np.ndarray, np.ndarray],
                  segments: np.ndarray, time_step: float, neighbor_dist: float,
                  max_neighbors: int, time_horizon: float,
                  time_horizon_obst: float) -> np.ndarray:
    """RVO2's new velocity (2,) m/s for a robot at the origin after one doStep.

    velocity, preferred (2,) m/s: current and preferred velocity; radius (m), v_max (m/s);
    neighbours as returned by :func:`neighbour_agents` (relative to the robot); segments
    (S, 2, 2) m obstacle segments relative to the robot; time_step (s). The neighbours are
    RVO2 agents whose preferred velocity is their current one and who look at nobody
    (their own new velocity is discarded).
    """
    sim = pyrvo.RVOSimulator()
    sim.set_time_step(time_step)
    for a, b in segments.tolist():
        sim.add_obstacle([a, b])
    sim.process_obstacles()
    me = sim.add_agent((0.0, 0.0), neighbor_dist, max_neighbors, time_horizon,
                       time_horizon_obst, radius, v_max, velocity.tolist())
    sim.set_agent_pref_velocity(me, preferred.tolist())
    for p, v, r in zip(*(x.tolist() for x in neighbours), strict=True):
        # maxNeighbors 0: a neighbour's own reaction is never used, so skip computing it
        other = sim.add_agent(p, neighbor_dist, 0, time_horizon, time_horizon_obst, r,
                              math.hypot(v[0], v[1]) + _STILL_MPS, v)
        sim.set_agent_pref_velocity(other, v)
    sim.do_step()
    out = sim.get_agent_velocity(me)
    return np.array([out.x, out.y], dtype=float)


def unicycle_command(velocity: np.ndarray, yaw: float, v_max: float, w_max: float,
                     k_heading: float, turn_in_place_rad: float) -> tuple[float, float]:
    """(v m/s, omega rad/s) of a forward-only unicycle at heading yaw (rad) following the
    holonomic velocity (2,) m/s (world frame).

    Heading error e = wrap(atan2(velocity) - yaw); ``omega = clip(k_heading e, +-w_max)``;
    ``v = min(|velocity| cos e, v_max)``, or 0 when ``|e| > turn_in_place_rad`` (turn on
    the spot). A zero velocity gives (0, 0).
    """
    speed = math.hypot(float(velocity[0]), float(velocity[1]))
    if speed == 0.0:
        return 0.0, 0.0
    # math.remainder is exact: the error lies in [-pi, pi]
    err = math.remainder(math.atan2(float(velocity[1]), float(velocity[0])) - yaw, _TWO_PI)
    omega = min(w_max, max(-w_max, k_heading * err))
    if abs(err) > turn_in_place_rad:
        return 0.0, omega
    return min(v_max, max(0.0, speed * math.cos(err))), omega


UnicycleConverter = Callable[[np.ndarray, float], tuple[float, float]]


def make_unicycle_converter(v_max: float, w_max: float, k_heading: float,
                            turn_in_place_rad: float) -> UnicycleConverter:
    """Check limits and gains once; return ``(velocity (2,), yaw) -> (v, omega)`` of
    :func:`unicycle_command`, which keeps ``0 <= v <= v_max`` and ``|omega| <= w_max``."""
    for name, value in (("v_max", v_max), ("w_max", w_max), ("k_heading", k_heading),
                        ("turn_in_place_rad", turn_in_place_rad)):
        if not (math.isfinite(value) and value > 0.0):
            raise InvalidParamsError(f"{name} must be finite and > 0, got {value}")
    if turn_in_place_rad > math.pi / 2:
        raise InvalidParamsError(f"turn_in_place_rad must be at most pi/2, got "
                                 f"{turn_in_place_rad}")

    def convert(velocity: np.ndarray, yaw: float) -> tuple[float, float]:
        return unicycle_command(velocity, yaw, v_max, w_max, k_heading, turn_in_place_rad)

    return convert


class OrcaNavigator:
    """Goal and held ORCA velocity of one robot; the Navigator interface.

    on_scan runs one ORCA step on the scan (see the module docstring) and holds the new
    velocity (world frame) until the next scan; on_pose steers the unicycle along it from
    the current heading. No goal, no scan yet, :meth:`hold`, "holding" (ORCA says stand
    still) or arrival: (0, 0).
    """

    #: no people rule here (agent/lookahead.py drives_towards is the invariant set's)
    stops_towards_people = 0

    def __init__(self, params: NavigatorParams) -> None:
        self._p = params
        o = params.orca
        self._convert = make_unicycle_converter(params.v_max, params.w_max, o.k_heading,
                                                o.turn_in_place_rad)
        self._radius = params.r_inflated
        self._period = 1.0 / params.scan_rate_hz
        # a gap narrower than the inflated body cannot be passed: join it into a wall
        self._join_gap = 2.0 * self._radius
        # RVO2's own obstacle range (time_horizon_obst * v_max + radius)
        self._reach = o.time_horizon_obst_s * params.v_max + self._radius
        self._goal: np.ndarray | None = None
        self._held: np.ndarray | None = None  # (2,) m/s world frame, None: none to follow
        self._estimate = np.zeros(2)  # the velocity the robot was last told to follow
        self._waypoint: np.ndarray | None = None

    @property
    def velocity(self) -> np.ndarray | None:
        """The held ORCA velocity (2,) m/s world frame, or None."""
        return None if self._held is None else self._held.copy()

    @property
    def waypoint_world(self) -> np.ndarray | None:
        """Where the held velocity leads (2,) m world frame in one scan period, or None."""
        return None if self._waypoint is None else self._waypoint.copy()

    @property
    def radius(self) -> float:
        """No invariant set: always 0."""
        return 0.0

    def set_goal(self, goal_xy: np.ndarray) -> None:
        """Set the goal (2,) m world frame; raises InvalidGoalError."""
        self._goal = validate_goal(goal_xy).copy()

    def hold(self) -> None:
        """Forget the velocity: on_pose returns (0, 0) until the next scan."""
        self._held = None
        self._waypoint = None
        self._estimate = np.zeros(2)

    def arrived(self, pose: np.ndarray) -> bool:
        return goal_reached(self._goal, pose, self._p.goal_tolerance)

    def on_scan(self, scan: ScanInput, pose_at_stamp: np.ndarray,
                stamp: float) -> PlanResult | None:
        """One ORCA step at the scan's pose; None without a goal; raises InvalidScanError."""
        sensed = sense(scan, pose_at_stamp, self._goal, self._p, self.hold)
        if sensed is None:
            return None
        pose, ms = sensed
        p, o = self._p, self._p.orca
        c, s = math.cos(pose[2]), math.sin(pose[2])
        pts = blind_zone_pulled_in(ms.points, p.range_min, self._radius - _BLIND_INSIDE_M)
        pts = pts @ np.array([[c, s], [-s, c]])  # scan frame -> world axes
        static = ~ms.bodies if ms.bodies is not None else np.ones(pts.shape[0], dtype=bool)
        spacing = abs(float(scan.angle_increment))
        n_beams = np.asarray(scan.ranges).shape[0]
        full_turn = spacing * n_beams >= _TWO_PI - 0.5 * spacing
        segments = static_segments(pts, static, full_turn, self._join_gap, self._reach,
                                   spacing, o.wall_tolerance_m)
        neighbours = neighbour_agents(scan, pose[:2], o.neighbor_dist_m,
                                      p.perception.max_speed_mps)
        preferred = preferred_velocity(pose[:2], self._goal, p.v_max, o.goal_slowdown_s,
                                       o.symmetry_break_rad)
        u = orca_velocity(self._estimate, preferred, self._radius, p.v_max, neighbours,
                          segments, self._period, o.neighbor_dist_m, o.max_neighbors,
                          o.time_horizon_s, o.time_horizon_obst_s)
        speed = math.hypot(u[0], u[1])
        goal_dist = math.hypot(self._goal[0] - pose[0], self._goal[1] - pose[1])
        if not math.isfinite(speed) or speed < _STILL_MPS:
            u = np.zeros(2)
            status = "holding"
        else:
            if speed > p.v_max:  # float32 rounding in RVO2
                u *= p.v_max / speed
            # "latched": the preferred velocity is the final approach to the goal itself
            status = "latched" if goal_dist <= p.v_max * o.goal_slowdown_s else "ok"
        self._held = u
        self._estimate = u.copy()
        step = u * self._period
        self._waypoint = pose[:2] + step
        local = np.array([c * step[0] + s * step[1], -s * step[0] + c * step[1]])
        return PlanResult(_EMPTY, _EMPTY, local, 0.0, status, False)

    def on_pose(self, pose: np.ndarray, stamp: float | None = None) -> tuple[float, float]:
        """(v m/s, omega rad/s) following the held velocity from this pose (3,) world."""
        p = validate_pose(pose)
        if self._goal is None or self._held is None:
            return 0.0, 0.0
        if self.arrived(p):
            self._estimate = np.zeros(2)  # the robot stops: ORCA starts from rest next time
            return 0.0, 0.0
        return self._convert(self._held, float(p[2]))
