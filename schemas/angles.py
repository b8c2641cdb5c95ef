"""The one angle wrap of every package: to (-pi, pi], for a float or an array of them.

``pi - (pi - a) mod 2 pi``: Python's float ``%`` and numpy's ``np.mod`` are the same operation
(fmod, then the divisor's sign), so a float and an array element wrap to the same bits, and the
scalar path skips numpy's per-call overhead (it runs per beam cluster and per pose).
"""

from __future__ import annotations

import math
from typing import overload

import numpy as np

__all__ = ["wrap_angle"]

_TWO_PI = 2.0 * math.pi


@overload
def wrap_angle(angle: float) -> float: ...
@overload
def wrap_angle(angle: np.ndarray) -> np.ndarray: ...


def wrap_angle(angle: float | np.ndarray) -> float | np.ndarray:
    """``angle`` (rad) wrapped to (-pi, pi]; a Python or numpy float gives a float, anything
    else an array of float64 of its shape."""
    if isinstance(angle, float):
        return math.pi - (math.pi - angle) % _TWO_PI
    return np.pi - np.mod(np.pi - np.asarray(angle, dtype=np.float64), _TWO_PI)
