"""Mocap frames to per-robot poses (pure: no I/O, randomness passed in)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from schemas.keys import validate_id
from schemas.messages import MocapFrame, Pose2D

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
    """Drops frames whose number or stamp does not advance (repeated or out of order)."""

    def __init__(self) -> None:
        self._last_number: int | None = None
        self._last_stamp: float | None = None
        self.dropped = 0

    def accept(self, frame: MocapFrame) -> bool:
        if self._last_number is not None and (
                frame.frame_number <= self._last_number or frame.stamp <= self._last_stamp):
            self.dropped += 1
            return False
        self._last_number = frame.frame_number
        self._last_stamp = frame.stamp
        return True


def frame_to_poses(frame: MocapFrame, mapping: Mapping[str, str] | None, noise_std: float,
                   rng: np.random.Generator) -> list[tuple[str, Pose2D]]:
    """Poses of the tracked bodies of one frame, stamped with the frame's stamp.

    Occluded bodies are skipped, never published as zeros. With a mapping, only
    mapped bodies are published, under their robot id; without one, every body
    under its own name. ``noise_std`` (m; a tenth of it in rad for yaw) models
    tracker jitter.
    """
    out: list[tuple[str, Pose2D]] = []
    for body in frame.bodies:
        if body.occluded:
            continue
        robot_id = body.name if mapping is None else mapping.get(body.name)
        if robot_id is None:
            continue
        x, y, yaw = body.x, body.y, body.yaw
        if noise_std > 0.0:
            dx, dy, dyaw = rng.normal(0.0, noise_std, 3)
            x, y, yaw = x + dx, y + dy, math.remainder(yaw + 0.1 * dyaw, 2.0 * math.pi)
        out.append((robot_id, Pose2D(stamp=frame.stamp, x=x, y=y, yaw=yaw)))
    return out
