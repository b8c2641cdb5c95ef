"""A LiDAR scan put into the robot's scan frame at its stamp, before planning.

Three steps for a rotating LiDAR (``time_increment != 0``, either spin direction; an instant
scan passes unchanged):

1. **de-skew** (agent/deskew.py): every return moved from the robot's pose at its beam's time
   into the scan frame at the stamp;
2. **movers carried on**: after perception, a return on a moving track was measured up to one
   turn before the stamp; it is moved on at its track's velocity by its beam's age;
3. **unsensed sectors**: turning against the spin leaves a sector of ``|w| scan_time`` that no
   beam saw (at the seam between the first and the last beam). Unseen is not free: the
   sector gets the previous scan's returns there (static, world frame, moved into this
   frame), and where the previous scan had none either, a return just outside the
   clearance, so that no move goes into it.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from agent.deskew import beam_poses, beam_time_offsets, deskew_scan, unsensed_angles
from agent.scan import ScanInput
from schemas.angles import wrap_angle

__all__ = ["Framed", "ScanFramer"]

#: m beyond the clearance radius: an unsensed direction no earlier scan covers
_UNSENSED_GAP_M = 0.01

PoseAt = Callable[[float], np.ndarray | None]
Framed = tuple[np.ndarray, np.ndarray | None, np.ndarray | None]


class ScanFramer:
    """Keeps the previous scan's returns (world frame) to fill the next scan's gaps."""

    def __init__(self, clearance_radius: float, range_max: float) -> None:
        self._fill_range = clearance_radius + _UNSENSED_GAP_M
        self._range_max = range_max
        self._previous: np.ndarray | None = None  # (M, 2) m world points of the last scan
        self._beam_dirs: np.ndarray | None = None  # (B,) rad this scan's beams, stamp frame

    def deskewed(self, ranges: np.ndarray, angle_min: float, angle_increment: float,
                 time_increment: float, stamp: float, pose_at: PoseAt,
                 pose: np.ndarray) -> Framed | None:
        """(ranges (B,) m, beam angles (B,) rad or None, ages (B,) s or None) in the frame of
        ``pose`` (3,) at ``stamp``; None when ``pose_at`` lacks a pose for the older beams
        (the caller plans on the scan as measured)."""
        r = np.asarray(ranges, dtype=np.float64)
        self._beam_dirs = None
        if time_increment == 0.0:  # every beam at the stamp (a signed increment: either spin)
            return r, None, None
        ages = beam_time_offsets(r.shape[0], time_increment)
        poses = beam_poses(pose_at, stamp, ages)
        if poses is None:
            return None
        nominal = ScanInput(ranges=r, angle_min=angle_min,
                            angle_increment=angle_increment).angles()
        out = deskew_scan(r, nominal, ages, poses, pose)
        # where the beams pointed, seen from the stamp: the turn only (a return's bearing also
        # moves with the distance driven, which leaves no direction unsensed)
        self._beam_dirs = wrap_angle(nominal + wrap_angle(poses[:, 2] - pose[2]))
        return out.ranges, out.angles, ages

    def finish(self, scan: ScanInput, ages: np.ndarray | None, pose: np.ndarray) -> ScanInput:
        """Steps 2 and 3 on the perceived ``scan`` (its ranges are updated in place for the
        movers); remembers this scan's returns for the next one."""
        if scan.beam_angles is None or ages is None:
            self._remember(scan, pose)
            return scan
        angles = np.array(scan.angles())
        if scan.moving is not None and scan.velocities is not None:
            moved = scan.moving & np.isfinite(scan.ranges)
            if np.count_nonzero(moved):
                r = scan.ranges[moved]
                x = r * np.cos(angles[moved]) + scan.velocities[moved, 0] * ages[moved]
                y = r * np.sin(angles[moved]) + scan.velocities[moved, 1] * ages[moved]
                scan.ranges[moved] = np.hypot(x, y)
                angles[moved] = np.arctan2(y, x)
        beams = self._beam_dirs if self._beam_dirs is not None else angles
        gaps = unsensed_angles(beams, abs(scan.angle_increment))
        fill_r, fill_a = self._fill(gaps, abs(scan.angle_increment), pose)
        self._remember(ScanInput(ranges=scan.ranges, angle_min=scan.angle_min,
                                 angle_increment=scan.angle_increment, moving=scan.moving,
                                 beam_angles=angles), pose)
        k = fill_r.shape[0]
        if k == 0:
            return _with_angles(scan, angles)

        def padded(flags: np.ndarray | None) -> np.ndarray | None:
            return None if flags is None else np.concatenate([flags, np.zeros(k, dtype=bool)])

        return ScanInput(
            ranges=np.concatenate([scan.ranges, fill_r]),
            angle_min=scan.angle_min, angle_increment=scan.angle_increment,
            velocities=(None if scan.velocities is None
                        else np.concatenate([scan.velocities, np.zeros((k, 2))])),
            moving=padded(scan.moving), unconfirmed=padded(scan.unconfirmed),
            bodies=padded(scan.bodies), tracks=scan.tracks,
            beam_angles=np.concatenate([angles, fill_a]))

    def _fill(self, gaps: np.ndarray, increment: float,
              pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Ranges and angles for the unsensed directions ``gaps`` (K,) rad: the previous
        scan's points within half an increment of each, else one return just outside the
        clearance."""
        if gaps.shape[0] == 0:
            return np.zeros(0), np.zeros(0)
        ranges, angles = [], []
        covered = np.zeros(gaps.shape[0], dtype=bool)
        if self._previous is not None and self._previous.shape[0]:
            c, s = math.cos(pose[2]), math.sin(pose[2])
            rel = self._previous - pose[:2]
            px, py = c * rel[:, 0] + s * rel[:, 1], -s * rel[:, 0] + c * rel[:, 1]
            bearing = np.arctan2(py, px)
            near = np.abs(wrap_angle(bearing[None, :] - gaps[:, None])) <= 0.5 * increment
            covered = near.any(axis=1)
            pick = near.any(axis=0)
            ranges.append(np.hypot(px[pick], py[pick]))
            angles.append(bearing[pick])
        ranges.append(np.full(int(np.count_nonzero(~covered)), self._fill_range))
        angles.append(gaps[~covered])
        return np.concatenate(ranges), np.concatenate(angles)

    def _remember(self, scan: ScanInput, pose: np.ndarray) -> None:
        """This scan's static returns (and sensing limits at range_max), world frame."""
        r = np.asarray(scan.ranges, dtype=np.float64)
        a = scan.angles() + pose[2]
        keep = np.isfinite(r) | (r == np.inf)
        if scan.moving is not None:
            keep &= ~np.asarray(scan.moving, dtype=bool)
        rr = np.minimum(np.where(np.isinf(r), self._range_max, r), self._range_max)[keep]
        self._previous = np.stack([pose[0] + rr * np.cos(a[keep]),
                                   pose[1] + rr * np.sin(a[keep])], axis=1)


def _with_angles(scan: ScanInput, angles: np.ndarray) -> ScanInput:
    return ScanInput(ranges=scan.ranges, angle_min=scan.angle_min,
                     angle_increment=scan.angle_increment, velocities=scan.velocities,
                     moving=scan.moving, unconfirmed=scan.unconfirmed, bodies=scan.bodies,
                     tracks=scan.tracks, beam_angles=angles)
