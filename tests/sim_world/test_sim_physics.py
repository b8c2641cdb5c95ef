"""Unicycle kinematics against fine RK4 integration of the ODE, and command clipping."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from schemas.angles import wrap_angle
from sim_world.errors import InvalidInputError
from sim_world.physics import clip_commands, holonomic_step, unicycle_step


def rk4_unicycle(state: np.ndarray, v: float, w: float, dt: float, n: int = 400) -> np.ndarray:
    """Integrate x' = v cos th, y' = v sin th, th' = w with n RK4 steps (yaw unwrapped)."""

    def f(s: np.ndarray) -> np.ndarray:
        return np.array([v * math.cos(s[2]), v * math.sin(s[2]), w])

    s = np.array(state, dtype=float)
    h = dt / n
    for _ in range(n):
        k1 = f(s)
        k2 = f(s + 0.5 * h * k1)
        k3 = f(s + 0.5 * h * k2)
        k4 = f(s + h * k3)
        s = s + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return s


coord = st.floats(-10.0, 10.0, allow_nan=False)
yaw = st.floats(-math.pi, math.pi, allow_nan=False)
speed = st.floats(-1.0, 1.0, allow_nan=False)
omega = st.one_of(
    st.floats(-6.0, 6.0, allow_nan=False),
    st.floats(-1e-6, 1e-6, allow_nan=False),  # the numerically delicate straight-ish arcs
    st.just(0.0),
)
step = st.floats(0.0, 1.0, allow_nan=False)


@settings(max_examples=150, deadline=None)
@given(x=coord, y=coord, th=yaw, v=speed, w=omega, dt=step)
def test_unicycle_matches_rk4(x: float, y: float, th: float, v: float, w: float, dt: float):
    got = unicycle_step(np.array([[x, y, th]]), np.array([[v, w]]), dt)[0]
    ref = rk4_unicycle(np.array([x, y, th]), v, w, dt)
    assert got[0] == pytest.approx(ref[0], abs=1e-9)
    assert got[1] == pytest.approx(ref[1], abs=1e-9)
    dyaw = math.remainder(got[2] - ref[2], 2 * math.pi)
    assert abs(dyaw) < 1e-9
    assert -math.pi < got[2] <= math.pi


def test_unicycle_whole_fleet_is_rowwise():
    rng = np.random.default_rng(3)
    states = rng.uniform(-3, 3, (20, 3))
    cmds = np.column_stack([rng.uniform(-1, 1, 20), rng.uniform(-4, 4, 20)])
    fleet = unicycle_step(states, cmds, 0.3)
    for i in range(20):
        ref = rk4_unicycle(states[i], cmds[i, 0], cmds[i, 1], 0.3)
        assert np.allclose(fleet[i, :2], ref[:2], atol=1e-9)


def test_full_circle_returns_to_start():
    # omega * dt = 2 pi: a closed circle of radius v / omega
    s = np.array([[1.0, -2.0, 0.7]])
    out = unicycle_step(s, np.array([[0.5, 2 * math.pi]]), 1.0)
    assert np.allclose(out[0, :2], s[0, :2], atol=1e-12)


@given(a=st.floats(-1e6, 1e6, allow_nan=False))
def test_wrap_angle_range_and_equivalence(a: float):
    w = float(wrap_angle(np.array(a)))
    assert -math.pi < w <= math.pi
    assert abs(math.remainder(w - a, 2 * math.pi)) < 1e-9 * max(1.0, abs(a))


def test_wrap_angle_boundaries():
    assert float(wrap_angle(np.array(math.pi))) == math.pi
    assert float(wrap_angle(np.array(-math.pi))) == math.pi


@settings(max_examples=100, deadline=None)
@given(
    v=st.floats(allow_nan=True, allow_infinity=True),
    w=st.floats(allow_nan=True, allow_infinity=True),
    vm=st.floats(0.0, 5.0),
    wm=st.floats(0.0, 5.0),
)
def test_clip_commands(v: float, w: float, vm: float, wm: float):
    out = clip_commands(np.array([[v, w]]), np.array([vm]), np.array([wm]))[0]
    for val, lim, got in ((v, vm, out[0]), (w, wm, out[1])):
        if not math.isfinite(val):
            assert got == 0.0
        else:
            assert abs(got) <= lim
            assert got == min(max(val, -lim), lim)


def test_nan_command_never_moves():
    s = np.array([[0.0, 0.0, 0.0]])
    u = clip_commands(np.array([[np.nan, np.nan]]), np.array([1.0]), np.array([1.0]))
    assert np.array_equal(unicycle_step(s, u, 0.1), s)


def test_holonomic_step():
    p = holonomic_step(np.array([[1.0, 2.0]]), np.array([[0.5, -1.0]]), 0.2)
    assert np.allclose(p, [[1.1, 1.8]])


def test_shape_errors():
    with pytest.raises(InvalidInputError):
        unicycle_step(np.zeros((2, 3)), np.zeros((3, 2)), 0.1)
    with pytest.raises(InvalidInputError):
        unicycle_step(np.zeros((2, 2)), np.zeros((2, 2)), 0.1)
    with pytest.raises(InvalidInputError):
        unicycle_step(np.zeros((1, 3)), np.zeros((1, 2)), -0.1)
    with pytest.raises(InvalidInputError):
        holonomic_step(np.zeros((2, 2)), np.zeros((1, 2)), 0.1)
