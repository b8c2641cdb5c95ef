"""World stepping: command timeout, limits, reproducibility, scan phases, bodies joining."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim_world.errors import DuplicateBodyError, UnknownBodyError, WorldConfigError
from sim_world.geometry import make_static_map
from sim_world.lidar.spec import LidarSpec
from sim_world.people.walkers import WaypointWalker
from sim_world.world import BodySpec, World

HZ = 64.0  # binary-exact dt, so step counts are exact
SMAP = make_static_map((-4, -4, 4, 4), True, [(0.0, 2.5, 0.3)], [])
LIDAR = LidarSpec(beams=72, range_min=0.12, range_max=8.0, noise_std=0.01, dropout=0.02)


def robot(rid: str, x: float, y: float, yaw: float = 0.0, goal=None) -> BodySpec:
    return BodySpec(rid, "robot", 0.105, (x, y, yaw), v_max=0.22, w_max=2.84, goal=goal)


def make_world(bodies, seed: int = 1, timeout: float = 0.25, scan_hz: float = 5.0) -> World:
    return World(SMAP, bodies, LIDAR, HZ, scan_hz, timeout, np.random.default_rng(seed), "t", seed)


def pos(world: World, rid: str) -> np.ndarray:
    snap = world.snapshot()
    return snap.poses[snap.ids.index(rid)]


def test_command_timeout_stops_the_robot():
    w = make_world([robot("r1", -2.0, 0.0)])
    w.set_command("r1", 0.2, 0.0)
    for _ in range(200):
        w.step()
    # the command (set at t=0) drives every step that starts within 0.25 s: 17 of 1/64 s
    moving_steps = int(0.25 * HZ) + 1
    assert pos(w, "r1")[0] == pytest.approx(-2.0 + 0.2 * moving_steps / HZ, abs=1e-12)
    snap = w.snapshot()
    assert snap.speeds[0] == 0.0 and np.all(snap.velocities[0] == 0.0)
    # a fresh command moves it again
    w.set_command("r1", 0.2, 0.0)
    w.step()
    assert pos(w, "r1")[0] > -2.0 + 0.2 * moving_steps / HZ


def test_commands_are_clipped_to_limits():
    w = make_world([robot("r1", 0.0, 0.0)])
    w.set_command("r1", 5.0, -50.0)
    w.step()
    snap = w.snapshot()
    assert snap.speeds[0] == pytest.approx(0.22)
    assert snap.omegas[0] == pytest.approx(-2.84)
    assert snap.poses[0, 2] == pytest.approx(-2.84 / HZ)
    # chord of the arc driven at the limits
    assert math.hypot(*snap.poses[0, :2]) == pytest.approx(
        2 * 0.22 / 2.84 * math.sin(2.84 / HZ / 2)
    )


def test_non_finite_command_rejected_and_unknown_id_raises():
    w = make_world([robot("r1", 0.0, 0.0)])
    w.set_command("r1", 0.1, 0.0)
    w.set_command("r1", math.nan, 0.0)
    w.set_command("r1", 0.1, math.inf)
    assert w.rejected_commands == 2
    w.step()
    assert w.snapshot().speeds[0] == pytest.approx(0.1)  # the last good command stands
    with pytest.raises(UnknownBodyError):
        w.set_command("nobody", 0.1, 0.0)


def drive(seed: int) -> tuple[np.ndarray, list[np.ndarray]]:
    walker = WaypointWalker(np.array([[-3.0, -3.0], [3.0, -3.0]]), 0.5, loop=True)
    bodies = [
        robot("r1", -2.0, 0.0),
        robot("r2", 2.0, 0.0, math.pi),
        BodySpec("h1", "human", 0.25, (-3.0, -3.0, 0.0), 1.0, 3.0, walker=walker),
    ]
    w = make_world(bodies, seed=seed)
    scans = []
    cmd_rng = np.random.default_rng(99)
    for _ in range(300):
        w.set_command("r1", *cmd_rng.uniform(-0.3, 0.3, 2))
        w.set_command("r2", *cmd_rng.uniform(-0.3, 0.3, 2))
        w.step()
        due = w.due_scans()
        if due:
            scans.append(w.scans(due))
    return w.snapshot().poses, scans


def test_seeded_runs_reproduce_exactly():
    poses_a, scans_a = drive(7)
    poses_b, scans_b = drive(7)
    assert np.array_equal(poses_a, poses_b)
    assert len(scans_a) == len(scans_b) > 0
    assert all(np.array_equal(a, b, equal_nan=True) for a, b in zip(scans_a, scans_b, strict=True))
    _, scans_c = drive(8)
    assert not all(
        a.shape == c.shape and np.array_equal(a, c, equal_nan=True)
        for a, c in zip(scans_a, scans_c, strict=False)
    )


def test_due_scans_unsynchronised_at_the_scan_rate():
    bodies = [robot(f"r{i}", -3.0 + 0.5 * i, 0.0) for i in range(6)]
    w = make_world(bodies, scan_hz=5.0)
    steps: dict[str, list[int]] = {b.id: [] for b in bodies}
    for b in w.due_scans():  # t = 0 may already be a scan instant
        steps[b].append(0)
    for _ in range(int(10 * HZ)):
        w.step()
        for rid in w.due_scans():
            steps[rid].append(w.step_index)
    for rid, s in steps.items():
        assert len(s) in (50, 51), rid  # 10 s at 5 Hz, counting both ends
        gaps = np.diff(s) / HZ
        assert np.all(np.abs(gaps - 0.2) <= 1.0 / HZ + 1e-12), rid
    firsts = {s[0] for s in steps.values()}
    assert len(firsts) >= 4  # phases drawn per robot: not all scanning together


def test_scans_see_the_other_robot_not_themselves():
    w = make_world([robot("r1", -1.0, 0.0), robot("r2", 1.0, 0.0)])
    clean = World(
        SMAP,
        [robot("r1", -1.0, 0.0), robot("r2", 1.0, 0.0)],
        LidarSpec(beams=72, range_min=0.12, range_max=8.0),
        HZ,
        5.0,
        0.25,
        np.random.default_rng(0),
    )
    s = clean.scans(["r1", "r2"])
    front = LidarSpec(72, 0.12, 8.0).beams // 2  # beam at angle 0
    assert s[0, front] == pytest.approx(2.0 - 0.105, abs=1e-6)  # r1 sees r2's surface
    assert s[1, 0] == pytest.approx(2.0 - 0.105, abs=1e-6)  # r2 looks back along -x
    assert np.all(s > 0.12)  # nobody reads its own body
    assert w.scans(["r2"]).shape == (1, 72)


def test_scripted_human_walks_its_waypoints():
    walker = WaypointWalker(np.array([[-3.0, 1.0], [3.0, 1.0]]), 0.5, loop=False)
    h = BodySpec("h1", "human", 0.25, (-3.0, 1.0, 0.0), 1.0, 3.0, walker=walker)
    w = make_world([h])
    for _ in range(int(4 * HZ)):
        w.step()
    assert pos(w, "h1")[:2] == pytest.approx([-3.0 + 0.5 * 4, 1.0], abs=1e-9)
    assert w.snapshot().velocities[0] == pytest.approx([0.5, 0.0])
    w.set_command("h1", 1.0, 0.0)  # a scripted human ignores commands
    assert w.rejected_commands == 1


def test_teleop_human_is_a_clipped_unicycle():
    h = BodySpec("h1", "human", 0.25, (0.0, 0.0, math.pi / 2), 0.8, 3.0)
    w = make_world([h])
    w.set_command("h1", 2.0, 0.0)
    for _ in range(8):
        w.step()
    assert pos(w, "h1")[:2] == pytest.approx([0.0, 0.8 * 8 / HZ], abs=1e-12)


def test_add_and_remove_bodies():
    w = make_world([robot("r1", 0.0, 0.0)])
    with pytest.raises(DuplicateBodyError):
        w.add_body(robot("r1", 1.0, 1.0))
    with pytest.raises(WorldConfigError):
        w.add_body(robot("r2", 0.15, 0.0))  # overlaps r1
    with pytest.raises(WorldConfigError):
        w.add_body(robot("r2", 0.0, 2.3))  # overlaps the static circle
    with pytest.raises(WorldConfigError):
        w.add_body(robot("r2", 3.95, 0.0))  # sticks through the wall
    w.add_body(BodySpec("h1", "human", 0.25, (1.0, 0.0, math.pi), 0.8, 3.0))
    assert w.snapshot().ids == ("r1", "h1")
    w.remove_body("h1")
    assert w.snapshot().ids == ("r1",)
    with pytest.raises(UnknownBodyError):
        w.remove_body("h1")
    with pytest.raises(UnknownBodyError):
        w.set_command("h1", 0.1, 0.0)


def test_late_robot_joins_metrics_and_scans():
    w = make_world([robot("r1", 0.0, 0.0, goal=(0.0, 1.0))])
    w.add_body(robot("r2", -1.0, 0.0, goal=(-1.0, -0.5)))
    assert w.metrics.robot_ids == ["r1", "r2"]
    due_steps = []
    for _ in range(int(HZ)):  # one second at 5 Hz: the joiner scans 5 times
        w.step()
        if "r2" in w.due_scans():
            due_steps.append(w.step_index)
    assert len(due_steps) == 5
    # r1 sees r2 behind it (beam at angle pi is the first beam, angle_min = -pi)
    assert w.scans(["r1"])[0, 0] == pytest.approx(1.0 - 0.105, abs=0.05)
    w.remove_body("r2")
    assert w.scans(["r1"])[0, 0] > 3.0  # now the wall at x = -4
    assert w.metrics.robot_ids == ["r1", "r2"]  # the row stays for metrics.json
    assert not w.all_arrived()


def test_arrival_and_all_arrived():
    w = make_world([robot("r1", 0.0, 0.0, math.pi / 2, goal=(0.0, 0.5))], timeout=10.0)
    w.set_command("r1", 0.2, 0.0)
    while not w.all_arrived() and w.t < 10:
        w.step()
    d = w.metrics.to_dict({}, {})
    # first step whose centre is within 5 cm of the goal: 0.45 m at 0.2 m/s
    assert d["robots"]["r1"]["time_to_goal_s"] == pytest.approx(0.45 / 0.2, abs=1.0 / HZ)
    assert d["success"] is True


def test_collision_with_static_obstacle_reported_by_step():
    w = make_world([robot("r1", 0.0, 1.9, math.pi / 2)], timeout=10.0)
    w.set_command("r1", 0.22, 0.0)
    events = []
    for _ in range(int(3 * HZ)):
        events += w.step()
    assert [(e.a, e.b) for e in events] == [("r1", "static")]
    # contact when the centre is 0.3 + 0.105 from the circle centre at y = 2.5
    assert events[0].t == pytest.approx((2.5 - 0.405 - 1.9) / 0.22, abs=1.0 / HZ)


def test_free_spawn_is_free_and_near_the_edge():
    w = make_world([robot(f"r{i}", -1.5 + i, 0.0) for i in range(4)])
    rng = np.random.default_rng(3)
    for k in range(5):
        x, y, yaw = w.free_spawn(0.25, rng)
        edge = min(x + 4, 4 - x, y + 4, 4 - y)
        assert 0.25 < edge <= 1.0
        w.add_body(BodySpec(f"h{k}", "human", 0.25, (x, y, yaw), 0.8, 3.0))
        # facing the centre
        assert math.cos(yaw - math.atan2(-y, -x)) == pytest.approx(1.0)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"physics_hz": 0.0},
        {"physics_hz": 10.0, "scan_rate_hz": 20.0},
        {"scan_rate_hz": -1.0},
        {"command_timeout_s": math.nan},
    ],
)
def test_bad_rates_rejected(kwargs):
    args = {"physics_hz": HZ, "scan_rate_hz": 5.0, "command_timeout_s": 0.25} | kwargs
    with pytest.raises(WorldConfigError):
        World(SMAP, [], LIDAR, rng=np.random.default_rng(0), **args)


def test_overlapping_or_outside_starts_rejected():
    with pytest.raises(WorldConfigError):
        make_world([robot("r1", 0.0, 0.0), robot("r2", 0.1, 0.0)])
    with pytest.raises(WorldConfigError):
        make_world([robot("r1", 5.0, 0.0)])
    with pytest.raises(DuplicateBodyError):
        make_world([robot("r1", 0.0, 0.0), robot("r1", 1.0, 0.0)])


@pytest.mark.parametrize(
    "kwargs",
    [
        {"radius": 0.0},
        {"kind": "dog"},
        {"v_max": -1.0},
        {"start": (0.0, math.nan, 0.0)},
        {"goal": (math.inf, 0.0)},
        {"id": ""},
        {"walker": WaypointWalker(np.zeros((1, 2)), 1.0, True)},  # robots have no walker
    ],
)
def test_bad_body_spec_rejected(kwargs):
    base = {
        "id": "r1",
        "kind": "robot",
        "radius": 0.1,
        "start": (0.0, 0.0, 0.0),
        "v_max": 0.2,
        "w_max": 2.0,
    }
    with pytest.raises(WorldConfigError):
        BodySpec(**(base | kwargs))
