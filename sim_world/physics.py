"""Pure kinematics, ir-sim style: ``(state, command, dt) -> state`` for the whole fleet."""

from __future__ import annotations

import math

import numpy as np

from sim_world.errors import InvalidInputError

__all__ = ["clip_commands", "holonomic_step", "unicycle_kernel", "unicycle_step"]

_EPS = float(np.finfo(np.float64).eps)


def unicycle_step(state: np.ndarray, command: np.ndarray, dt: float) -> np.ndarray:
    """Exact integration of constant (v, omega) over dt.

    state: (K, 3) [x m, y m, yaw rad]; command: (K, 2) [v m/s, omega rad/s]; dt s >= 0.
    Returns (K, 3) with yaw wrapped to (-pi, pi].

    The arc's chord has length ``v dt sinc(omega dt / 2)`` and heading ``yaw + omega dt / 2``;
    this form has no 1/omega, so it is exact and stable through omega = 0.
    """
    s = _check(state, 3, "state")
    u = _check(command, 2, "command")
    if s.shape[0] != u.shape[0]:
        raise InvalidInputError(f"{s.shape[0]} states but {u.shape[0]} commands")
    if not (math.isfinite(dt) and dt >= 0.0):
        raise InvalidInputError(f"dt must be finite and >= 0, got {dt!r}")
    return unicycle_kernel(s, u[:, 0], u[:, 1], dt)


def unicycle_kernel(state: np.ndarray, v: np.ndarray, w: np.ndarray, dt: float) -> np.ndarray:
    """:func:`unicycle_step` without the input checks, for callers whose arrays are known good.

    state: (K, 3) float64; v, w: (K,) float64; dt >= 0. The world calls this every physics
    step on its own state, where the checks cost as much as the arithmetic.
    """
    half = w * (0.5 * dt)  # the same bits as 0.5 * w * dt: halving is exact
    # sin(h)/h with h -> eps at 0 (where it is 1 to the last bit), as numpy's sinc does
    # internally but without its pi scaling round trip and wrapper overhead
    y = np.where(half, half, _EPS)  # half is falsy exactly where half == 0.0 (and -0.0)
    chord = v * dt * (np.sin(y) / y)
    yaw = state[:, 2]
    heading = yaw + half
    out = np.empty_like(state)
    np.cos(heading, out=out[:, 0])
    out[:, 0] *= chord
    out[:, 0] += state[:, 0]
    np.sin(heading, out=out[:, 1])
    out[:, 1] *= chord
    out[:, 1] += state[:, 1]
    # wrap_angle(yaw + w dt), the same operations in place
    a = out[:, 2]
    np.multiply(w, dt, out=a)
    a += yaw
    np.subtract(np.pi, a, out=a)
    np.mod(a, 2.0 * np.pi, out=a)
    np.subtract(np.pi, a, out=a)
    return out


def clip_commands(command: np.ndarray, v_max: np.ndarray, w_max: np.ndarray) -> np.ndarray:
    """Clip [v, omega] to [-v_max, v_max] x [-w_max, w_max]; non-finite entries become 0.

    command: (K, 2) [m/s, rad/s]; v_max, w_max: (K,) >= 0. A NaN must never move a body,
    and an inf is as untrustworthy as a NaN, so both are zeroed rather than saturated.
    """
    u = _check(command, 2, "command")
    vm = np.asarray(v_max, dtype=np.float64).reshape(-1)
    wm = np.asarray(w_max, dtype=np.float64).reshape(-1)
    if vm.shape[0] != u.shape[0] or wm.shape[0] != u.shape[0]:
        raise InvalidInputError("v_max and w_max need one entry per command")
    safe = np.where(np.isfinite(u), u, 0.0)
    out = np.empty_like(safe)
    out[:, 0] = np.clip(safe[:, 0], -vm, vm)
    out[:, 1] = np.clip(safe[:, 1], -wm, wm)
    return out


def holonomic_step(positions: np.ndarray, velocities: np.ndarray, dt: float) -> np.ndarray:
    """positions (K, 2) m + velocities (K, 2) m/s * dt s -> (K, 2) m."""
    p = _check(positions, 2, "positions")
    v = _check(velocities, 2, "velocities")
    if p.shape != v.shape:
        raise InvalidInputError(f"positions {p.shape} and velocities {v.shape} differ")
    return p + v * dt


def _check(a: np.ndarray, cols: int, name: str) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != cols:
        raise InvalidInputError(f"{name} must have shape (K, {cols}), got {arr.shape}")
    return arr
