"""A rotating LiDAR: a short pose history of every body, and scans cast beam by beam in time.

A real 2-D LiDAR measures its beams one after the other during a turn (the TurtleBot3's LDS-02
takes 0.2 s), while the robot and everyone around it move. Convention (insetnav's
``LaserScan``): a scan's stamp ``t`` is the time of its LAST beam, the instant the sweep
completes; beam ``b`` (0-based, of ``B``) is measured at ``t - (B - 1 - b) * time_increment``,
``time_increment = spec.sweep_time / B`` (:attr:`~sim_world.lidar.spec.LidarSpec.time_increment`)
for a LiDAR turning counter-clockwise, with its beams; turning clockwise, against them, at
``t - b * |time_increment|`` (``time_increment`` negative, beam 0 the newest).

:class:`PoseHistory` keeps every body's pose after each of the last few physics steps; between
two steps a pose is interpolated linearly (yaw on the short arc). :func:`sweep_scans` casts
every beam with the scanning robot and every body where they were at that beam's own time,
interpolated per beam (no grouping of beams).

The work stays proportional to what each beam can hit, and every (robot, beam, primitive)
triple goes through the kernels of :mod:`sim_world.lidar.prune` (:func:`disc_t`,
:func:`segment_t`). Per (robot, primitive) pair one angular interval covers the whole sweep:
the pair's positions at the stamp, the primitive grown by how far the two moved during the
sweep (a disc whose centre moves by at most d, relative to the sensor, stays inside the disc d
larger; a segment seen from a sensor within d of its stamp position stays inside the capsule
of radius d). The beams an interval selects are found on the robot's per-beam world
directions (its yaw at the beam's time plus the beam angle, increasing along the beam list,
either spin), so a turning robot costs no extra beams. Each selected triple is evaluated with
the positions at its beam's time. With nothing moving, the operands, and so the ranges, are
the instant cast's (:func:`~sim_world.lidar.cast.cast_scans`) bit for bit.
"""

from __future__ import annotations

import math

import numpy as np

from schemas.angles import wrap_angle
from sim_world.errors import InvalidInputError, SimError, WorldConfigError
from sim_world.geometry import StaticMap
from sim_world.lidar.cast import sensor_model  # one sensor model for both casts
from sim_world.lidar.prune import crossing_t, disc_t, segment_t
from sim_world.lidar.spec import ANGLE_PAD, LidarSpec, ScanGeometry

__all__ = ["PoseHistory", "beam_steps", "sweep_scans"]

_TWO_PI = 2.0 * math.pi
# closer than this (times the world's coordinate scale) to a grown primitive, a sensor takes
# every beam of it, as in sim_world.lidar.prune: the angular interval is ill-conditioned there
_NEAR_REL = 1e-6
# rad: a robot turning more than this during one sweep takes every beam of every pair (its
# beam directions might no longer increase along the sweep); a robot needs 5 pi rad/s for it
_MAX_TURN = math.pi
# rad: the robots' direction rows in one sorted search are kept this much further apart than
# their spread, more than an interval searched a turn before or after a row reaches beyond it
_BLOCK_GAP = 8.0 * math.pi


class PoseHistory:
    """Every body's pose [x m, y m, yaw rad] after each of the last ``capacity`` steps.

    Columns follow the world's body rows: :meth:`add_body` appends one (a body that joins
    stood at its start pose before it existed: beams older than its arrival see it there),
    :meth:`remove_body` deletes one. :meth:`record` stores the state after step ``step``;
    steps come one by one (a gap starts the history over).
    """

    def __init__(self, capacity: int) -> None:
        if isinstance(capacity, bool) or not isinstance(capacity, int) or capacity < 2:
            raise WorldConfigError(f"pose history needs a capacity >= 2, got {capacity!r}")
        self._ring = np.empty((capacity, 0, 3))
        self._newest = -1  # step of the newest state
        self._count = 0  # states held, at most capacity

    @property
    def capacity(self) -> int:
        return int(self._ring.shape[0])

    @property
    def newest_step(self) -> int:
        """Step of the newest state (-1: none yet)."""
        return self._newest if self._count else -1

    def record(self, step: int, poses: np.ndarray) -> None:
        """The state after physics step ``step``: poses (K, 3), one row per column."""
        if poses.shape != self._ring.shape[1:]:
            raise SimError(f"poses {poses.shape} do not match the history's {self._ring.shape[1:]}")
        if self._count and step != self._newest + 1:
            self._count = 0
        self._ring[step % self.capacity] = poses
        self._newest = step
        self._count = min(self._count + 1, self.capacity)

    def add_body(self, pose: np.ndarray) -> None:
        """A new last column: the body at ``pose`` (3,) at every step held."""
        column = np.broadcast_to(np.asarray(pose, dtype=np.float64).reshape(1, 1, 3),
                                 (self.capacity, 1, 3))
        self._ring = np.concatenate([self._ring, column], axis=1)

    def remove_body(self, row: int) -> None:
        self._ring = np.delete(self._ring, row, axis=1)

    def window(self, first_step: int) -> tuple[int, np.ndarray]:
        """(first, states (W, K, 3)): the states of steps ``first`` .. newest, ``first`` the
        later of ``first_step`` and the oldest held. Yaw is continuous: the newest as recorded,
        each earlier one unwrapped from the next (short arc), so interpolation never crosses
        the seam at pi."""
        if not self._count:
            raise SimError("the pose history is empty")
        first = min(max(first_step, self._newest - self._count + 1), self._newest)
        states = self._ring[np.arange(first, self._newest + 1) % self.capacity]
        if states.shape[0] > 1:
            yaw = states[:, :, 2]
            back = np.cumsum(wrap_angle(np.diff(yaw, axis=0))[::-1], axis=0)[::-1]
            yaw[:-1] = yaw[-1] - back
        return first, states


def beam_steps(step: int, beams: int, time_increment: float, dt: float) -> np.ndarray:
    """(B,) time of every beam of a scan stamped at physics step ``step``, in steps (float):
    ``step - (B - 1 - b) * time_increment / dt`` for time_increment >= 0, ``step - b *
    |time_increment| / dt`` for time_increment < 0 (time_increment and dt in s)."""
    if time_increment < 0.0:  # a clockwise spin: beam 0 is the newest
        return step - np.arange(beams, dtype=np.float64) * (-time_increment / dt)
    return step - np.arange(beams - 1, -1, -1, dtype=np.float64) * (time_increment / dt)


def sweep_scans(
    history: PoseHistory,
    step: int,
    dt: float,
    rows: np.ndarray,
    radii: np.ndarray,
    spec: LidarSpec,
    smap: StaticMap,
    rng: np.random.Generator | None,
    geometry: ScanGeometry | None = None,
) -> np.ndarray:
    """(R, B) float32 ranges (m, REP-117) of the robots in body rows ``rows`` (R,), a scan
    stamped at physics step ``step`` (the history's newest state), dt s per step.

    radii: (K,) m of every body (the history's columns); a robot's own body is never hit.
    Beams older than the history see its oldest state. rng as for
    :func:`~sim_world.lidar.cast.cast_scans`: (R, B) normals, then (R, B) uniforms, drawn
    only when noise_std > 0 / dropout > 0.
    """
    idx = np.asarray(rows, dtype=np.int64).reshape(-1)
    rad = np.asarray(radii, dtype=np.float64).reshape(-1)
    if history.newest_step != step:
        raise SimError(f"the pose history ends at step {history.newest_step}, not {step}")
    if np.count_nonzero((idx < 0) | (idx >= rad.shape[0])):
        raise InvalidInputError("rows must index the bodies")
    if (spec.noise_std > 0.0 or spec.dropout > 0.0) and rng is None:
        raise InvalidInputError("a noisy or dropping lidar needs an rng")
    geo = geometry if geometry is not None and geometry.fits(spec, smap) else (
        ScanGeometry.build(spec, smap))
    beams = spec.beams
    u = beam_steps(step, beams, spec.time_increment, dt)
    oldest = int(np.argmin(u))  # the first beam (ccw spin) or the last (cw)
    first, states = history.window(math.floor(u[oldest]))
    if states.shape[1] != rad.shape[0]:
        raise InvalidInputError(f"{rad.shape[0]} radii for {states.shape[1]} bodies")
    n_states, n_r = states.shape[0], idx.shape[0]
    rel = np.minimum(np.maximum(u - first, 0.0), n_states - 1.0)
    k0 = np.minimum(np.floor(rel).astype(np.int64), n_states - 1)
    k1 = np.minimum(k0 + 1, n_states - 1)
    frac = rel - k0
    own = np.ascontiguousarray(states[:, idx].transpose(2, 1, 0))  # (3, R, W) the scanners
    # rows: direction x, y, then the sensor's x, y, yaw at every (robot, beam); the first four
    # are gathered per triple in one take
    per_beam = np.empty((5, n_r, beams))
    before = np.take(own, k0, axis=2)
    sensor = np.take(own, k1, axis=2, out=per_beam[2:])
    sensor -= before
    sensor *= frac
    sensor += before  # linear between the states around each beam
    phi = sensor[2] + geo.angles  # (R, B) world direction of every beam
    spin_ok = np.abs(sensor[2, :, -1] - sensor[2, :, 0]) <= _MAX_TURN
    if beams > 1:
        spin_ok &= np.logical_and.reduce(np.diff(phi, axis=1) > 0.0, axis=1)
    moved = states[k0[oldest]:, :, :2] - states[-1, :, :2]  # from the stamp, during the sweep
    travel = np.hypot(moved[..., 0], moved[..., 1]).max(axis=0)  # (K,) m, a vertex is farthest
    out = np.full(n_r * beams, np.inf)
    if n_r:
        np.cos(phi, out=per_beam[0])
        np.sin(phi, out=per_beam[1])
        _cast_into(out, geo, states, (k0, k1 - k0, frac), per_beam[:4].reshape(4, -1), phi,
                   spin_ok, idx, rad, travel)
    return sensor_model(out.reshape(n_r, beams), spec, rng)


def _cast_into(out: np.ndarray, geo: ScanGeometry, states: np.ndarray,
               at: tuple[np.ndarray, np.ndarray, np.ndarray], per_beam: np.ndarray,
               phi: np.ndarray, spin_ok: np.ndarray, idx: np.ndarray, rad: np.ndarray,
               travel: np.ndarray) -> None:
    """Minimum over every selected triple into ``out`` (R * B,) true ranges (inf: none).

    states (W, K, 3) held; at: per beam (B,) the state before it, the step to the one after
    (0 or 1) and the fraction between; per_beam (4, R * B) direction x, y and sensor x, y of
    every robot's beams; phi (R, B) their world directions."""
    k0, k_step, frac = at
    n_r, beams = phi.shape
    circles = geo.circles
    n_round = rad.shape[0] + circles.shape[0]
    # bodies then map circles: x, y at every held state, flat (2, W * N)
    table = np.concatenate([states[:, :, :2], np.broadcast_to(
        circles[None, :, :2], (states.shape[0], circles.shape[0], 2))], axis=1)
    now = table[-1]  # (N, 2) at the stamp
    table = np.ascontiguousarray(table.transpose(2, 0, 1)).reshape(2, -1)
    round_r = np.concatenate([rad, circles[:, 2]])
    round_travel = np.concatenate([travel, np.zeros(circles.shape[0])])
    origin = now[idx]  # (R, 2) the robots at the stamp
    own_travel = travel[idx]
    # every sensor position is within its travel of the stamp position
    scale = 1.0 + max(float(np.abs(now).max(initial=0.0)) + float(travel.max(initial=0.0)),
                      geo.map_abs)
    tol = _NEAR_REL * scale
    reach = geo.cutoff + tol
    rows_phi = np.where(spin_ok[:, None], phi, geo.angles[None, :])  # sorted rows only
    block = float(rows_phi.max() - rows_phi.min()) + _BLOCK_GAP
    blocked = (rows_phi + block * np.arange(n_r)[:, None]).ravel()
    span = phi[:, -1] - phi[:, 0]
    flat_parts, t_parts = [], []
    if n_round:
        robot, prim, start, width, every = _round_pairs(
            origin, now, round_r, round_travel, own_travel, idx, reach, tol)
        every |= ~spin_ok[robot]
        flat, piece, counts = _triples((blocked, block), phi[:, 0], span, beams, robot, start,
                                       width, every)
        if flat.size:
            j = prim[piece].repeat(counts)
            beam = flat % beams
            if flat.size > beams * n_round:  # many triples: every disc at every beam first
                p0 = np.take(table, k0[:, None] * n_round + np.arange(n_round), axis=1)
                p1 = np.take(table, (k0 + k_step)[:, None] * n_round + np.arange(n_round),
                             axis=1)
                p1 -= p0
                p1 *= frac[:, None]
                p1 += p0  # (2, B, N) as below, the same operations
                pos = np.take(p1.reshape(2, -1), beam * n_round + j, axis=1)
            else:
                i0 = k0[beam] * n_round + j
                p0 = np.take(table, i0, axis=1)
                pos = np.take(table, i0 + k_step[beam] * n_round, axis=1)
                pos -= p0
                pos *= frac[beam]
                pos += p0  # linear between the states around the beam
            dx, dy, ox, oy = np.take(per_beam, flat, axis=1)
            relx = pos[0] - ox
            rely = pos[1] - oy
            c = relx * relx + rely * rely - (round_r[prim] ** 2)[piece].repeat(counts)
            flat_parts.append(flat)
            t_parts.append(disc_t(dx, dy, relx, rely, c))
    if geo.sx.shape[0]:
        robot, seg, start, width, every = _segment_pairs(origin, own_travel, geo, reach, tol)
        every |= ~spin_ok[robot]
        flat, piece, counts = _triples((blocked, block), phi[:, 0], span, beams, robot, start,
                                       width, every)
        if flat.size:
            per_pair = np.stack([geo.sx[seg], geo.sy[seg], geo.ex[seg], geo.ey[seg],
                                 geo.elen[seg]])
            sx, sy, ex, ey, elen = np.take(per_pair, piece, axis=1).repeat(counts, axis=1)
            dx, dy, ox, oy = np.take(per_beam, flat, axis=1)
            flat_parts.append(flat)
            t_parts.append(_segment_hits(dx, dy, sx - ox, sy - oy, ex, ey, elen, tol))
    if flat_parts:
        np.minimum.at(out, np.concatenate(flat_parts), np.concatenate(t_parts))


def _segment_hits(dx: np.ndarray, dy: np.ndarray, ax: np.ndarray, ay: np.ndarray,
                  ex: np.ndarray, ey: np.ndarray, elen: np.ndarray, tol: float) -> np.ndarray:
    """:func:`segment_t` of every triple: :func:`crossing_t` (the same bits, fewer operations)
    where the sensor is off the segment's line by more than ``tol``, as the instant cast."""
    num_t = ax * ey - ay * ex  # cross(a, e)
    near = np.abs(num_t) <= tol * elen
    if not np.count_nonzero(near):
        return crossing_t(dx, dy, ax, ay, ex, ey, elen, num_t)
    t = np.empty_like(num_t)
    far = ~near
    t[far] = crossing_t(dx[far], dy[far], ax[far], ay[far], ex[far], ey[far], elen[far],
                        num_t[far])
    t[near] = segment_t(dx[near], dy[near], ax[near], ay[near], ex[near], ey[near], elen[near])
    return t


def _round_pairs(origin: np.ndarray, pos: np.ndarray, r: np.ndarray, travel: np.ndarray,
                 own_travel: np.ndarray, idx: np.ndarray, reach: float,
                 tol: float) -> tuple[np.ndarray, ...]:
    """(robot, disc) pairs within reach over the sweep: robot (P,), disc (P,), world interval
    start, width (rad), every (P,) bool (sensor inside or on the grown disc: every beam).

    origin (R, 2) robots at the stamp; pos (N, 2), r (N,) discs at the stamp (bodies first,
    the robots' own ones at rows ``idx``); travel (N,), own_travel (R,) m moved during the
    sweep."""
    relx = pos[None, :, 0] - origin[:, None, 0]
    rely = pos[None, :, 1] - origin[:, None, 1]
    dist = np.hypot(relx, rely)
    grown = r[None, :] + travel[None, :] + own_travel[:, None]
    keep = dist - grown <= reach
    keep[np.arange(idx.shape[0]), idx] = False
    robot, disc = keep.nonzero()
    d, g = dist[robot, disc], grown[robot, disc]
    every = d <= g + tol
    half = np.arcsin(np.minimum(g / np.where(every, np.inf, d), 1.0))
    start = np.arctan2(rely[robot, disc], relx[robot, disc]) - half
    return robot, disc, start, 2.0 * half, every


def _segment_pairs(origin: np.ndarray, own_travel: np.ndarray, geo: ScanGeometry, reach: float,
                   tol: float) -> tuple[np.ndarray, ...]:
    """(robot, segment) pairs within reach over the sweep, as :func:`_round_pairs`: the
    interval of the capsule of radius own_travel around the segment, seen from the stamp
    position (it holds the segment as seen from anywhere the sensor was)."""
    ax = geo.sx[None, :] - origin[:, None, 0]  # (R, S) first end from the sensor
    ay = geo.sy[None, :] - origin[:, None, 1]
    ex, ey = geo.ex[None, :], geo.ey[None, :]
    along = np.minimum(np.maximum(-(ax * ex + ay * ey) / geo.e2[None, :], 0.0), 1.0)
    gap = np.hypot(ax + along * ex, ay + along * ey)  # to the nearest point of the segment
    robot, seg = (gap - own_travel[:, None] <= reach).nonzero()
    grow = own_travel[robot]
    every = gap[robot, seg] <= grow + tol
    ax, ay = ax[robot, seg], ay[robot, seg]
    bx, by = ax + geo.ex[seg], ay + geo.ey[seg]
    turn = np.arctan2(ax * by - ay * bx, ax * bx + ay * by)  # signed angle first -> second end
    a_first = turn >= 0.0  # the first end has the lower angle
    low = np.arctan2(ay, ax) + np.where(a_first, 0.0, turn)
    span = np.abs(turn)
    # every: no interval needed (and no division by a zero distance)
    grow_a = np.arcsin(np.minimum(grow / np.where(every, np.inf, np.hypot(ax, ay)), 1.0))
    grow_b = np.arcsin(np.minimum(grow / np.where(every, np.inf, np.hypot(bx, by)), 1.0))
    g_low, g_high = np.where(a_first, grow_a, grow_b), np.where(a_first, grow_b, grow_a)
    lo = np.minimum(-g_low, span - g_high)
    hi = np.maximum(g_low, span + g_high)
    return robot, seg, low + lo, hi - lo, every


def _triples(blocks: tuple[np.ndarray, float], first: np.ndarray, span: np.ndarray, beams: int,
             robot: np.ndarray, start: np.ndarray, width: np.ndarray,
             every: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Flat index robot * B + beam of every beam whose world direction lies in its pair's
    padded interval (all beams for ``every``): (flat (T,), pair of each run, run lengths).

    blocks: (R * B,) every robot's increasing directions, robot r's shifted by r times the
    given block (rad); first, span: (R,) each robot's first direction and how far its
    directions reach beyond it (up to 2 pi + _MAX_TURN). An interval is searched where it
    starts within one turn of the first direction, a turn earlier where it runs past that turn,
    and a turn later where the directions do (a robot turning with its LiDAR's spin)."""
    blocked, block = blocks
    n = robot.shape[0]
    base = first[robot]
    lo = base + np.mod(start - ANGLE_PAD - base, _TWO_PI)  # in [first direction, + 2 pi)
    hi = lo + width + 2.0 * ANGLE_PAD
    earlier = ((hi - _TWO_PI >= base) & ~every).nonzero()[0]
    later = ((lo + _TWO_PI <= base + span[robot]) & ~every).nonzero()[0]
    piece = np.concatenate([np.arange(n), earlier, later])
    turn = np.concatenate([np.zeros(n), np.full(earlier.size, -_TWO_PI),
                           np.full(later.size, _TWO_PI)]) + robot[piece] * block
    # a searched interval lies within 2 pi below and 5 pi above its robot's directions, well
    # inside its block: every search stays among its own robot's beams
    lo_i = np.searchsorted(blocked, lo[piece] + turn, side="left")
    hi_i = np.searchsorted(blocked, hi[piece] + turn, side="right")
    if np.count_nonzero(every):
        all_idx = every.nonzero()[0]  # their first pieces are at their own indices
        lo_i[all_idx] = robot[all_idx] * beams
        hi_i[all_idx] = lo_i[all_idx] + beams
    counts = np.maximum(hi_i - lo_i, 0)
    ends = counts.cumsum()
    total = int(ends[-1]) if ends.size else 0
    flat = np.repeat(lo_i - (ends - counts), counts) + np.arange(total)
    return flat, piece, counts
