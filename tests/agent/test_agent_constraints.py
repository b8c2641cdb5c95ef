"""D against brute force: discs with d <= D are free, discs 1 cm larger are not."""

from __future__ import annotations

import numpy as np
import pytest
from agent_test_helpers import brute_obstacles, disc_clearance
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.constraints import compute_D
from agent.params import NavigatorParams
from agent.scan import MeasurementSet, ScanInput, measurement_points

R = 0.135
T = 0.25
V_OBS = 1.5
RANGE_MAX = 8.0
MODES = ["exact", "speed_only", "direction_only", "worst_case"]


@st.composite
def scans(draw: st.DrawFn) -> tuple[ScanInput, float]:
    n = draw(st.integers(6, 40))
    ranges = draw(st.lists(
        st.one_of(st.floats(0.3, 9.0), st.just(np.inf), st.just(-np.inf)),
        min_size=n, max_size=n))
    speeds = draw(st.lists(st.floats(-1.2, 1.2), min_size=2 * n, max_size=2 * n))
    moving = draw(st.lists(st.booleans(), min_size=n, max_size=n))
    vel = np.array(speeds).reshape(n, 2) * np.array(moving)[:, None]
    goal_bearing = draw(st.floats(-np.pi, np.pi))
    scan = ScanInput(np.array(ranges), angle_min=-np.pi, angle_increment=2 * np.pi / n,
                     velocities=vel, moving=np.array(moving))
    return scan, goal_bearing


def _check_against_brute_force(ms: MeasurementSet, dirs: np.ndarray, mode: str) -> None:
    D = compute_D(ms, dirs, R, T, mode, V_OBS, RANGE_MAX)
    q, rq = brute_obstacles(ms.points, ms.velocities, ms.moving, R, T, mode, V_OBS)
    assert D.shape == dirs.shape
    assert np.all((D >= 0) & (D <= RANGE_MAX))
    if np.all(D == 0):
        # only when an obstacle (swept) reaches the inflated robot itself
        assert np.min(np.hypot(q[:, 0], q[:, 1]) - rq) <= 1e-9
        return
    assert np.min(np.hypot(q[:, 0], q[:, 1]) - rq) > -1e-9
    for theta, d in zip(dirs, D, strict=True):
        for frac in (1.0, 0.5, 0.1):
            assert disc_clearance(q, rq, theta, frac * d) >= -1e-7
        if d < RANGE_MAX - 0.01:
            assert disc_clearance(q, rq, theta, d + 0.01) < 0.0


@pytest.mark.parametrize("mode", MODES)
@settings(max_examples=60, deadline=None)
@given(data=scans())
def test_D_free_and_tight_for_every_mode(mode: str, data: tuple[ScanInput, float]) -> None:
    scan, bearing = data
    params = NavigatorParams()
    ms = measurement_points(scan, params)
    dirs = np.append(scan.angles(), bearing)
    _check_against_brute_force(ms, dirs, mode)


@settings(max_examples=200, deadline=None)
@given(
    px=st.floats(-3, 3), py=st.floats(-3, 3), vx=st.floats(-2, 2), vy=st.floats(-2, 2),
    theta=st.floats(-np.pi, np.pi),
)
def test_swept_closed_form_matches_dense_tau(px, py, vx, vy, theta) -> None:
    p, v = np.array([[px, py]]), np.array([[vx, vy]])
    ms = MeasurementSet(p, v, np.array([True]), np.array([False]))
    got = compute_D(ms, np.array([theta]), R, T, "exact", V_OBS, RANGE_MAX)[0]
    taus = np.linspace(0.0, T, 20001)
    q = p + taus[:, None] * v
    u = np.array([np.cos(theta), np.sin(theta)])
    if np.min(np.hypot(q[:, 0], q[:, 1])) <= R + 1e-9:
        assert got == 0.0 or np.min(np.hypot(q[:, 0], q[:, 1])) > R - 1e-6
        return
    a = q @ u + R
    b = np.einsum("ij,ij->i", q, q) - R * R
    g = np.where(a > 0, b / (2 * np.where(a > 0, a, 1.0)), np.inf)
    d_ref = min(float(g.min()), RANGE_MAX)
    # dense sampling can only overestimate the minimum, by at most a second-order amount
    assert got <= d_ref + 1e-9
    assert got >= d_ref - 1e-6 * max(1.0, d_ref)


def test_interior_minimum_is_found() -> None:
    # a point crossing in front of the robot: its closest approach to the ray is mid-horizon
    p, v = np.array([[1.0, -0.3]]), np.array([[0.0, 2.4]])
    ms = MeasurementSet(p, v, np.array([True]), np.array([False]))
    got = compute_D(ms, np.array([0.0]), R, T, "exact", V_OBS, RANGE_MAX)[0]
    ends = MeasurementSet(np.vstack([p, p + T * v]), np.zeros((2, 2)),
                          np.zeros(2, bool), np.zeros(2, bool))
    d_ends = compute_D(ends, np.array([0.0]), R, T, "exact", V_OBS, RANGE_MAX)[0]
    static_mid = MeasurementSet(np.array([[1.0, 0.0]]), np.zeros((1, 2)),
                                np.zeros(1, bool), np.zeros(1, bool))
    d_mid = compute_D(static_mid, np.array([0.0]), R, T, "exact", V_OBS, RANGE_MAX)[0]
    assert got == pytest.approx(d_mid, abs=1e-12)  # (1 - r)/2 at tau = 0.125
    assert got < d_ends - 0.03  # the ends alone would miss the closest approach


def test_static_rule_closed_form() -> None:
    ms = MeasurementSet(np.array([[2.0, 0.0]]), np.zeros((1, 2)), np.zeros(1, bool),
                        np.zeros(1, bool))
    D = compute_D(ms, np.array([0.0, np.pi / 3, np.pi / 2, np.pi]), R, T, "exact", V_OBS,
                  RANGE_MAX)
    assert D[0] == pytest.approx((2.0 - R) / 2)
    assert D[1] == pytest.approx((4 - R * R) / (2 * (1.0 + R)))
    assert D[2] == RANGE_MAX  # (4 - r^2) / 2r = 14.7 m, clipped to range_max
    assert D[3] == RANGE_MAX  # behind: never limits


def test_point_inside_inflated_robot_blocks_everything() -> None:
    ms = MeasurementSet(np.array([[0.1, 0.0], [3.0, 0.0]]), np.zeros((2, 2)),
                        np.zeros(2, bool), np.zeros(2, bool))
    assert np.all(compute_D(ms, np.linspace(-3, 3, 7), R, T, "exact", V_OBS, RANGE_MAX) == 0)


def test_unconfirmed_points_use_worst_case_in_exact_mode() -> None:
    p = np.array([[2.0, 0.0]])
    ms = MeasurementSet(p, np.zeros((1, 2)), np.array([True]), np.array([True]))
    got = compute_D(ms, np.array([0.0]), R, T, "exact", V_OBS, RANGE_MAX)[0]
    assert got == pytest.approx((2.0 - (R + V_OBS * T)) / 2)
