"""Scripted humans: constant-speed walkers along waypoint lists."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from sim_world.errors import InvalidInputError, WorldConfigError

__all__ = ["WaypointWalker", "waypoint_velocity"]


@dataclass
class WaypointWalker:
    """A walker heading for ``waypoints[index]`` at ``speed``.

    waypoints: (W, 2) m, W >= 1; speed: m/s >= 0; loop: after the last waypoint go back to
    the first, otherwise stop on the last. ``index`` is the initial target; the world keeps
    the running index itself, so a walker can be shared by several specs.
    """

    waypoints: np.ndarray
    speed: float
    loop: bool
    index: int = 0

    def __post_init__(self) -> None:
        w = np.asarray(self.waypoints, dtype=np.float64)
        if w.ndim != 2 or w.shape[1] != 2 or w.shape[0] < 1 or not np.all(np.isfinite(w)):
            raise WorldConfigError(f"waypoints must be finite with shape (W, 2), got {w.shape}")
        if not (math.isfinite(self.speed) and self.speed >= 0.0):
            raise WorldConfigError(f"walker speed must be finite and >= 0, got {self.speed}")
        if not 0 <= self.index < w.shape[0]:
            raise WorldConfigError(f"walker index {self.index} outside 0..{w.shape[0] - 1}")
        w.setflags(write=False)
        self.waypoints = w


def waypoint_velocity(
    position: np.ndarray, walker: WaypointWalker, dt: float, index: int | None = None
) -> tuple[np.ndarray, int]:
    """Velocity for the next step of dt seconds, and the (possibly advanced) target index.

    position: (2,) m. ``index`` overrides ``walker.index`` (the world passes its running one).
    Within speed*dt of the target counts as arrival: the walker switches to the next waypoint
    and heads there at full speed (cutting the corner by at most speed*dt). At the last
    waypoint of a non-looping walker it lands exactly on it and then stays: velocity 0.
    Returns ((2,) m/s, index).
    """
    p = np.asarray(position, dtype=np.float64).reshape(-1)
    if p.shape != (2,) or not np.all(np.isfinite(p)):
        raise InvalidInputError(f"position must be 2 finite numbers, got {position!r}")
    if not (math.isfinite(dt) and dt > 0.0):
        raise InvalidInputError(f"dt must be finite and > 0, got {dt!r}")
    wps = walker.waypoints
    count = wps.shape[0]
    i = walker.index if index is None else int(index)
    reach = walker.speed * dt
    gap = wps[i] - p
    if float(np.hypot(gap[0], gap[1])) <= reach:
        nxt = (i + 1) % count if walker.loop else min(i + 1, count - 1)
        if nxt == i:  # final waypoint (or a single one): land on it and stay
            return gap / dt, i
        i = nxt
        gap = wps[i] - p
    dist = float(np.hypot(gap[0], gap[1]))
    if dist <= reach:  # next waypoint already within a step: land without overshoot
        return gap / dt, i
    return gap * (walker.speed / dist), i
