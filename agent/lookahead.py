"""Looking past the planning period: predicted contacts with movers, per candidate waypoint.

The invariant set certifies one planning period; a person 3 m away walking straight at the
robot is outside it for seconds and then suddenly everywhere. Here every mover (a confirmed
moving track of the robot's own perception) walks on at its estimated velocity, its clearance
growing with its speed uncertainty, and the robot (after turning to it, when asked) drives
straight to each candidate waypoint at v_max and waits there. :func:`contact_times` gives, per
candidate, the first time within the look-ahead that the two come closer than the clearance.
The planner uses it only to choose among waypoints it has already certified (agent/planner.py:
the greedy rule's, or a dodge out of a walker's way), and, when no certified waypoint exists,
to choose an escape that keeps the static constraints (deploy/docs/navigator.md, "Looking
ahead, dodging and escaping").
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from agent.errors import InvalidParamsError
from agent.params import NavigatorParams
from agent.perception.pipeline import TrackSnapshot
from schemas.angles import wrap_angle

__all__ = [
    "PERSON_MEMORY_S",
    "PERSON_MEMORY_SCANS",
    "PERSON_SPEED_FACTOR",
    "Movers",
    "PeopleInReach",
    "PeopleWatch",
    "contact_times",
    "dodge_move",
    "drives_towards",
    "movers_in_scan_frame",
    "turn_times",
]

#: number of intervals the look-ahead is cut into (the relative motion is linear in each;
#: the k-th ends at lookahead * (k / _STEPS)^2: 21 ms first, 0.48 s last over 3 s)
_STEPS = 12
#: sigma multiple of the speed uncertainty added to the clearance per second ahead
_SIGMAS = 2.0
#: movers faster than this times the robot's v_max are people: the fleet's robots never are
PERSON_SPEED_FACTOR = 1.5
#: s a track stays a person after it last read as one. A constant-velocity filter's velocity
#: lags a walker who turns round by two to three scans, reading slow in between
#: (hall_straight seed 8: 0.62, 0.36, -0.04 m/s over 0.4 s for a walker turning at 0.6 m/s),
#: exactly when they come back at the robot
PERSON_MEMORY_S = 1.0
#: scans a track must read as a person in (gaps under PERSON_MEMORY_S) before it is
#: remembered as one: walkers do for hundreds, while robots beside a door's posts read as
#: fast on noise for up to 21 (doorway seed 2); remembered after 1 or 3 such scans, robots
#: stopped for each other (doorway seed 0: 61.9 and 65.1 s against 56.6)
PERSON_MEMORY_SCANS = 25


@dataclass(frozen=True)
class Movers:
    """Movers in the scan frame: positions (K, 2) m, velocities (K, 2) m/s, radii (K,) m,
    speed_std (K,) m/s (1 sigma)."""

    positions: np.ndarray
    velocities: np.ndarray
    radii: np.ndarray
    speed_std: np.ndarray

    @classmethod
    def none(cls) -> Movers:
        return cls(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0))

    def __len__(self) -> int:
        return int(self.positions.shape[0])

    def faster_than(self, speed: float) -> Movers:
        """The movers moving faster than ``speed`` m/s."""
        return self._keep(np.hypot(self.velocities[:, 0], self.velocities[:, 1]) > speed)

    def people(self, v_max: float) -> Movers:
        """The movers that read as people beside a fleet of robots of ``v_max`` m/s (the
        rule of :class:`PeopleWatch`, on this scan alone)."""
        speed = np.hypot(self.velocities[:, 0], self.velocities[:, 1])
        return self._keep(_reads_as_person(speed, self.speed_std,
                                           np.ones(speed.shape, dtype=bool), v_max))

    def _keep(self, keep: np.ndarray) -> Movers:
        return Movers(self.positions[keep], self.velocities[keep], self.radii[keep],
                      self.speed_std[keep])


def movers_in_scan_frame(tracks: TrackSnapshot | None, pose: np.ndarray,
                         min_speed: float) -> Movers:
    """The confirmed tracks moving at ``min_speed`` m/s or more, moved from the world frame
    into the scan frame of ``pose`` (3,) [x, y, yaw]."""
    if tracks is None or tracks.ids.shape[0] == 0:
        return Movers.none()
    speed = np.hypot(tracks.velocities[:, 0], tracks.velocities[:, 1])
    keep = tracks.confirmed & (speed >= min_speed)
    if not np.count_nonzero(keep):
        return Movers.none()
    c, s = math.cos(pose[2]), math.sin(pose[2])
    rot = np.array([[c, s], [-s, c]])  # world -> scan frame
    rel = (tracks.positions[keep] - pose[:2]) @ rot.T
    vel = tracks.velocities[keep] @ rot.T
    std = (np.zeros(int(np.count_nonzero(keep))) if tracks.speed_std is None
           else tracks.speed_std[keep].copy())
    return Movers(rel, vel, tracks.radii[keep].copy(), std)


def contact_times(basis: np.ndarray, reach: np.ndarray, movers: Movers, clearance: float,
                  v_robot: float, lookahead_s: float,
                  delay: np.ndarray | None = None) -> np.ndarray:
    """First predicted contact time (s) per candidate; inf when none within ``lookahead_s``.

    basis (N, 3) rows ``[cos, sin, 1]`` of the candidate directions; reach (N,) m: the
    waypoint ``reach_n u_n``; clearance (m): the robot's radius plus margin; delay (N,) s,
    default 0: how long the robot stands before it sets off (the turn towards the
    direction). The robot moves ``q(t) = clip(v_robot (t - delay_n), 0, reach_n) u_n``;
    mover k is at ``P_k + V_k t`` with radius ``r_k + 2 sigma_k t``; contact is
    ``|q - P_k(t)| <= clearance + r_k + 2 sigma_k t``. The look-ahead is cut into
    intervals, each split where the robot sets off and where it stops; in every piece the
    relative motion and the clearance are linear in time, and the first contact in it is
    solved for exactly.
    """
    n = basis.shape[0]
    out = np.full(n, np.inf)
    if len(movers) == 0 or lookahead_s <= 0.0:
        return out
    ux, uy = basis[:, 0:1], basis[:, 1:2]  # (N, 1)
    px, py = movers.positions[:, 0][None, :], movers.positions[:, 1][None, :]  # (1, K)
    vx, vy = movers.velocities[:, 0][None, :], movers.velocities[:, 1][None, :]
    base = clearance + movers.radii[None, :]
    grow = _SIGMAS * movers.speed_std[None, :]
    reach = reach[:, None]
    # finer near now, where a contact is urgent and an escape gains fractions of a second
    times = lookahead_s * np.linspace(0.0, 1.0, _STEPS + 1) ** 2
    t_go = (np.zeros_like(reach) if delay is None
            else np.asarray(delay, dtype=np.float64)[:, None])
    t_stop = t_go + (reach / v_robot if v_robot > 0.0 else np.zeros_like(reach))  # (N, 1) s

    def relative(t: np.ndarray | float) -> tuple[np.ndarray, np.ndarray]:
        s = np.clip(v_robot * (t - t_go), 0.0, reach)
        return s * ux - (px + vx * t), s * uy - (py + vy * t)

    for ta, tb in itertools.pairwise(times.tolist()):
        # split where the robot sets off (with a delay) and where it stops, where its motion
        # bends: every piece is then linear
        tm = np.clip(t_stop, ta, tb)
        pieces = ((ta, tm), (tm, tb)) if delay is None else (
            (ta, np.clip(t_go, ta, tb)), (np.clip(t_go, ta, tb), tm), (tm, tb))
        for t0, t1 in pieces:
            ax, ay = relative(t0)
            bx, by = relative(t1)
            span = t1 - t0
            first = _first_contact(ax, ay, bx - ax, by - ay, base + grow * t0, grow * span)
            hit = np.isfinite(first)
            when = np.min(np.where(hit, t0 + span * np.where(hit, first, 0.0), np.inf),
                          axis=1)  # inf where no pair meets
            out = np.where(np.isinf(out), when, out)
    return out


def turn_times(directions: np.ndarray, w_max: float, forward_only: bool) -> np.ndarray:
    """(N,) s a robot turns in place at ``w_max`` rad/s before it drives along each of
    ``directions`` (N,) rad of its own frame (x ahead): forward, or backward unless
    ``forward_only``."""
    turn = np.abs(wrap_angle(directions))
    if not forward_only:
        turn = np.minimum(turn, math.pi - turn)
    return turn / w_max


def dodge_move(basis: np.ndarray, directions: np.ndarray, D: np.ndarray, bearing: float,
               people: Movers, greedy: tuple[int, float],
               params: NavigatorParams) -> tuple[int, float] | None:
    """Ray and distance (m) of a certified move that no person is predicted to meet over the
    look-ahead, when the greedy waypoint (ray ``greedy[0]``, ``greedy[1]`` m) is; or None.

    The greedy rule looks along each ray only as far as the goal's projection, so a robot
    whose goal lies across a walker's line has no move there that keeps clear of them and
    stands (or drives on) where they walk. Here every ray is a move of up to
    ``params.dodge_step_m`` within its D (N,) m, the robot setting off once it has turned to
    it (:func:`turn_times`); the longest towards the goal (``bearing`` rad) of those no person
    meets is taken. Every waypoint is within D: the certificate is untouched
    (deploy/docs/navigator.md, "Looking ahead, dodging and escaping")."""
    if len(people) == 0:
        return None
    p = params
    delay = turn_times(directions, p.w_max, p.forward_only)
    n, s = greedy
    if math.isinf(contact_times(basis[n:n + 1], np.array([s]), people, p.r_inflated, p.v_max,
                                p.lookahead_s, delay[n:n + 1])[0]):
        return None
    reach = np.minimum(D, p.dodge_step_m)
    ttc = contact_times(basis, reach, people, p.r_inflated, p.v_max, p.lookahead_s, delay)
    clear = np.isinf(ttc) & (reach > 0.0)
    if not clear.any():
        return None
    score = np.where(clear, reach * (2.0 + np.cos(wrap_angle(directions - bearing))), -np.inf)
    best = int(score.argmax())
    return best, float(reach[best])


def _first_contact(ax: np.ndarray, ay: np.ndarray, dx: np.ndarray, dy: np.ndarray,
                   limit0: np.ndarray, dlimit: np.ndarray) -> np.ndarray:
    """Smallest s in [0, 1] with ``|a + s d| <= limit0 + s dlimit`` per pair, inf for none.

    Relative position linear in s, clearance linear in s: the boundary solves
    ``(d.d - dl^2) s^2 + 2 (a.d - l0 dl) s + (a.a - l0^2) = 0``."""
    qa = dx * dx + dy * dy - dlimit * dlimit
    qb = ax * dx + ay * dy - limit0 * dlimit  # half the linear coefficient
    qc = ax * ax + ay * ay - limit0 * limit0
    inside = qc <= 0.0
    disc = qb * qb - qa * qc
    root = np.sqrt(np.maximum(disc, 0.0))
    # the smaller root of qa s^2 + 2 qb s + qc, in the stable form qc / (-qb + root)
    # (the only root that can be the entry when the pair starts apart and approaches)
    den = -qb + root
    # entry = qc / den lies in [0, 1] iff 0 < qc <= den (qc > 0 here): divide only there
    ok = (disc >= 0.0) & (den > 0.0) & (qc <= den)
    entry = np.divide(qc, den, out=np.full_like(qc, np.inf), where=ok)
    # qa < 0: the clearance outgrows the approach, the quadratic opens downwards; its
    # entry is the same smaller root, and an end point at s = 1 covers the rest
    end = (qa + 2.0 * qb + qc) <= 0.0
    s = np.where(ok, entry, np.where(end, 1.0, np.inf))
    return np.where(inside, 0.0, s)


@dataclass(frozen=True)
class PeopleInReach:
    """The people of one scan who could reach the robot within one certificate, world
    frame: positions (K, 2) m at ``stamp`` (s), velocities (K, 2) m/s, radii (K,) m,
    reach (K,) m, the gap to the robot's body that each can close in that time, and doubt
    (K,) m/s: how far off their velocity may be (two sigma for a remembered person, whose
    velocity is changing; 0 for one who reads as a person now)."""

    positions: np.ndarray
    velocities: np.ndarray
    radii: np.ndarray
    reach: np.ndarray
    doubt: np.ndarray
    stamp: float

    @classmethod
    def none(cls) -> PeopleInReach:
        return cls(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0), np.zeros(0),
                   0.0)

    def __len__(self) -> int:
        return int(self.positions.shape[0])


def _reads_as_person(speed: np.ndarray, std: np.ndarray, confirmed: np.ndarray,
                     v_max: float) -> np.ndarray:
    """Confirmed, faster than ``PERSON_SPEED_FACTOR v_max`` and, by one sigma, than any robot
    of the fleet: robots read as fast on noise carry sigmas of 0.33-0.57 m/s at 0.33-0.45."""
    return confirmed & (speed > PERSON_SPEED_FACTOR * v_max) & (speed - std > v_max)


class PeopleWatch:
    """The people near the robot, scan after scan, with a memory of who is a person.

    A confirmed track that read as a person (confirmed, faster than ``PERSON_SPEED_FACTOR
    v_max`` m/s and, by one sigma of its speed uncertainty, than any robot of the fleet) in
    ``PERSON_MEMORY_SCANS`` scans stays one for ``memory_s`` after it last did, while it
    lives: its velocity may lag a turn, so its reach uses the larger of its speed now and
    the speed it last read as a person at, plus two sigma, and its velocity is doubted by
    two sigma (:func:`drives_towards`); each with the gap (m) it closes in ``horizon_s`` at
    that speed plus two sigma. ``memory_s`` = 0 is the test of one scan alone."""

    def __init__(self, v_max: float, horizon_s: float,
                 memory_s: float = PERSON_MEMORY_S) -> None:
        if not (0.0 < v_max < math.inf and 0.0 <= horizon_s < math.inf
                and 0.0 <= memory_s < math.inf):
            raise InvalidParamsError(f"need v_max > 0, horizon_s >= 0, memory_s >= 0; "
                                     f"got {v_max}, {horizon_s}, {memory_s}")
        self._v_max = v_max
        self._horizon_s = horizon_s
        self._memory_s = memory_s
        # track id -> (stamp s and speed m/s it last read as a person at, scans it did)
        self._seen: dict[int, tuple[float, float, int]] = {}

    def update(self, tracks: TrackSnapshot | None, stamp: float) -> PeopleInReach:
        """The people of the scan at ``stamp`` (s), remembered ones included."""
        if tracks is None or tracks.ids.shape[0] == 0:
            self._seen.clear()
            return PeopleInReach.none()
        speed = np.hypot(tracks.velocities[:, 0], tracks.velocities[:, 1])
        std = np.zeros_like(speed) if tracks.speed_std is None else tracks.speed_std
        person = _reads_as_person(speed, std, tracks.confirmed, self._v_max)
        bound = speed.copy()
        remembered = np.zeros_like(person)
        seen: dict[int, tuple[float, float, int]] = {}
        for k, track_id in enumerate(tracks.ids.tolist()):
            last = self._seen.get(track_id)
            if person[k]:
                seen[track_id] = (stamp, float(speed[k]), 1 if last is None else last[2] + 1)
                continue
            if (last is not None and tracks.confirmed[k] and last[2] >= PERSON_MEMORY_SCANS
                    and stamp - last[0] <= self._memory_s):
                seen[track_id] = last
                person[k] = remembered[k] = True
                bound[k] = max(bound[k], last[1])
        self._seen = seen
        if not np.count_nonzero(person):
            return PeopleInReach.none()
        reach = (bound[person] + _SIGMAS * std[person]) * self._horizon_s
        doubt = np.where(remembered, _SIGMAS * std, 0.0)[person]
        return PeopleInReach(tracks.positions[person].copy(), tracks.velocities[person].copy(),
                             tracks.radii[person].copy(), reach, doubt, stamp)


def drives_towards(pose: np.ndarray, v: float, stamp: float, people: PeopleInReach,
                   r_body: float) -> bool:
    """True when the speed ``v`` (m/s, signed along the heading of ``pose`` (3,) [x, y,
    yaw]) drives towards a person within their reach of the robot's body at ``stamp`` (s)
    and may close in on them: a component towards their centre, and the two getting closer
    for some velocity of the person within ``people.doubt`` of its estimate (the contact
    rule's "robot at fault", sim_world/monitor/blame.py; the doubt covers a walker turning
    round, who reads as walking away for a scan or two). Each person walks on at their
    velocity from the scan's stamp."""
    if len(people) == 0 or v == 0.0:
        return False
    dt = max(stamp - people.stamp, 0.0)
    centres = people.positions + people.velocities * dt
    line = centres - pose[:2]
    dist = np.hypot(line[:, 0], line[:, 1])
    gap = dist - people.radii - r_body
    velocity = v * np.array([math.cos(pose[2]), math.sin(pose[2])])
    towards = line @ velocity > 0.0
    # (v - u).n > 0 for some |u - v_person| <= doubt: (v - v_person).n + doubt > 0
    closing = (np.einsum("ij,ij->i", velocity[None, :] - people.velocities, line)
               + people.doubt * dist) > 0.0
    return bool(np.count_nonzero(towards & closing & (gap < people.reach)))
