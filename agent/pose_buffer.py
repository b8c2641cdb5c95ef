"""A short history of stamped poses, for the robot's pose at a scan's stamp.

Pure: no clock, no I/O. Poses arrive at the mocap rate (up to 100 Hz) and scans
at the LiDAR rate; the planner needs the pose at the scan stamp, interpolated
between the two mocap samples around it.

Stamps are trusted only relative to the newest pose. A pose is refused when it is not newer
(``out_of_order``: repeated or reordered) or more than ``max_jump_s`` newer (``stamp_jump``: a
corrupt or forged stamp, which would otherwise make every later pose look old and freeze the
robot for good). Refused poses move nothing. A mocap system that really restarted or stepped
its clock sends poses consistent among themselves: after ``rebase_after`` refused poses in a
row, each newer than the last by at most ``chain_gap_s``, the buffer starts over from them
(``rebased``; at 100 Hz that costs 50 ms of stopped robot). Yaw is stored wrapped to
(-pi, pi], so interpolation cannot overflow on an absurd yaw.
"""

from __future__ import annotations

from collections import deque
from typing import Literal

import numpy as np

from schemas.angles import wrap_angle

__all__ = ["PoseBuffer", "PoseVerdict"]

#: what :meth:`PoseBuffer.offer` says of a pose: None is accepted as the newest
PoseVerdict = Literal["out_of_order", "stamp_jump", "rebased"] | None


class PoseBuffer:
    """Stamped poses in increasing stamp order; at most ``capacity`` kept."""

    def __init__(self, capacity: int = 64, max_jump_s: float = 10.0, rebase_after: int = 5,
                 chain_gap_s: float = 1.0) -> None:
        if capacity < 2:
            raise ValueError("PoseBuffer needs a capacity of at least 2")
        self._stamps: deque[float] = deque(maxlen=capacity)
        self._poses: deque[tuple[float, float, float]] = deque(maxlen=capacity)
        self._max_jump = max_jump_s
        self._rebase_after = rebase_after
        self._chain_gap = chain_gap_s
        self._chain: list[tuple[float, float, float, float]] = []  # refused, consistent

    def __len__(self) -> int:
        return len(self._stamps)

    @property
    def newest_stamp(self) -> float | None:
        return self._stamps[-1] if self._stamps else None

    def newest(self) -> np.ndarray | None:
        return np.array(self._poses[-1]) if self._poses else None

    def add(self, stamp: float, x: float, y: float, yaw: float) -> bool:
        """Append a pose; False when it is refused (see :meth:`offer`)."""
        return self.offer(stamp, x, y, yaw) in (None, "rebased")

    def offer(self, stamp: float, x: float, y: float, yaw: float) -> PoseVerdict:
        """Append a pose if its stamp fits (module docstring); say what became of it.

        ``rebased``: the history was dropped and this pose starts a new time base.
        """
        if not self._stamps or self._stamps[-1] < stamp <= self._stamps[-1] + self._max_jump:
            self._chain.clear()
            self._append(stamp, x, y, yaw)
            return None
        chain = self._chain
        if chain and not chain[-1][0] < stamp <= chain[-1][0] + self._chain_gap:
            chain.clear()
        chain.append((stamp, x, y, yaw))
        if len(chain) >= self._rebase_after:
            self._stamps.clear()
            self._poses.clear()
            for pose in chain:
                self._append(*pose)
            chain.clear()
            return "rebased"
        return "out_of_order" if stamp <= self._stamps[-1] else "stamp_jump"

    def _append(self, stamp: float, x: float, y: float, yaw: float) -> None:
        self._stamps.append(stamp)
        self._poses.append((x, y, wrap_angle(float(yaw))))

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
        yaw = wrap_angle(a0 + s * wrap_angle(a1 - a0))
        return np.array([x0 + s * (x1 - x0), y0 + s * (y1 - y0), yaw])
