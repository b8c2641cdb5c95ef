"""Perception end to end on synthetic scans seen from a moving, turning robot."""

from __future__ import annotations

import math

import numpy as np
import pytest
from agent_test_helpers import ray_cast
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.constraints import compute_D
from agent.params import NavigatorParams
from agent.perception import (
    BeamMotion,
    InvalidPerceptionInputError,
    InvalidPerceptionParamsError,
    Perception,
    PerceptionParams,
    perception_params_from_mapping,
)
from agent.scan import ScanInput, measurement_points

B = 360
ANGLES = -math.pi + (2 * math.pi / B) * np.arange(B)
RMIN, RMAX = 0.16, 8.0
DT = 0.2
ROOM = [(-4.0, -4.0, 4.0, -4.0), (4.0, -4.0, 4.0, 4.0), (4.0, 4.0, -4.0, 4.0),
        (-4.0, 4.0, -4.0, -4.0)]


def robot_pose(t: float) -> np.ndarray:
    """The observer drives a gentle arc at 0.2 m/s while turning at 0.3 rad/s."""
    return np.array([-2.0 + 0.2 * t, -0.5 + 0.05 * t, 0.4 + 0.3 * t])


def scan_at(t: float, bodies: list[tuple[np.ndarray, np.ndarray, float]], noise: float,
            rng: np.random.Generator, walls: list[tuple] | None = None) -> tuple:
    pose = robot_pose(t)
    discs = [(*(p0 + v * t), r) for p0, v, r in bodies]
    ranges = ray_cast(pose[:2], float(pose[2]), ANGLES, discs, ROOM if walls is None else walls,
                      RMAX)
    finite = np.isfinite(ranges)
    ranges[finite] += rng.normal(0.0, noise, int(finite.sum()))
    return ranges, pose


def beams_on(t: float, body: tuple[np.ndarray, np.ndarray, float],
             ranges: np.ndarray) -> np.ndarray:
    """Beams whose return is the surface of this body (ground truth)."""
    pose = robot_pose(t)
    p0, v, r = body
    alone = ray_cast(pose[:2], float(pose[2]), ANGLES, [(*(p0 + v * t), r)], [], RMAX)
    with np.errstate(invalid="ignore"):
        return np.isfinite(alone) & (np.abs(alone - ranges) < 0.05)


def to_world(vel_scan: np.ndarray, yaw: float) -> np.ndarray:
    c, s = math.cos(yaw), math.sin(yaw)
    return vel_scan @ np.array([[c, s], [-s, c]])


BODIES = [
    (np.array([0.5, -2.5]), np.array([0.0, 0.7]), 0.25),     # person walking north
    (np.array([2.5, 1.0]), np.array([-0.3, 0.05]), 0.105),   # robot driving west
    (np.array([-1.0, 2.0]), np.array([0.0, 0.0]), 0.3),      # pillar
]


@pytest.mark.parametrize("noise, tol", [(0.0, 0.08), (0.01, 0.15)])
def test_moving_discs_velocities_from_moving_robot(noise: float, tol: float) -> None:
    """After 8 scans every moving disc's beams carry its velocity over ground within tol
    (m/s, stated per noise level), the pillar is static, and ids are stable."""
    rng = np.random.default_rng(3)
    perception = Perception(PerceptionParams())
    errors: dict[int, list[float]] = {0: [], 1: []}
    ids: dict[int, set[int]] = {0: set(), 1: set(), 2: set()}
    for k in range(20):
        t = k * DT
        ranges, pose = scan_at(t, BODIES, noise, rng)
        out = perception.update(ranges, ANGLES, pose, t, RMIN, RMAX)
        for j, body in enumerate(BODIES):
            on = beams_on(t, body, ranges)
            assert on.sum() >= 2
            if k < 8:
                continue
            ids[j].update(out.track_id[on].tolist())
            if j == 2:
                assert not out.moving[on].any() and not out.unconfirmed[on].any()
                continue
            assert out.moving[on].all()
            v_world = to_world(out.velocities[on], float(pose[2]))
            errors[j].append(float(np.max(np.hypot(*(v_world - body[1]).T))))
            assert np.all(out.speed_std[on] > 0.0)
    for j in (0, 1):
        assert max(errors[j]) < tol, (j, max(errors[j]))
    assert all(len(s) == 1 and -1 not in s for s in ids.values())


def test_static_room_from_moving_robot_stays_static() -> None:
    """Walls, a corner and a pillar seen from a driving, turning robot: no beam is ever on a
    moving track, and after the first confirmation window nothing is unconfirmed."""
    rng = np.random.default_rng(4)
    walls = [*ROOM, (1.0, 1.0, 3.0, 1.0), (1.0, 1.0, 1.0, 2.5)]
    bodies = [(np.array([-1.0, 2.0]), np.zeros(2), 0.3)]
    perception = Perception(PerceptionParams())
    for k in range(60):
        t = k * DT
        ranges, pose = scan_at(t, bodies, 0.01, rng, walls=walls)
        out = perception.update(ranges, ANGLES, pose, t, RMIN, RMAX)
        assert not out.moving.any(), k
        if k >= 4:
            on_pillar = beams_on(t, bodies[0], ranges)
            assert not out.unconfirmed[~on_pillar].any(), k


def test_body_passing_behind_another_has_no_velocity_spike() -> None:
    """A person crosses behind a standing robot: while hidden and when it reappears the
    output velocity of its beams stays near the truth (same track or a fresh one)."""
    rng = np.random.default_rng(5)
    front = (np.array([-0.8, -0.5]), np.zeros(2), 0.105)
    walker = (np.array([0.8, -2.2]), np.array([0.0, 0.6]), 0.25)
    perception = Perception(PerceptionParams())
    seen_ids: set[int] = set()
    worst = 0.0
    hidden_scans = 0
    for k in range(40):
        t = k * DT
        ranges, pose = scan_at(t, [front, walker], 0.01, rng)
        out = perception.update(ranges, ANGLES, pose, t, RMIN, RMAX)
        on = beams_on(t, walker, ranges)
        if on.sum() < 2:
            hidden_scans += 1
            continue
        seen_ids.update(out.track_id[on].tolist())
        moving = on & out.moving
        if moving.any():
            err = np.hypot(*(to_world(out.velocities[moving], float(pose[2])) - walker[1]).T)
            worst = max(worst, float(err.max()))
        on_front = beams_on(t, front, ranges)
        assert not out.moving[on_front].any()
    assert hidden_scans >= 1  # the scene does occlude
    assert worst < 0.3
    assert len(seen_ids - {-1}) <= 2


@settings(max_examples=50, deadline=None)
@given(st.floats(0.0, 0.3), st.integers(0, 2**32 - 1))
def test_invalid_and_no_return_beams_never_carry_tracks(dropout: float, seed: int) -> None:
    rng = np.random.default_rng(seed)
    perception = Perception(PerceptionParams())
    for k in range(6):
        t = k * DT
        ranges, pose = scan_at(t, BODIES, 0.005, rng, walls=[])
        drop = rng.random(B) < dropout
        ranges[drop] = np.nan
        ranges[rng.random(B) < 0.05] = -np.inf
        out = perception.update(ranges, ANGLES, pose, t, RMIN, RMAX)
        special = ~np.isfinite(ranges) | (ranges > RMAX) | (ranges < RMIN)
        assert np.all(out.track_id[special] == -1)
        assert not out.moving[special].any() and not out.unconfirmed[special].any()
        assert np.all(out.velocities[special] == 0.0)


def test_tentative_tracks_are_unconfirmed_then_confirmed() -> None:
    rng = np.random.default_rng(6)
    perception = Perception(PerceptionParams(confirm_hits=3))
    body = BODIES[0]
    for k in range(4):
        t = k * DT
        ranges, pose = scan_at(t, [body], 0.0, rng, walls=[])
        out = perception.update(ranges, ANGLES, pose, t, RMIN, RMAX)
        on = beams_on(t, body, ranges)
        if k < 2:
            assert out.unconfirmed[on].all() and not out.moving[on].any()
        else:
            assert out.moving[on].all() and not out.unconfirmed[on].any()


def test_time_going_back_restarts_tracking() -> None:
    rng = np.random.default_rng(7)
    perception = Perception(PerceptionParams())
    for k in range(5):
        ranges, pose = scan_at(k * DT, BODIES, 0.0, rng)
        perception.update(ranges, ANGLES, pose, k * DT, RMIN, RMAX)
    assert perception.tracks.confirmed.any()
    ranges, pose = scan_at(0.0, BODIES, 0.0, rng)
    out = perception.update(ranges, ANGLES, pose, 0.0, RMIN, RMAX)
    assert not perception.tracks.confirmed.any()
    assert not out.moving.any()
    perception.reset()
    assert len(perception.tracks.ids) == 0


def test_disabled_is_all_static() -> None:
    rng = np.random.default_rng(8)
    perception = Perception(PerceptionParams(enabled=False))
    for k in range(5):
        ranges, pose = scan_at(k * DT, BODIES, 0.0, rng)
        out = perception.update(ranges, ANGLES, pose, k * DT, RMIN, RMAX)
        assert not out.moving.any() and not out.unconfirmed.any()
        assert np.all(out.track_id == -1)


def test_motion_only_tightens_the_planner() -> None:
    """Fed to the planner, tracked motion never enlarges D (every rule contains the static
    point), and it does shrink D towards an approaching body."""
    rng = np.random.default_rng(9)
    perception = Perception(PerceptionParams())
    nav = NavigatorParams()
    dirs = np.linspace(-math.pi, math.pi, 181)
    ranges = pose = None
    out: BeamMotion | None = None
    for k in range(10):
        ranges, pose = scan_at(k * DT, BODIES, 0.0, rng)
        out = perception.update(ranges, ANGLES, pose, k * DT, RMIN, RMAX)
    assert out is not None and out.moving.any()
    static = measurement_points(ScanInput(ranges, -math.pi, 2 * math.pi / B), nav)
    tracked = measurement_points(ScanInput(ranges, -math.pi, 2 * math.pi / B,
                                           velocities=out.velocities, moving=out.moving,
                                           unconfirmed=out.unconfirmed), nav)
    for mode in ("exact", "speed_only", "direction_only", "worst_case"):
        d_static = compute_D(static, dirs, nav.r_inflated, nav.horizon, mode,
                             nav.v_max_obstacle, RMAX)
        d_tracked = compute_D(tracked, dirs, nav.r_inflated, nav.horizon, mode,
                              nav.v_max_obstacle, RMAX)
        assert np.all(d_tracked <= d_static + 1e-12)
        assert np.any(d_tracked < d_static - 1e-3)


def test_bad_inputs_and_params_are_rejected() -> None:
    perception = Perception(PerceptionParams())
    ok = np.full(B, 2.0)
    with pytest.raises(InvalidPerceptionInputError):
        perception.update(ok[:10], ANGLES, np.zeros(3), 0.0, RMIN, RMAX)
    with pytest.raises(InvalidPerceptionInputError):
        perception.update(ok, ANGLES, np.array([0.0, np.nan, 0.0]), 0.0, RMIN, RMAX)
    with pytest.raises(InvalidPerceptionInputError):
        perception.update(ok, ANGLES, np.zeros(3), math.inf, RMIN, RMAX)
    with pytest.raises(InvalidPerceptionInputError):
        perception.update(ok, ANGLES, np.zeros(3), 0.0, 3.0, 2.0)
    with pytest.raises(InvalidPerceptionParamsError, match="unknown key 'gate'"):
        perception_params_from_mapping({"gate": 3.0})
    with pytest.raises(InvalidPerceptionParamsError, match="body_radius_prior"):
        perception_params_from_mapping({"body_radius_prior": 0.5})
    with pytest.raises(InvalidPerceptionParamsError, match="confirm_hits"):
        perception_params_from_mapping({"confirm_hits": 0})


def test_deterministic() -> None:
    def run() -> list[np.ndarray]:
        rng = np.random.default_rng(10)
        perception = Perception(PerceptionParams())
        outs = []
        for k in range(8):
            ranges, pose = scan_at(k * DT, BODIES, 0.01, rng)
            outs.append(perception.update(ranges, ANGLES, pose, k * DT, RMIN, RMAX).velocities)
        return outs

    for a, b in zip(run(), run(), strict=True):
        np.testing.assert_array_equal(a, b)
