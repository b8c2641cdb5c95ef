"""Mocap frames to per-robot poses (pure: no I/O, randomness passed in).

What the bridge refuses, so that no bad frame becomes a pose (counted by reason):

* frames (:class:`FrameFilter`): ``out_of_order`` (number or stamp not newer than the last
  accepted frame: repeated or reordered), ``stamp_jump`` (more than ``max_jump_s`` ahead of
  it: a corrupt or forged stamp) and ``number_jump`` (frame number more than
  ``max_number_jump`` ahead). None moves the filter, so one bad frame cannot freeze the
  stream. A source that really restarted or stepped its clock sends frames consistent
  among themselves; after ``rebase_after`` such dropped frames in a row the filter re-anchors
  on them (``rebased``), costing a tenth of a second of poses at 100 Hz.
* bodies (:func:`frame_to_poses`): ``bad_name`` (unmapped, and not a valid robot id),
  ``duplicate`` (two bodies of one name in a frame: which one is the robot?) and
  ``out_of_range`` (|x| or |y| beyond :data:`~schemas.messages.WORLD_LIMIT_M`). Yaw is
  wrapped to [-pi, pi].
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence

import numpy as np

from schemas.errors import SchemaError
from schemas.keys import validate_id
from schemas.messages import WORLD_LIMIT_M, MocapFrame, Pose2D

from .errors import MappingError

__all__ = ["FrameFilter", "frame_to_poses", "parse_mapping"]


def parse_mapping(entries: Sequence[str]) -> dict[str, str]:
    """``["tb3_1=r1"]`` -> ``{"tb3_1": "r1"}``; ids validated, at most one body per robot."""
    mapping: dict[str, str] = {}
    for entry in entries:
        name, sep, robot_id = entry.partition("=")
        if not sep or not name:
            raise MappingError(f"--map {entry!r}: expected NAME=ID")
        try:
            robot_id = validate_id(robot_id)
        except ValueError as err:
            raise MappingError(f"--map {entry!r}: {err}") from err
        if robot_id in mapping.values():
            raise MappingError(f"--map {entry!r}: robot {robot_id} is already mapped")
        mapping[name] = robot_id
    return mapping


class FrameFilter:
    """Drops repeated, reordered and leaping frames; re-anchors on a restarted source.

    ``dropped`` counts every dropped frame, ``reasons`` them by reason (module docstring).
    """

    def __init__(self, max_jump_s: float = 10.0, rebase_after: int = 10,
                 chain_gap_s: float = 1.0, max_number_jump: int = 100_000) -> None:
        self._max_jump = max_jump_s
        self._max_number_jump = max_number_jump
        self._rebase_after = rebase_after
        self._chain_gap = chain_gap_s
        self._last: tuple[int, float] | None = None
        self._chain: list[tuple[int, float]] = []   # consecutive dropped frames, consistent
        self.dropped = 0
        self.reasons: Counter[str] = Counter()

    def check(self, frame: MocapFrame) -> str | None:
        """None when ``frame`` is accepted (it becomes the last one), else why it is not."""
        here = (frame.frame_number, frame.stamp)
        last = self._last
        if last is None or (last[0] < here[0] <= last[0] + self._max_number_jump
                            and last[1] < here[1] <= last[1] + self._max_jump):
            self._last, self._chain = here, []
            return None
        if here[0] <= last[0] or here[1] <= last[1]:
            reason = "out_of_order"
        else:
            reason = "stamp_jump" if here[1] > last[1] + self._max_jump else "number_jump"
        if self._chain and not (self._chain[-1][0] < here[0] and
                                self._chain[-1][1] < here[1] <= self._chain[-1][1]
                                + self._chain_gap):
            self._chain = []
        self._chain.append(here)
        if len(self._chain) >= self._rebase_after:
            self._last, self._chain = here, []
            self.reasons["rebased"] += 1
            return None
        self.dropped += 1
        self.reasons[reason] += 1
        return reason

    def accept(self, frame: MocapFrame) -> bool:
        return self.check(frame) is None


def frame_to_poses(frame: MocapFrame, mapping: Mapping[str, str] | None, noise_std: float,
                   rng: np.random.Generator,
                   rejected: Counter[str] | None = None) -> list[tuple[str, Pose2D]]:
    """Poses of the tracked bodies of one frame, stamped with the frame's stamp.

    Occluded bodies are skipped, never published as zeros. With a mapping, only
    mapped bodies are published, under their robot id; without one, every body
    under its own name. ``noise_std`` (m; a tenth of it in rad for yaw) models
    tracker jitter. Bodies refused (module docstring) are counted in ``rejected``.
    """
    count: Counter[str] = Counter() if rejected is None else rejected
    names = Counter(body.name for body in frame.bodies)
    out: list[tuple[str, Pose2D]] = []
    for body in frame.bodies:
        if body.occluded:
            continue
        robot_id = body.name if mapping is None else mapping.get(body.name)
        if robot_id is None:
            continue
        if names[body.name] > 1:
            count["duplicate"] += 1
            continue
        try:
            validate_id(robot_id)
        except SchemaError:
            count["bad_name"] += 1
            continue
        x, y, yaw = body.x, body.y, body.yaw
        if not (abs(x) <= WORLD_LIMIT_M and abs(y) <= WORLD_LIMIT_M):
            count["out_of_range"] += 1
            continue
        if noise_std > 0.0:
            dx, dy, dyaw = rng.normal(0.0, noise_std, 3)
            x, y, yaw = x + dx, y + dy, yaw + 0.1 * dyaw
        out.append((robot_id, Pose2D(stamp=frame.stamp, x=x, y=y,
                                     yaw=math.remainder(yaw, 2.0 * math.pi))))
    return out
