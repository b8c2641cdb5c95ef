"""The controller integrated finely (RK4, 1 kHz) from many starts."""

from __future__ import annotations

import math

import numpy as np
import pytest

from agent.controller import choose_reverse, make_controller, make_fleet_controller
from agent.errors import InvalidParamsError
from agent.params import NavigatorParams
from schemas.angles import wrap_angle

DT = 1e-3


def _rk4(ctrl, x, w, rev, steps):
    """Integrate the unicycle under ctrl; yields (state, v, omega) per step."""
    def f(s):
        v, om = ctrl(s, w, rev)
        return np.stack([v * np.cos(s[:, 2]), v * np.sin(s[:, 2]), om], axis=1), v, om
    for _ in range(steps):
        k1, v, om = f(x)
        k2, _, _ = f(x + 0.5 * DT * k1)
        k3, _, _ = f(x + 0.5 * DT * k2)
        k4, _, _ = f(x + DT * k3)
        x = x + DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        yield x, v, om


def _starts(n, rng):
    r0 = rng.uniform(0.05, 3.0, n)
    ang = rng.uniform(-np.pi, np.pi, n)
    yaw = rng.uniform(-np.pi, np.pi, n)
    return np.stack([r0 * np.cos(ang), r0 * np.sin(ang), yaw], axis=1)


def _sigma(x, w, rev, forward_only):
    psi = wrap_angle(x[:, 2] - np.arctan2(x[:, 1] - w[:, 1], x[:, 0] - w[:, 0]))
    sg = np.where(psi >= 0, 1.0, -1.0)
    return np.where(rev & (not forward_only), psi, psi - sg * np.pi)


@pytest.mark.parametrize(("k1_per_v_max", "k0", "approach_gain"),
                         [(1.0, 1.0, 0.0), (1.0, 3.0, 0.0), (1.0, 6.0, 0.0), (2.0, 1.5, 0.0),
                          (4.0, 0.75, 0.0), (1.0, 3.0, None), (1.0, 1.0, 40.0)])
@pytest.mark.parametrize("forward_only", [False, True])
def test_bounds_monotone_R_and_finite_time_sigma(forward_only: bool, k1_per_v_max: float,
                                                 k0: float, approach_gain: float | None) -> None:
    """K1 > v_max saturates the speed at v_max, an approach gain speeds the robot up along
    the line to W; the bounds and R' <= 0 hold all the same."""
    p = NavigatorParams(forward_only=forward_only, k0=k0, k1=k1_per_v_max * 0.22,
                        approach_gain=approach_gain)
    k1, k2 = p.gains()
    ctrl = make_fleet_controller(k1, k2, k0=k0, approach_gain=p.approach,
                                 forward_only=forward_only, v_max=p.v_max, w_max=p.w_max)
    rng = np.random.default_rng(3)
    x = _starts(300, rng)
    w = np.zeros((300, 2))
    rev = np.array([choose_reverse(s, w[0], forward_only) for s in x])
    sigma0 = np.abs(_sigma(x, w, rev, forward_only))
    t_reach = 2 * np.sqrt(sigma0) / k2  # sigma' = -k2 sqrt|sigma| sgn(sigma)
    bound_w = k2 * (math.sqrt(math.pi) if forward_only else math.sqrt(math.pi / 2)) + k1 * k0
    assert bound_w <= p.w_max + 1e-9
    r_prev = np.hypot(x[:, 0], x[:, 1])
    r_start = r_prev.copy()
    reached = np.zeros(300, bool)
    steps = max(4000, math.ceil((float(t_reach.max()) + 0.05) / DT))  # every sigma reaches 0
    for i, (xs, v, om) in enumerate(_rk4(ctrl, x, w, rev, steps), start=1):
        assert np.all(np.abs(v) <= min(k1, p.v_max) + 1e-12)
        assert np.all(np.abs(om) <= p.w_max + 1e-9)
        r = np.hypot(xs[:, 0], xs[:, 1])
        # R never increases (1e-8 m: RK4 stages straddling the forward-only v switch, where
        # v jumps by K1 tanh(K0 R); 2e-9 m seen at K0 = 6, 1e-10 m at K0 = 1)
        assert np.all(r <= r_prev + 1e-8)
        r_prev = r
        due = i * DT >= t_reach + 0.02
        sig = np.abs(_sigma(xs, w, rev, forward_only))
        reached |= due & (sig < 1e-3)
        assert np.all(sig[due] < 1e-3), "sigma must be 0 after 2 sqrt|sigma0| / K2"
    assert reached.all()
    assert np.all(r_prev < r_start)


def test_converges_onto_waypoint() -> None:
    ctrl = make_fleet_controller(1.0, 3.0)
    rng = np.random.default_rng(4)
    x = _starts(100, rng)
    w = rng.uniform(-1, 1, (100, 2))
    x[:, :2] += w
    rev = np.array([choose_reverse(s, ww, False) for s, ww in zip(x, w, strict=True)])
    xs = x
    for xs, _, _ in _rk4(ctrl, x, w, rev, 8000):  # noqa: B007 - keep the final state
        pass
    assert np.max(np.hypot(xs[:, 0] - w[:, 0], xs[:, 1] - w[:, 1])) < 1e-2


def test_scalar_controller_matches_fleet_and_is_regular_at_R0() -> None:
    c = make_controller(0.22, 2.0)
    f = make_fleet_controller(0.22, 2.0)
    pose, w = np.array([1.0, 0.5, 2.0]), np.array([0.2, -0.1])
    v, om = c(pose, w, True)
    fv, fom = f(pose[None], w[None], np.array([True]))
    assert (v, om) == (float(fv[0]), float(fom[0]))
    v0, om0 = c(np.array([0.3, 0.3, 0.4]), np.array([0.3, 0.3]), True)
    assert v0 == 0.0 and math.isfinite(om0)
    # reverse latch: facing away from W drives backwards, facing it drives forwards
    assert c(np.array([1.0, 0.0, 0.0]), np.zeros(2), True)[0] < 0
    assert c(np.array([1.0, 0.0, math.pi]), np.zeros(2), False)[0] > 0


@pytest.mark.parametrize("k0", [1.0, 4.0])
def test_speed_law_is_k1_tanh_k0_r(k0: float) -> None:
    """The speed is K1 tanh(K0 R) (checked against the formula at random R, heading on W),
    so dR/dt = -K1 tanh(K0 R) there: a larger K0 is faster on short waypoints."""
    c = make_controller(0.22, 1.0, k0=k0)
    for r in (0.02, 0.1, 0.3, 1.0, 2.5):
        v, _ = c(np.array([r, 0.0, math.pi]), np.zeros(2), False)  # facing W
        assert v == pytest.approx(0.22 * math.tanh(k0 * r), rel=1e-12)


def test_speed_saturates_at_v_max() -> None:
    """With K1 > v_max the speed is min(K1 tanh(K0 R), v_max): faster than K1 = v_max at
    every R for the same K1 K0 (the same omega bound), never above v_max."""
    sat = make_controller(0.44, 1.0, k0=1.5, v_max=0.22)
    plain = make_controller(0.22, 1.0, k0=3.0, v_max=0.22)
    for r in (0.02, 0.1, 0.3, 0.5, 1.0, 2.5):
        pose = np.array([r, 0.0, math.pi])  # facing W
        v, _ = sat(pose, np.zeros(2), False)
        assert v == pytest.approx(min(0.44 * math.tanh(1.5 * r), 0.22), rel=1e-12)
        assert v >= plain(pose, np.zeros(2), False)[0]
    fleet = make_fleet_controller(0.44, 1.0, k0=1.5, v_max=0.22)
    pose, w = np.array([0.4, 0.3, 2.0]), np.array([0.0, -0.1])
    fv, fom = fleet(pose[None], w[None], np.array([True]))
    assert sat(pose, w, True) == (float(fv[0]), float(fom[0]))


def test_approach_gain_speeds_up_along_the_line_and_not_across() -> None:
    """With K_a, at random poses (brute force against the formula): the speed is
    min(v_max, max(K1 tanh(K0 R), min(K_a R, K1 tanh(K0 R) / |sin psi|))), never below the
    law without it, its component across the line to W never above K1 tanh(K0 R); heading
    at W it is min(v_max, K_a R); the scalar law and the fleet's agree."""
    k1, k2, k0, ka, v_max = 0.22, 1.7393, 3.0, 5.68, 0.22
    fast = make_controller(k1, k2, k0=k0, approach_gain=ka, v_max=v_max, w_max=2.84)
    plain = make_controller(k1, k2, k0=k0, v_max=v_max, w_max=2.84)
    fleet = make_fleet_controller(k1, k2, k0=k0, approach_gain=ka, v_max=v_max, w_max=2.84)
    rng = np.random.default_rng(11)
    poses = _starts(2000, rng)
    rev = np.array([choose_reverse(s, np.zeros(2), False) for s in poses])
    fv, fom = fleet(poses, np.zeros((2000, 2)), rev)
    for pose, rv, v_f, om_f in zip(poses, rev, fv, fom, strict=True):
        v, om = fast(pose, np.zeros(2), bool(rv))
        assert v == pytest.approx(float(v_f), rel=1e-12, abs=1e-15)
        assert om == pytest.approx(float(om_f), rel=1e-12, abs=1e-12)
        r = math.hypot(pose[0], pose[1])
        psi = wrap_angle(pose[2] - math.atan2(pose[1], pose[0]))
        across = k1 * math.tanh(k0 * r)
        sin = abs(math.sin(psi))
        want = min(v_max, max(across, min(ka * r, across / sin if sin > 0.0 else math.inf)))
        assert abs(v) == pytest.approx(want, rel=1e-9) or (v == 0.0 and math.cos(psi) == 0.0)
        assert abs(v) >= abs(plain(pose, np.zeros(2), bool(rv))[0]) - 1e-15
        assert abs(v) * sin <= across * (1 + 1e-12) + 1e-15
        assert abs(om) <= 2.84 + 1e-9
    for r in (0.005, 0.02, 0.0387, 0.1, 1.0):
        v, om = fast(np.array([r, 0.0, math.pi]), np.zeros(2), False)  # heading at W
        assert v == pytest.approx(min(v_max, ka * r), rel=1e-12) and abs(om) < 1e-12


@pytest.mark.parametrize("period_s", [0.01, 0.05, 0.17])
def test_approach_gain_never_drives_past_w_within_a_held_command(period_s: float) -> None:
    """Commands held for less than 1 / K_a (the sim and the lab hold each for one pose
    period): heading at W from 1 m, R falls at every command, stays positive, and the
    robot arrives within 1 mm of W."""
    ka = 5.68
    ctrl = make_controller(0.22, 1.7393, k0=3.0, approach_gain=ka, v_max=0.22, w_max=2.84)
    pose = np.array([1.0, 0.0, math.pi])
    r_prev = 1.0
    for _ in range(int(6.0 / period_s)):
        v, _ = ctrl(pose, np.zeros(2), False)  # on the line to W: the heading stays
        pose = pose + period_s * np.array([v * math.cos(pose[2]), v * math.sin(pose[2]), 0.0])
        assert 0.0 < pose[0] < r_prev
        r_prev = float(pose[0])
        if r_prev < 1e-4:
            break
    assert pose[0] < 1e-3


def test_choose_reverse_latch() -> None:
    w = np.zeros(2)
    assert choose_reverse(np.array([1.0, 0.0, 0.0]), w, False)  # faced away
    assert not choose_reverse(np.array([1.0, 0.0, math.pi]), w, False)  # faced W
    assert not choose_reverse(np.array([1.0, 0.0, 0.0]), w, True)  # forward-only


@pytest.mark.parametrize(
    ("k1", "k2", "kw"),
    [(0.3, 1.0, {"v_max": 0.0}), (0.22, 2.2, {"w_max": 2.84}), (0.0, 1.0, {}),
     (0.1, float("nan"), {}), (0.22, 1.5, {"w_max": 2.84, "forward_only": True}),
     (0.22, 2.0, {"w_max": 2.84, "k0": 4.0}), (0.22, 1.0, {"k0": 0.0}),
     (0.22, 1.0, {"approach_gain": -1.0}), (0.22, 1.0, {"approach_gain": math.inf})],
)
def test_gains_checked_against_limits(k1, k2, kw) -> None:
    with pytest.raises(InvalidParamsError):
        make_controller(k1, k2, **kw)
