"""A short history of stamped poses, for the robot's pose at a scan's stamp.

Pure: no clock, no I/O. Poses arrive at the mocap rate (up to 100 Hz) and scans
at the LiDAR rate; the planner needs the pose at the scan stamp, interpolated
between the two mocap samples around it.
"""

from __future__ import annotations

import math
from collections import deque

import numpy as np

__all__ = ["PoseBuffer"]


def _wrap(angle: float) -> float:
    """Wrap to (-pi, pi]."""
    wrapped = math.remainder(angle, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


class PoseBuffer:
    """Stamped poses in increasing stamp order; at most ``capacity`` kept."""

    def __init__(self, capacity: int = 64) -> None:
        if capacity < 2:
            raise ValueError("PoseBuffer needs a capacity of at least 2")
        self._stamps: deque[float] = deque(maxlen=capacity)
        self._poses: deque[tuple[float, float, float]] = deque(maxlen=capacity)

    def __len__(self) -> int:
        return len(self._stamps)

    @property
    def newest_stamp(self) -> float | None:
        return self._stamps[-1] if self._stamps else None

    def newest(self) -> np.ndarray | None:
        return np.array(self._poses[-1]) if self._poses else None

    def add(self, stamp: float, x: float, y: float, yaw: float) -> bool:
        """Append a pose; a pose not newer than the newest is refused (returns False)."""
        if self._stamps and stamp <= self._stamps[-1]:
            return False
        self._stamps.append(stamp)
        self._poses.append((x, y, yaw))
        return True

    def at(self, stamp: float, max_gap_s: float) -> np.ndarray | None:
        """Pose ``[x, y, yaw]`` at ``stamp``, interpolated linearly (yaw on the short arc).

        Returns None when ``stamp`` is newer than the newest pose (wait for the
        next one), or when the nearest samples around it are more than
        ``max_gap_s`` away (no trustworthy pose for that instant).
        """
        if not self._stamps or stamp > self._stamps[-1]:
            return None
        stamps = self._stamps
        # Scans are recent: search from the newest end.
        i = len(stamps) - 1
        while i > 0 and stamps[i - 1] >= stamp:
            i -= 1
        t1 = stamps[i]
        if i == 0 or t1 == stamp:
            if t1 - stamp > max_gap_s:
                return None
            return np.array(self._poses[i])
        t0 = stamps[i - 1]
        if stamp - t0 > max_gap_s and t1 - stamp > max_gap_s:
            return None
        if t1 - t0 > 2.0 * max_gap_s:
            return None
        x0, y0, a0 = self._poses[i - 1]
        x1, y1, a1 = self._poses[i]
        s = (stamp - t0) / (t1 - t0)
        yaw = _wrap(a0 + s * _wrap(a1 - a0))
        return np.array([x0 + s * (x1 - x0), y0 + s * (y1 - y0), yaw])
