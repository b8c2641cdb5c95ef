"""The rotating LiDAR (sim_world/lidar/sweep.py) against brute force, beam by beam in time.

Oracle: beam b of a scan stamped t is measured at ``t - (B - 1 - b) * time_increment`` (a
LiDAR spinning counter-clockwise, with its beam list) or at ``t - b * |time_increment|``
(clockwise, against it: ``time_increment < 0``); the test works out every body's pose at
that instant on its own (analytic motion, or its own
interpolation of recorded world states) and casts that one beam alone with
``cast_scans_dense``. With nothing moving the rotating scan must equal the instant one bit for
bit, and ``rotating = false`` must be today's instant ``cast_scans``.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from schemas.scenario import circle_swap_scenario
from sim_world.build import lidar_spec, world_from_scenario
from sim_world.errors import SimError, WorldConfigError
from sim_world.geometry import StaticMap, make_static_map
from sim_world.lidar.cast import cast_scans, cast_scans_dense
from sim_world.lidar.spec import LidarSpec, ScanGeometry
from sim_world.lidar.sweep import PoseHistory, sweep_scans
from sim_world.world import BodySpec, World
from tests.sim_world.test_sim_perf_lidar import _world as degenerate_world

DT = 0.01  # s per physics step in the pure-function tests
ONE = LidarSpec(beams=1, range_min=0.0, range_max=50.0)  # a single beam, at ONE.angle_min


def _same(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b, equal_nan=True)


def _twin_rng(rng: np.random.Generator) -> np.random.Generator:
    twin = np.random.Generator(np.random.PCG64())
    twin.bit_generator.state = rng.bit_generator.state
    return twin


def _one_beam(pose: np.ndarray, angle: float, discs: np.ndarray, own: int, smap: StaticMap,
              range_max: float) -> float:
    """The true range of one beam (angle rad in the sensor frame) from pose, brute force."""
    spec = LidarSpec(beams=1, range_min=0.0, range_max=range_max)
    yaw = pose[2] + angle - spec.angle_min
    out = cast_scans_dense(np.array([[pose[0], pose[1], yaw]]), spec, discs, np.array([own]),
                           smap, None)
    return float(out[0, 0])


def _beam_time(stamp: float, b: int, spec: LidarSpec) -> float:
    """When beam b of a scan stamped ``stamp`` was measured, from the spin and the sweep
    time alone: the beams are listed counter-clockwise and measured in the spin's order."""
    step = spec.sweep_time / spec.beams
    return stamp - (b if spec.spin == "cw" else spec.beams - 1 - b) * step


def _close(got: float, ref: float) -> bool:
    if math.isinf(ref) or math.isinf(got):
        return got == ref
    return abs(got - ref) <= 1e-5 * max(1.0, ref)  # float32 output


# -- (b) rotating = false is today's instant cast -----------------------------------------


def _crowd_world(sweep: float, rng: np.random.Generator, noise: float = 0.02) -> World:
    smap = make_static_map((-4, -4, 4, 4), True, [(2.0, 1.0, 0.3)], [(-3, 2, -1, 3)])
    bodies = [BodySpec("r0", "robot", 0.1, (0.0, 0.0, 0.3), 0.22, 2.84),
              BodySpec("r1", "robot", 0.1, (1.0, -1.0, 1.0), 0.22, 2.84),
              BodySpec("r2", "robot", 0.1, (-1.5, -2.0, -2.0), 0.22, 2.84),
              BodySpec("h", "human", 0.2, (-1.0, 1.0, 0.0), 1.5, 12.0)]
    lidar = LidarSpec(360, 0.16, 8.0, noise_std=noise, dropout=0.05 if noise else 0.0,
                      sweep_time=sweep)
    return World(smap, bodies, lidar, 100.0, 5.0, 10.0, rng)


def _drive(world: World, steps: int) -> None:
    for rid, v, w in (("r0", 0.22, 2.84), ("r1", 0.1, -1.0), ("r2", 0.2, 0.4), ("h", 1.2, 0.8)):
        world.set_command(rid, v, w)
    for _ in range(steps):
        world.step()


def test_instant_world_scans_are_cast_scans_bit_for_bit():
    rng = np.random.default_rng(7)
    world = _crowd_world(0.0, rng)
    _drive(world, 33)
    snap = world.snapshot()
    ids = ["r2", "r0", "r1"]
    rows = np.array([snap.ids.index(r) for r in ids])
    discs = np.column_stack([snap.poses[:, :2], snap.radii])
    expected = cast_scans(snap.poses[rows], world.lidar, discs, rows, world.smap, _twin_rng(rng))
    assert _same(world.scans(ids), expected)


def test_rotating_false_in_a_scenario_is_the_instant_lidar():
    base = circle_swap_scenario(6, seed=3)
    instant = base.model_copy(update={"sensor": base.sensor.model_copy(
        update={"rotating": False, "noise_std": 0.01, "dropout": 0.02})})
    assert base.sensor.rotating  # the default
    spec = lidar_spec(instant)
    assert spec.sweep_time == 0.0 and spec.time_increment == 0.0
    rotating = lidar_spec(base)
    assert rotating.sweep_time == pytest.approx(1.0 / base.sensor.rate_hz)
    assert rotating.time_increment == pytest.approx(1.0 / (base.sensor.rate_hz * 360))
    assert base.sensor.spin == "ccw" and rotating.spin == "ccw"  # the default, as before
    clockwise = lidar_spec(base.model_copy(update={"sensor": base.sensor.model_copy(
        update={"spin": "cw"})}))
    assert clockwise.time_increment == -1.0 / (base.sensor.rate_hz * 360)
    assert clockwise.sweep_time == rotating.sweep_time
    rng = np.random.default_rng(11)
    world = world_from_scenario(instant, rng)
    for rid in world.ids:
        world.set_command(rid, 0.15, 0.7)
    for _ in range(40):
        world.step()
    snap = world.snapshot()
    rows = np.arange(len(snap.ids))
    discs = np.column_stack([snap.poses[:, :2], snap.radii])
    expected = cast_scans(snap.poses, spec, discs, rows, world.smap, _twin_rng(rng))
    assert _same(world.scans(list(snap.ids)), expected)


# -- (c) nothing moves: rotating equals instant, bit for bit -------------------------------


def _still_history(poses: np.ndarray, steps: int) -> PoseHistory:
    history = PoseHistory(23)
    for pose in poses:
        history.add_body(pose)
    for k in range(steps + 1):
        history.record(k, poses)
    return history


@settings(max_examples=150, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), noisy=st.booleans())
def test_static_world_rotating_equals_instant(seed: int, noisy: bool):
    rng = np.random.default_rng(seed)
    poses, spec, discs, _, smap = degenerate_world(rng)  # sensors on walls, grazing, ...
    if noisy:
        spec = replace(spec, noise_std=0.01, dropout=0.1)
    n_scan = poses.shape[0]
    states = np.column_stack([discs[:, :2], np.zeros(discs.shape[0])])
    states[:n_scan, 2] = poses[:, 2]
    rows = np.arange(n_scan)
    draws = np.random.default_rng(seed + 1)
    instant = cast_scans(poses, spec, discs, rows, smap, _twin_rng(draws))
    swept = sweep_scans(_still_history(states, 25), 25, DT, rows, discs[:, 2],
                        replace(spec, sweep_time=0.2), smap, draws)
    assert _same(swept, instant)


def test_static_world_object_rotating_equals_instant():
    a, b = _crowd_world(0.0, np.random.default_rng(5)), _crowd_world(0.2, np.random.default_rng(5))
    for w in (a, b):
        for _ in range(30):
            w.step()  # no commands: nobody moves
    assert _same(a.scans(["r0", "r1", "r2"]), b.scans(["r0", "r1", "r2"]))


# -- (d) moving bodies are seen where they were at each beam's time ------------------------


def _linear_world(rng: np.random.Generator):
    """Bodies moving at constant velocity and turn rate, a random map; (x0 (K, 3), vel (K, 3),
    radii (K,), smap). Bodies may overlap one another: the cast does not care."""
    k = int(rng.integers(2, 7))
    x0 = np.column_stack([rng.uniform(-2.5, 2.5, (k, 2)), rng.uniform(-math.pi, math.pi, k)])
    vel = np.column_stack([rng.uniform(-1.5, 1.5, (k, 2)), rng.uniform(-3.0, 3.0, k)])
    radii = rng.uniform(0.05, 0.4, k)
    circles = np.column_stack([rng.uniform(-3, 3, (2, 2)), rng.uniform(0.05, 0.4, 2)])
    segs = rng.uniform(-3, 3, (int(rng.integers(0, 4)), 4))
    smap = make_static_map((-3.5, -3.5, 3.5, 3.5), bool(rng.integers(0, 2)),
                           circles.tolist(), segs.tolist())
    return x0, vel, radii, smap


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), spin=st.sampled_from(["ccw", "cw"]))
def test_every_beam_sees_everything_where_it_was_at_the_beam_time(seed: int, spin: str):
    rng = np.random.default_rng(seed)
    x0, vel, radii, smap = _linear_world(rng)
    beams = int(rng.choice([8, 36, 45, 90]))
    fov = float(rng.choice([2 * math.pi, 3.0]))
    spec = LidarSpec(beams=beams, range_min=0.0, range_max=4.0, fov=fov, sweep_time=0.2,
                     spin=spin)
    steps = int(rng.integers(3, 30))  # sometimes the sweep starts before the history
    history = PoseHistory(23)
    for pose in x0:
        history.add_body(pose)
    for k in range(steps + 1):
        history.record(k, x0 + vel * (k * DT))
    n_scan = int(rng.integers(1, x0.shape[0] + 1))
    got = sweep_scans(history, steps, DT, np.arange(n_scan), radii, spec, smap, None)
    oldest = max(steps - 22, 0) * DT  # beams before the history see its oldest state
    for r in range(n_scan):
        for b, angle in enumerate(spec.angles()):
            t = max(_beam_time(steps * DT, b, spec), oldest)
            poses = x0 + vel * t
            discs = np.column_stack([poses[:, :2], radii])
            ref = _one_beam(poses[r], float(angle), discs, r, smap, spec.range_max)
            assert _close(float(got[r, b]), ref), (r, b, float(got[r, b]), ref)


@pytest.mark.parametrize("spin", ["ccw", "cw"])
def test_a_crossing_person_and_a_turning_robot_seen_beam_by_beam(spin: str):
    """A robot spins at w_max while a person walks across in front at 1.2 m/s: each beam sees
    the person where they were at its own instant (oracle: analytic motion, one beam at a
    time), which the scan cast at the stamp gets wrong by up to 0.24 m; for either spin."""
    smap = make_static_map((-5, -5, 5, 5), True, [], [])
    bodies = [BodySpec("r", "robot", 0.105, (0.0, 0.0, 0.5), 0.22, 2.84),
              BodySpec("p", "human", 0.2, (1.5, -1.0, math.pi / 2), 1.5, 12.0)]
    spec = LidarSpec(360, 0.16, 8.0, sweep_time=0.2, spin=spin)
    world = World(smap, bodies, spec, 100.0, 5.0, 10.0, np.random.default_rng(0))
    world.set_command("r", 0.0, 2.84)
    world.set_command("p", 1.2, 0.0)
    for _ in range(60):
        world.step()
    got = world.scans(["r"])[0]
    stamp = world.t
    instant = cast_scans(world.snapshot().poses[:1], replace(spec, sweep_time=0.0),
                         np.column_stack([world.snapshot().poses[:, :2], [0.105, 0.2]]),
                         np.array([0]), smap, None)[0]
    wrong = 0
    for b, angle in enumerate(spec.angles()):
        t = _beam_time(stamp, b, spec)
        robot = np.array([0.0, 0.0, 0.5 + 2.84 * t])
        person = np.array([1.5, -1.0 + 1.2 * t])
        discs = np.array([[0.0, 0.0, 0.105], [person[0], person[1], 0.2]])
        ref = _one_beam(robot, float(angle), discs, 0, smap, spec.range_max)
        assert _close(float(got[b]), ref), (b, float(got[b]), ref)
        wrong += not _close(float(instant[b]), ref)
    assert wrong >= 5  # the instant scan (everything at the stamp) is not this one


# -- bodies that come and go; the history ------------------------------------------------


def test_a_body_that_joins_is_seen_at_its_start_and_a_removed_one_never():
    smap = make_static_map((-5, -5, 5, 5), False, [], [])
    robot = BodySpec("r", "robot", 0.105, (0.0, 0.0, 0.0), 0.22, 2.84)
    spec = LidarSpec(90, 0.0, 8.0, sweep_time=0.2)
    world = World(smap, [robot], spec, 100.0, 5.0, 10.0, np.random.default_rng(0))
    world.set_command("r", 0.0, 2.0)
    for _ in range(30):
        world.step()
    world.add_body(BodySpec("late", "human", 0.3, (2.0, 0.0, 0.0), 1.5, 12.0))
    got = world.scans(["r"])[0]
    for b, angle in enumerate(spec.angles()):
        t = world.t - (spec.beams - 1 - b) * spec.time_increment
        discs = np.array([[0.0, 0.0, 0.105], [2.0, 0.0, 0.3]])
        ref = _one_beam(np.array([0.0, 0.0, 2.0 * t]), float(angle), discs, 0, smap, 8.0)
        assert _close(float(got[b]), ref), b
    assert np.count_nonzero(np.isfinite(got)) >= 3
    world.remove_body("late")
    assert np.all(np.isposinf(world.scans(["r"])[0]))


def test_history_window_is_continuous_across_pi_and_bounded():
    history = PoseHistory(4)
    history.add_body(np.array([0.0, 0.0, math.pi - 0.1]))
    for k, yaw in enumerate([math.pi - 0.1, math.pi - 0.05, -math.pi + 0.0, -math.pi + 0.05,
                             -math.pi + 0.1]):
        history.record(k, np.array([[float(k), 0.0, yaw]]))
    first, states = history.window(-10)
    assert first == 1 and states.shape == (4, 1, 3)  # only the last 4 steps are kept
    np.testing.assert_allclose(states[:, 0, 2], [-math.pi - 0.05, -math.pi, -math.pi + 0.05,
                                                 -math.pi + 0.1], atol=1e-12)
    np.testing.assert_allclose(states[:, 0, 0], [1.0, 2.0, 3.0, 4.0])
    history.record(9, np.array([[9.0, 0.0, 0.0]]))  # a gap: start over
    assert history.window(0)[0] == 9


def test_bad_history_and_sweep_inputs_are_refused():
    with pytest.raises(WorldConfigError):
        PoseHistory(1)
    with pytest.raises(WorldConfigError):
        LidarSpec(10, 0.0, 5.0, sweep_time=-0.1)
    with pytest.raises(WorldConfigError):
        LidarSpec(10, 0.0, 5.0, sweep_time=0.1, spin="left")  # type: ignore[arg-type]
    assert math.copysign(1.0, LidarSpec(10, 0.0, 5.0, spin="cw").time_increment) == 1.0
    history = PoseHistory(5)
    history.add_body(np.zeros(3))
    with pytest.raises(SimError):
        history.window(0)  # nothing recorded yet
    with pytest.raises(SimError):
        history.record(0, np.zeros((2, 3)))  # two poses for one body
    history.record(0, np.zeros((1, 3)))
    smap = make_static_map((-5, -5, 5, 5), False, [], [])
    spec = LidarSpec(10, 0.0, 5.0, sweep_time=0.1)
    with pytest.raises(SimError):
        sweep_scans(history, 3, DT, np.array([0]), np.array([0.1]), spec, smap, None)
    noisy = replace(spec, noise_std=0.01)
    with pytest.raises(SimError):
        sweep_scans(history, 0, DT, np.array([0]), np.array([0.1]), noisy, smap, None)
    geo = ScanGeometry.build(spec, smap)
    out = sweep_scans(history, 0, DT, np.zeros(0, np.int64), np.array([0.1]), spec, smap, None,
                      geo)
    assert out.shape == (0, 10) and out.dtype == np.float32
