"""Scenario files and models: every ready file loads, errors name the key path, generators."""

from __future__ import annotations

import copy
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from schemas.errors import ScenarioError
from schemas.generate import obstacle_clearance
from schemas.scenario import (
    Scenario,
    circle_swap_scenario,
    load_scenario,
    scenario_from_mapping,
)

SCENARIOS = Path(__file__).resolve().parents[2] / "deploy" / "scenarios"
FILES = sorted(SCENARIOS.glob("*.toml"))

BASE: dict[str, Any] = {
    "name": "t",
    "world": {"bounds": [-3.0, -3.0, 3.0, 3.0],
              "obstacles": [{"kind": "circle", "x": 0.0, "y": 0.0, "r": 0.3},
                            {"kind": "segment", "x1": -1.0, "y1": 2.0, "x2": 1.0, "y2": 2.0}]},
    "sensor": {"beams": 360},
    "robot_defaults": {"radius": 0.105},
    "sim": {"physics_hz": 100},
    "robots": [{"id": "r1", "start": [-2.0, 0.0, 0.0], "goal": [2.0, 0.0]},
               {"id": "r2", "start": [2.0, -1.0, 3.14], "goal": [-2.0, -1.0]}],
    "humans": [{"id": "h1", "waypoints": [[-2.5, 1.0], [2.5, 1.0]]}],
}


def err(data: dict[str, Any]) -> str:
    with pytest.raises(ScenarioError) as info:
        scenario_from_mapping(data, source="t.toml")
    return str(info.value)


def test_ready_scenarios_exist() -> None:
    names = {f.stem for f in FILES}
    assert {"reshuffle5", "paper4", "paper5", "paper8", "paper10", "swap8", "swap16",
            "crossing", "doorway"} <= names


@pytest.mark.parametrize("path", FILES, ids=[f.stem for f in FILES])
def test_every_file_loads(path: Path) -> None:
    s = load_scenario(path)
    assert s.name == path.stem and s.robots
    # every robot can drive the straight line to its goal within the duration at top speed
    for r in s.resolved_robots():
        assert r.v_max is not None
        straight = math.dist(r.start[:2], r.goal)
        assert s.duration_s > 3.0 * straight / r.v_max, r.id


def test_reshuffle5_is_the_paper_experiment() -> None:
    s = load_scenario(SCENARIOS / "reshuffle5.toml")
    starts = sorted(tuple(r.start[:2]) for r in s.robots)
    goals = sorted(tuple(r.goal) for r in s.robots)
    assert len(s.robots) == 5 and starts == goals  # a reshuffle among the robots' starts
    assert all(tuple(r.start[:2]) != r.goal for r in s.robots)
    (h,) = s.humans
    assert h.mode == "waypoints" and h.speed == 0.5
    xmin, ymin, xmax, ymax = s.world.bounds
    assert 3.5 <= xmax - xmin <= 4.5 and 3.5 <= ymax - ymin <= 4.5


def test_doorway_has_a_one_metre_gap() -> None:
    s = load_scenario(SCENARIOS / "doorway.toml")
    segs = s.world.segments()
    ends = sorted(abs(y) for row in segs for y in (row[1], row[3]) if abs(y) < 1.0)
    assert np.allclose(segs[:, [0, 2]], 0.0) and ends == [0.5, 0.5]


def test_base_mapping_is_valid_and_round_trips() -> None:
    s = scenario_from_mapping(BASE)
    assert s.sensor.beams == 360 and s.sensor.dropout == 0.0 and s.sim.state_hz == 20.0
    assert s.robots[0].resolved(s.robot_defaults).v_max == 0.22
    assert Scenario.model_validate(s.model_dump()) == s
    assert s.humans[0].initial_pose() == (-2.5, 1.0, 0.0)
    assert s.sensor.spin == "ccw"  # the default: beams measured in their list order
    data = copy.deepcopy(BASE)
    data["sensor"]["spin"] = "cw"
    assert scenario_from_mapping(data).sensor.spin == "cw"


UNKNOWN_KEYS = [
    ((), "bogus", "bogus"),
    (("world",), "obstcles", "[world].obstcles"),
    (("world", "obstacles", 0), "radius", "[world].obstacles[0].radius"),
    (("world", "obstacles", 1), "z", "[world].obstacles[1].z"),
    (("sensor",), "beam", "[sensor].beam"),
    (("robot_defaults",), "vmax", "[robot_defaults].vmax"),
    (("sim",), "hz", "[sim].hz"),
    (("robots", 1), "goal_tol", "robots[1].goal_tol"),
    (("humans", 0), "speeed", "humans[0].speeed"),
]


@pytest.mark.parametrize(("where", "key", "path"), UNKNOWN_KEYS, ids=[u[2] for u in UNKNOWN_KEYS])
def test_unknown_keys_name_the_key(where: tuple, key: str, path: str) -> None:
    data = copy.deepcopy(BASE)
    node: Any = data
    for part in where:
        node = node[part]
    node[key] = 1
    assert err(data).startswith(f"t.toml: {path}: unknown key")


def test_unknown_key_in_generate() -> None:
    data = {**copy.deepcopy(BASE), "robots": [],
            "generate": {"kind": "random", "n": 3, "seed": 4}}
    assert err(data).startswith("t.toml: [generate].seed: unknown key")


BAD_VALUES = [
    (("robots", 1, "start"), [1.0, 2.0], "robots[1].start: expected 3 numbers"),
    (("robots", 0, "goal"), [1.0, "a"], "robots[0].goal: expected 2 numbers"),
    (("robots", 0, "start"), [1.0, 2.0, True], "robots[0].start: expected 3 numbers"),
    (("world", "bounds"), [0, 0, 1], "[world].bounds: expected 4 numbers"),
    (("world", "bounds"), [1, 0, 0, 1], "[world]: bounds must satisfy"),
    (("sensor", "beams"), "360", "[sensor].beams:"),
    (("sensor", "beams"), 4, "[sensor].beams:"),
    (("sensor", "dropout"), 1.5, "[sensor].dropout:"),
    (("sensor", "spin"), "left", "[sensor].spin:"),
    (("world", "walls"), "yes", "[world].walls:"),
    (("world", "obstacles", 0, "r"), 0.0, "[world].obstacles[0].r:"),
    (("world", "obstacles", 0, "kind"), "square", "[world].obstacles[0]:"),
    (("humans", 0, "mode"), "running", "humans[0].mode:"),
    (("robots", 1, "id"), "r 2", "robots[1].id:"),
    (("robots", 1, "id"), "h1", "duplicate ids"),
    (("robots", 1, "start"), [-2.0, 0.1, 0.0], "robots[1].start: robot r2 overlaps r1"),
    (("robots", 1, "goal"), [0.1, 0.0], "robots[1].goal: robot r2 touches an obstacle"),
    (("robots", 1, "goal"), [0.0, 2.05], "robots[1].goal: robot r2 touches an obstacle"),
    (("robots", 0, "goal"), [2.95, 0.0], "robots[0].goal: robot r1 is outside the bounds"),
    (("humans", 0, "speed"), 2.0, "humans[0].speed:"),
    (("humans", 0, "waypoints"), [[0.0, 3.5], [1.0, 1.0]], "humans[0].waypoints[0]:"),
]


@pytest.mark.parametrize(("where", "value", "expected"), BAD_VALUES,
                         ids=[b[2].split(":")[0] + "=" + repr(b[1]) for b in BAD_VALUES])
def test_bad_values_name_the_path(where: tuple, value: object, expected: str) -> None:
    data = copy.deepcopy(BASE)
    node: Any = data
    for part in where[:-1]:
        node = node[part]
    node[where[-1]] = value
    assert err(data).startswith(f"t.toml: {expected}")


def test_missing_keys() -> None:
    data = copy.deepcopy(BASE)
    del data["world"]
    assert err(data).startswith("t.toml: [world]: missing required key")
    data = copy.deepcopy(BASE)
    del data["robots"][0]["goal"]
    assert err(data).startswith("t.toml: robots[0].goal: missing required key")


def test_file_errors_name_the_file(tmp_path: Path) -> None:
    bad = tmp_path / "swap8.toml"
    bad.write_text('name = "swap8"\n[world]\nbounds = [-4.0, -4.0, 4.0, 4.0]\nobstcles = []\n')
    with pytest.raises(ScenarioError, match=r"swap8\.toml: \[world\]\.obstcles: unknown key"):
        load_scenario(bad)
    bad.write_text("name = \n")
    with pytest.raises(ScenarioError, match=r"swap8\.toml: TOML syntax"):
        load_scenario(bad)
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path / "missing.toml")


def test_patrol_is_off_by_default_and_needs_distinct_ends() -> None:
    assert scenario_from_mapping(BASE).sim.patrol is False
    data = copy.deepcopy(BASE)
    data["sim"]["patrol"] = True
    assert scenario_from_mapping(data).sim.patrol is True
    data["sim"]["patrol"] = "yes"
    assert err(data).startswith("t.toml: [sim].patrol:")
    data["sim"]["patrol"] = True
    # r2's goal within its (default 0.05 m) tolerance of its start: it would patrol in place
    data["robots"][1]["goal"] = [2.0, -0.96]
    assert err(data).startswith("t.toml: robots[1].goal: [sim].patrol needs start and goal")
    data["robots"][1]["goal_tolerance"] = 0.03  # now the ends are apart by more
    assert scenario_from_mapping(data).robots[1].goal == (2.0, -0.96)
    data["sim"]["patrol"] = False  # without patrol, start == goal is allowed as before
    data["robots"][1]["goal"] = [2.0, -1.0]
    assert scenario_from_mapping(data).sim.patrol is False


def generated(kind: str, n: int, seed: int, **extra: object) -> Scenario:
    data = {**copy.deepcopy(BASE), "robots": [], "seed": seed,
            "generate": {"kind": kind, "n": n, **extra}}
    return scenario_from_mapping(data)


def test_generate_and_robots_are_exclusive_but_dumps_reload() -> None:
    s = generated("random", 4, 1)
    assert Scenario.model_validate(s.model_dump()) == s
    data = {**copy.deepcopy(BASE), "generate": {"kind": "random", "n": 4}}
    assert "exclusive" in err(data)


def dense_clearance(p: np.ndarray, s: Scenario) -> float:
    """Clearance from p to obstacle outlines sampled every ~0.3 mm."""
    u = np.linspace(0.0, 1.0, 20001)
    best = math.inf
    for x, y, r in s.world.circles():
        a = 2 * math.pi * u
        outline = np.column_stack([x + r * np.cos(a), y + r * np.sin(a)])
        inside = math.hypot(p[0] - x, p[1] - y) < r
        d = np.linalg.norm(outline - p, axis=1).min()
        best = min(best, -d if inside else d)
    for x1, y1, x2, y2 in s.world.segments():
        line = np.column_stack([x1 + u * (x2 - x1), y1 + u * (y2 - y1)])
        best = min(best, np.linalg.norm(line - p, axis=1).min())
    return best


@given(seed=st.integers(0, 2**32), n=st.integers(1, 12), sep=st.floats(0.3, 0.8))
@settings(max_examples=40, deadline=None)
def test_random_generation_is_deterministic_and_separated(seed: int, n: int, sep: float) -> None:
    a = generated("random", n, seed, min_separation=sep, margin=0.3)
    b = generated("random", n, seed, min_separation=sep, margin=0.3)
    assert a.robots == b.robots and [r.id for r in a.robots] == [f"r{i + 1}" for i in range(n)]
    starts = np.array([r.start for r in a.robots])
    goals = np.array([r.goal for r in a.robots])
    for pts in (starts[:, :2], goals):
        for i in range(n):
            for j in range(i):
                assert math.dist(pts[i], pts[j]) >= sep
            assert dense_clearance(pts[i], a) >= sep - 1e-3
            assert -2.7 <= pts[i][0] <= 2.7 and -2.7 <= pts[i][1] <= 2.7
    for i in range(n):
        assert math.dist(starts[i, :2], goals[i]) >= sep
        assert -math.pi <= starts[i, 2] < math.pi


def test_random_generation_depends_on_seed() -> None:
    assert generated("random", 6, 1).robots != generated("random", 6, 2).robots


def test_random_generation_reports_impossible_requests() -> None:
    data = {**copy.deepcopy(BASE), "robots": [], "humans": [],
            "generate": {"kind": "random", "n": 100, "min_separation": 1.0}}
    assert "cannot place 100 robots" in err(data)


@pytest.mark.parametrize("n", [1, 2, 5, 8, 16, 33])
def test_circle_swap_goals_are_antipodal(n: int) -> None:
    data = {**copy.deepcopy(BASE), "robots": [], "humans": [], "world": {
        "bounds": [-4.0, -3.0, 6.0, 5.0]},
        "generate": {"kind": "circle_swap", "n": n, "radius": 2.5}}
    s = scenario_from_mapping(data)
    cx, cy = 1.0, 1.0  # default centre: the middle of the bounds
    for i, r in enumerate(s.robots):
        x, y, yaw = r.start
        angle = 2 * math.pi * i / n
        assert math.isclose(x, cx + 2.5 * math.cos(angle), abs_tol=1e-12)
        assert math.isclose(y, cy + 2.5 * math.sin(angle), abs_tol=1e-12)
        assert math.isclose(r.goal[0], 2 * cx - x, abs_tol=1e-12)
        assert math.isclose(r.goal[1], 2 * cy - y, abs_tol=1e-12)
        facing = (math.cos(yaw), math.sin(yaw))
        to_centre = ((cx - x) / 2.5, (cy - y) / 2.5)
        assert math.isclose(facing[0], to_centre[0], abs_tol=1e-12)
        assert math.isclose(facing[1], to_centre[1], abs_tol=1e-12)


@pytest.mark.parametrize("n", [1, 4, 8, 16, 32, 64, 128, 256])
def test_circle_swap_scenario_fits_every_n(n: int) -> None:
    s = circle_swap_scenario(n, seed=3)
    assert len(s.robots) == n and s.seed == 3 and s.name == f"swap{n}"
    pts = np.array([r.start[:2] for r in s.robots])
    if n > 1:
        d = np.linalg.norm(pts[:, None] - pts[None], axis=2) + np.eye(n) * 1e9
        assert d.min() >= 0.5  # room sized so neighbours are well apart
    radius = np.linalg.norm(pts, axis=1).max()
    assert s.duration_s > 3 * 2 * radius / 0.22
    with pytest.raises(ScenarioError):
        circle_swap_scenario(0)


@given(st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3)), min_size=1, max_size=5))
@settings(max_examples=50, deadline=None)
def test_obstacle_clearance_matches_dense_sampling(points: list[tuple[float, float]]) -> None:
    s = scenario_from_mapping({**BASE, "robots": [], "humans": []})
    got = obstacle_clearance(np.array(points), s.world.circles(), s.world.segments())
    for p, g in zip(points, got, strict=True):
        assert abs(g - dense_clearance(np.array(p), s)) < 1e-3
    assert np.isinf(obstacle_clearance(np.zeros((1, 2)), np.zeros((0, 3)), np.zeros((0, 4))))
