"""De-skewing a rotating LiDAR's scan: every return re-expressed as seen at the scan's stamp.

A 2-D LiDAR measures its beams one after the other during one turn: a TurtleBot3's LDS-02 takes
0.2 s, in which a robot turning at 2.84 rad/s rotates 0.57 rad. Read as if every beam were
measured at the stamp, the early beams' points are then off by up to 0.57 rad of bearing (57 cm
at 1 m) plus the distance driven. Timing convention (insetnav's ``LaserScan``):

    ``stamp`` is the time of the NEWEST beam, the instant the sweep completes (when the scan
    exists). ``time_increment`` is signed: ``>= 0``, beam b (0-based, of B) was measured at
    ``stamp - (B - 1 - b) * time_increment`` (beam times run with the beam order, the last
    beam is the newest); ``< 0``, at ``stamp - b * |time_increment|`` (they run against it,
    as a LiDAR spinning clockwise under counter-clockwise angles: the first beam is the
    newest). ``scan_time`` is the period between scans. The stamp is so the newest instant
    the scan describes, and the agent plans as of the stamp with the pose at the stamp.
    ``sensor_msgs/LaserScan`` stamps the FIRST beam instead; the ROS 2 bridge converts
    (:func:`deploy.lab.ros2_msgs.ros_to_insetnav_stamp`) and passes time_increment through.
    ``time_increment = 0``: every beam at the stamp.

:func:`deskew_scan` moves every beam's return from the robot's pose at the beam's time into
the scan frame at the stamp: an exact rigid transform per beam, no resampling. The result is
handed on as beams with their own angles (``ScanInput.beam_angles``): the planner's directions,
``measurement_points`` and the perception's segmentation all work on explicit per-beam angles,
which stay increasing along the scan to within the parallax of the distance driven (their
spacing changes by ``w * time_increment``, 0.0016 rad per beam at 2.84 rad/s and 360 beams
against 0.0175). Nothing is invented between beams: where the robot turns against the
LiDAR's spin the de-skewed beams leave a sector of ``|w| * scan_time`` rad unsensed in this
scan (like a partial field of view), and turning with the spin they overlap by as much.

Use (once per scan, with the runtime's :class:`~agent.pose_buffer.PoseBuffer`)::

    offsets = beam_time_offsets(len(ranges), scan.time_increment)
    poses = beam_poses(lambda t: buffer.at(t, max_gap_s), scan.stamp, offsets)
    if poses is not None:
        d = deskew_scan(ranges, nominal_angles, offsets, poses, pose_at_stamp)
        ScanInput(ranges=d.ranges, angle_min=..., angle_increment=..., beam_angles=d.angles)

Pure functions of arrays, no state.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from agent.errors import InvalidParamsError, InvalidPoseError, InvalidScanError
from schemas.angles import wrap_angle

__all__ = ["DeskewedScan", "beam_poses", "beam_time_offsets", "deskew_scan", "unsensed_angles"]

#: s: default spacing of the times :func:`beam_poses` asks the pose source for
KNOT_SPACING_S = 0.005
# s: beams measured within this of each other take one pose
_ONE_INSTANT_S = 1e-9


@dataclass(frozen=True)
class DeskewedScan:
    """A scan re-expressed in the robot's scan frame at the stamp.

    ranges (B,) float64 m from the robot centre at the stamp, REP-117 specials (+inf, -inf,
    NaN) and negative readings kept as they were; angles (B,) rad in (-pi, pi], each beam's
    own (its return's bearing; a special's beam direction turned into the stamp frame).
    """

    ranges: np.ndarray
    angles: np.ndarray


def beam_time_offsets(beams: int, time_increment: float) -> np.ndarray:
    """(B,) s >= 0 each beam was measured before the stamp: ``(B - 1 - b) * time_increment``
    for time_increment >= 0 (the last beam at the stamp), ``b * |time_increment|`` for
    time_increment < 0 (the first beam at the stamp).

    beams >= 1; time_increment s finite, either sign (0: every beam at the stamp). Raises
    InvalidScanError otherwise."""
    if isinstance(beams, bool) or not isinstance(beams, int) or beams < 1:
        raise InvalidScanError(f"a scan needs an integer number of beams >= 1, got {beams!r}")
    if not math.isfinite(time_increment):
        raise InvalidScanError(f"time_increment must be finite, got {time_increment}")
    if time_increment < 0.0:  # against the beam order: beam 0 is the newest
        return np.arange(beams, dtype=np.float64) * -time_increment
    return np.arange(beams - 1, -1, -1, dtype=np.float64) * time_increment


def beam_poses(pose_at: Callable[[float], np.ndarray | None], stamp: float,
               offsets: np.ndarray,
               knot_spacing_s: float = KNOT_SPACING_S) -> np.ndarray | None:
    """(B, 3) world poses [x m, y m, yaw rad] at ``stamp - offsets`` (s), or None.

    ``pose_at(t)`` gives the pose at time t or None (e.g. ``lambda t: buffer.at(t, gap)`` of a
    :class:`~agent.pose_buffer.PoseBuffer`). It is asked at the stamp, the oldest beam's time
    and knots at most ``knot_spacing_s`` apart between, and each beam's pose is interpolated
    between the two knots around it (yaw on the short arc): some 40 calls per scan instead of
    one per beam. Between mocap samples a pose source interpolates linearly already, so the
    knots add an error of the order of the path's curvature over one knot (micrometres at
    the TurtleBot3's limits). None when ``pose_at`` has no pose for one of the knots.
    """
    off = np.asarray(offsets, dtype=np.float64)
    if off.ndim != 1 or off.shape[0] == 0 or np.count_nonzero(np.isfinite(off)) != off.size:
        raise InvalidScanError(f"offsets must be a non-empty finite (B,) array, got {off.shape}")
    if not (math.isfinite(knot_spacing_s) and knot_spacing_s > 0.0):
        raise InvalidParamsError(f"knot_spacing_s must be > 0, got {knot_spacing_s}")
    oldest, newest = float(off.max()), float(off.min())
    span = oldest - newest
    if span <= _ONE_INSTANT_S:  # every beam at (practically) one instant
        pose = pose_at(stamp - newest)
        return None if pose is None else np.repeat(np.asarray(pose, dtype=np.float64)[None, :],
                                                   off.shape[0], axis=0)
    n_knots = math.ceil(span / knot_spacing_s) + 1
    knots = newest + span * (np.arange(n_knots) / (n_knots - 1))  # offsets: back in time
    poses = np.empty((n_knots, 3))
    for k, back in enumerate(knots):
        pose = pose_at(stamp - float(back))
        if pose is None:
            return None
        poses[k] = pose
    pos = np.minimum(np.maximum((off - newest) * ((n_knots - 1) / span), 0.0), n_knots - 1.0)
    k0 = np.minimum(np.floor(pos).astype(np.int64), n_knots - 2)
    frac = pos - k0
    p0, p1 = poses[k0], poses[k0 + 1]
    out = p0 + frac[:, None] * (p1 - p0)
    out[:, 2] = wrap_angle(p0[:, 2] + frac * wrap_angle(p1[:, 2] - p0[:, 2]))
    return out


def deskew_scan(ranges: np.ndarray, angles: np.ndarray, offsets: np.ndarray,
                poses: np.ndarray, stamp_pose: np.ndarray) -> DeskewedScan:
    """Every return of a scan re-expressed in the robot's scan frame at the stamp.

    ranges (B,) m REP-117; angles (B,) rad, the beams in the scan frame of their own instant;
    offsets (B,) s >= 0 each beam was measured before the stamp (:func:`beam_time_offsets`);
    poses (B, 3) the robot's world pose [x m, y m, yaw rad] at every beam's time; stamp_pose
    (3,) its pose at the stamp. A return at range r (finite, >= 0) on beam b is the world
    point ``p_b + r u(yaw_b + angle_b)``, re-expressed relative to stamp_pose: range and
    bearing of that point. Other readings (+inf, -inf, NaN, negative) keep their range and
    take the beam's direction turned into the stamp frame. Beams with offset 0, or with the
    stamp pose, come back as they were (angles wrapped to (-pi, pi]).

    Raises InvalidScanError for mismatched shapes or non-finite angles / offsets, and
    InvalidPoseError for non-finite poses.
    """
    r = np.asarray(ranges, dtype=np.float64)
    if r.ndim != 1 or r.shape[0] == 0:
        raise InvalidScanError(f"ranges must be a non-empty 1-D array, got shape {r.shape}")
    n = r.shape[0]
    a = np.asarray(angles, dtype=np.float64)
    off = np.asarray(offsets, dtype=np.float64)
    for name, arr in (("angles", a), ("offsets", off)):
        if arr.shape != (n,) or np.count_nonzero(np.isfinite(arr)) != n:
            raise InvalidScanError(f"{name} must be {n} finite values, got shape {arr.shape}")
    if np.count_nonzero(off < 0.0):
        raise InvalidScanError("offsets must be >= 0 (s before the stamp)")
    p = np.asarray(poses, dtype=np.float64)
    s = np.asarray(stamp_pose, dtype=np.float64)
    if p.shape != (n, 3) or s.shape != (3,):
        raise InvalidPoseError(f"poses must be ({n}, 3) and stamp_pose (3,), got {p.shape}, "
                               f"{s.shape}")
    if np.count_nonzero(np.isfinite(p)) != p.size or np.count_nonzero(np.isfinite(s)) != 3:
        raise InvalidPoseError("poses must be finite")
    out_r = r.copy()
    out_a = wrap_angle(a)
    moved = (off > 0.0) & np.logical_or.reduce(p != s, axis=1)
    if not np.count_nonzero(moved):
        return DeskewedScan(out_r, out_a)
    turn = p[moved, 2] - s[2]  # the beam's frame relative to the stamp frame
    c, sn = math.cos(s[2]), math.sin(s[2])
    dx, dy = p[moved, 0] - s[0], p[moved, 1] - s[1]
    tx, ty = c * dx + sn * dy, -sn * dx + c * dy  # beam-time origin in the stamp frame
    beam = a[moved] + turn  # beam direction in the stamp frame
    rm = r[moved]
    with np.errstate(invalid="ignore"):
        hit = np.isfinite(rm) & (rm >= 0.0)
    qx = tx[hit] + rm[hit] * np.cos(beam[hit])
    qy = ty[hit] + rm[hit] * np.sin(beam[hit])
    new_r = rm.copy()
    new_a = wrap_angle(beam)
    new_r[hit] = np.hypot(qx, qy)
    bearing = np.arctan2(qy, qx)
    new_a[hit] = np.where(bearing == -math.pi, math.pi, bearing)  # (-pi, pi] as wrap_angle
    out_r[moved] = new_r
    out_a[moved] = new_a
    return DeskewedScan(out_r, out_a)


def unsensed_angles(angles: np.ndarray, increment: float) -> np.ndarray:
    """Directions (K,) rad the de-skewed beams left unsensed, one per ``increment`` inside
    every gap between neighbouring beam angles wider than 1.5 increments (the wrap from the
    last angle round to the first included).

    Turning against the LiDAR's spin opens such a gap (``|w| scan_time`` wide, at the seam
    between the first and the last beam): nothing was seen there, so the caller must not read
    it as free space (the runtime puts a too-close reading, ``-inf``, on each direction)."""
    a = np.sort(wrap_angle(np.asarray(angles, dtype=np.float64)))
    if a.shape[0] == 0 or not (math.isfinite(increment) and increment > 0.0):
        return np.zeros(0)
    gaps = np.diff(np.append(a, a[0] + 2.0 * math.pi))
    out = []
    for i in np.flatnonzero(gaps > 1.5 * increment).tolist():
        n = math.ceil(gaps[i] / increment) - 1
        out.append(a[i] + gaps[i] * np.arange(1, n + 1) / (n + 1))
    return wrap_angle(np.concatenate(out)) if out else np.zeros(0)
