"""Bounded feedback controller F(R, psi; W) of paper eq. 2-4 (deploy/docs/navigator.md
section 7).

``R = |p - W|`` and ``psi = wrap(yaw - atan2(p - W))``. The law makes
``psi' = -K2 sqrt|sigma| sgn(sigma)`` exactly (the second omega term cancels the
drift ``-(v/R) sin psi``) and ``R' = -K1 tanh(K0 R) |cos psi| <= 0``, so the robot
never leaves the disc of radius R0 around W. The paper's law is K0 = 1; a gain inside the
tanh keeps the robot at speed on short waypoints (tanh(R) ~ R below 1 m) and only adds
``K1 K0`` to the omega bound (``tanh(K0 R)/R <= K0``).

Given ``v_max``, the speed is saturated: ``|v| = min(K1 tanh(K0 R), v_max)``, so ``K1`` may
exceed ``v_max`` (full speed from a shorter R on). The drift term uses the saturated speed,
so ``psi'`` is unchanged, ``R' = -min(K1 tanh(K0 R), v_max) |cos psi| <= 0`` and
``|omega| <= K2 sqrt(pi/2) + K1 K0`` still (``min(K1 tanh(K0 R), v_max)/R <= K1 K0``).

With an approach gain ``K_a`` (1/s, 0: the law above) the speed rises where the heading
allows it: ``S = min(v_max, max(K1 tanh(K0 R), min(K_a R, K1 tanh(K0 R) / |sin psi|)))``.
The speed across the line to W, ``S |sin psi|``, stays within ``K1 tanh(K0 R)``, so the
drift term ``(S/R) sin psi`` and with it the omega bound are those of the law above;
``R' = -S |cos psi| <= 0`` still, and the robot driving straight at W keeps ``v_max`` until
``R = v_max / K_a`` and then closes in as ``exp(-K_a t)``, never overshooting a held
command shorter than ``1 / K_a``.
"""

from __future__ import annotations

import math
from typing import Protocol

import numpy as np

from agent.errors import InvalidParamsError
from agent.params import omega_bound_factor
from schemas.angles import wrap_angle

__all__ = [
    "Controller",
    "FleetController",
    "choose_reverse",
    "make_controller",
    "make_fleet_controller",
]


class Controller(Protocol):
    def __call__(
        self, pose: np.ndarray, waypoint: np.ndarray, reverse: bool
    ) -> tuple[float, float]: ...


class FleetController(Protocol):
    def __call__(
        self, poses: np.ndarray, waypoints: np.ndarray, reverse: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]: ...


def choose_reverse(pose: np.ndarray, waypoint: np.ndarray, forward_only: bool) -> bool:
    """Forward/reverse latch at adoption: reverse iff ``cos(psi0) >= 0`` and reversing is allowed.

    pose (3,) [x, y, yaw] (m, m, rad), waypoint (2,) (m), both world frame. A waypoint
    at the robot's own position (R0 = 0) needs no motion and reports forward.
    """
    if forward_only:
        return False
    dx = float(pose[0]) - float(waypoint[0])
    dy = float(pose[1]) - float(waypoint[1])
    if dx == 0.0 and dy == 0.0:
        return False
    psi0 = float(pose[2]) - math.atan2(dy, dx)
    return math.cos(psi0) >= 0.0


def _tanh_over_r(r: np.ndarray, k0: float) -> np.ndarray:
    # tanh(k0 R)/R -> k0 at R = 0; below 1e-8 the series k0 (1 - (k0 R)^2/3) is k0 in float64.
    safe = np.where(r > 1e-8, r, 1.0)
    return np.where(r > 1e-8, np.tanh(k0 * safe) / safe, k0)


def _check_gains(
    k1: float, k2: float, k0: float, forward_only: bool, v_max: float | None,
    w_max: float | None
) -> None:
    for name, k in (("k1", k1), ("k2", k2), ("k0", k0)):
        if not (math.isfinite(k) and k > 0.0):
            raise InvalidParamsError(f"gain {name} must be finite and > 0, got {k}")
    if v_max is not None and not (math.isfinite(v_max) and v_max > 0.0):
        raise InvalidParamsError(f"v_max must be finite and > 0, got {v_max}")
    if w_max is not None:
        bound = k2 * omega_bound_factor(forward_only) + k1 * k0
        if bound > w_max * (1 + 1e-9):
            raise InvalidParamsError(
                f"omega bound {bound:.4f} (k2*{omega_bound_factor(forward_only):.4f} + k1*k0) "
                f"exceeds w_max = {w_max}"
            )


def _check_approach_gain(approach_gain: float) -> None:
    if not (math.isfinite(approach_gain) and approach_gain >= 0.0):
        raise InvalidParamsError(f"approach_gain must be finite and >= 0, got {approach_gain}")


def make_fleet_controller(
    k1: float,
    k2: float,
    *,
    k0: float = 1.0,
    approach_gain: float = 0.0,
    forward_only: bool = False,
    v_max: float | None = None,
    w_max: float | None = None,
) -> FleetController:
    """Whole-fleet control law; gains are checked once against the limits.

    The returned function takes poses (K, 3) [x, y, yaw] (m, m, rad), waypoints
    (K, 2) (m), reverse (K,) bool latches, and returns (v (K,) m/s, omega (K,) rad/s);
    ``|v| <= v_max`` when given (the saturation of the module docstring); approach_gain
    (1/s): ``K_a`` of the module docstring (0: the speed depends on R alone).
    """
    _check_gains(k1, k2, k0, forward_only, v_max, w_max)
    _check_approach_gain(approach_gain)
    v_sat = math.inf if v_max is None else v_max

    def control(
        poses: np.ndarray, waypoints: np.ndarray, reverse: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        poses = np.asarray(poses, dtype=float).reshape(-1, 3)
        waypoints = np.asarray(waypoints, dtype=float).reshape(-1, 2)
        rev = np.asarray(reverse, dtype=bool).reshape(-1)
        dx = poses[:, 0] - waypoints[:, 0]
        dy = poses[:, 1] - waypoints[:, 1]
        r = np.hypot(dx, dy)
        psi = wrap_angle(poses[:, 2] - np.arctan2(dy, dx))
        # sgn(psi) with sgn(0) = +1 so that facing straight away still yields |sigma| = pi
        sgn_psi = np.where(psi >= 0.0, 1.0, -1.0)
        cos_psi = np.cos(psi)
        if forward_only:
            sigma = psi - sgn_psi * np.pi
            drive = np.where(cos_psi < 0.0, 1.0, 0.0)  # turn in place until facing W
        else:
            sigma = np.where(rev, psi, psi - sgn_psi * np.pi)
            drive = -np.sign(cos_psi)
        sin_psi = np.sin(psi)
        # S / R, written with tanh(k0 R)/R so that R = 0 is regular
        safe = np.where(r > 1e-8, r, 1.0)
        across = k1 * _tanh_over_r(r, k0)  # the K0 law's S / R
        cap = np.where(r > 1e-8, v_sat / safe, np.inf)
        speed_over_r = np.minimum(across, cap)
        speed = np.minimum(k1 * np.tanh(k0 * r), v_sat)
        if approach_gain > 0.0:
            # the speed across the line to W stays k1 tanh(k0 R): divide it by |sin psi|
            along = np.minimum(approach_gain, across / np.maximum(np.abs(sin_psi), 1e-300))
            speed_over_r = np.minimum(np.maximum(speed_over_r, along), cap)
            speed = np.maximum(speed, np.minimum(speed_over_r * r, v_sat))
        omega = -k2 * np.sqrt(np.abs(sigma)) * np.sign(sigma) + (
            speed_over_r * drive * sin_psi
        )
        return speed * drive, omega

    return control


def make_controller(
    k1: float,
    k2: float,
    *,
    k0: float = 1.0,
    approach_gain: float = 0.0,
    forward_only: bool = False,
    v_max: float | None = None,
    w_max: float | None = None,
) -> Controller:
    """Single-robot control law F(R, psi; W); see :func:`make_fleet_controller`.

    The returned function maps pose (3,) world, waypoint (2,) world and the
    reverse latch to ``(v m/s, omega rad/s)``.
    """
    _check_gains(k1, k2, k0, forward_only, v_max, w_max)
    _check_approach_gain(approach_gain)
    v_sat = math.inf if v_max is None else v_max

    # scalar twin of make_fleet_controller's law: numpy's per-call overhead dominates
    # at one robot, and this runs at the mocap rate
    def control(pose: np.ndarray, waypoint: np.ndarray, reverse: bool) -> tuple[float, float]:
        dx = float(pose[0]) - float(waypoint[0])
        dy = float(pose[1]) - float(waypoint[1])
        r = math.hypot(dx, dy)
        psi = wrap_angle(float(pose[2]) - math.atan2(dy, dx))
        sgn_psi = 1.0 if psi >= 0.0 else -1.0
        cos_psi = math.cos(psi)
        if forward_only:
            sigma = psi - sgn_psi * math.pi
            drive = 1.0 if cos_psi < 0.0 else 0.0
        else:
            sigma = psi if reverse else psi - sgn_psi * math.pi
            drive = -1.0 if cos_psi > 0.0 else (1.0 if cos_psi < 0.0 else 0.0)
        sin_psi = math.sin(psi)
        speed = min(k1 * math.tanh(k0 * r), v_sat)
        across = k1 * (math.tanh(k0 * r) / r) if r > 1e-8 else k1 * k0  # the K0 law's S / R
        speed_over_r = min(across, v_sat / r) if r > 1e-8 else across
        if approach_gain > 0.0 and r > 1e-8:
            # the speed across the line to W stays k1 tanh(k0 R): divide it by |sin psi|
            along = (approach_gain if sin_psi == 0.0
                     else min(approach_gain, across / abs(sin_psi)))
            speed_over_r = min(max(speed_over_r, along), v_sat / r)
            speed = max(speed, min(speed_over_r * r, v_sat))
        sgn_sigma = 1.0 if sigma > 0.0 else (-1.0 if sigma < 0.0 else 0.0)
        omega = -k2 * math.sqrt(abs(sigma)) * sgn_sigma + speed_over_r * drive * sin_psi
        return speed * drive, omega

    return control
