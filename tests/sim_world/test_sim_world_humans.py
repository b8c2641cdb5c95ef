"""People in the World: social walkers in a corridor, blind walkers, teleop bodies, and the
scenario files that use them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from schemas.scenario import load_scenario, scenario_from_mapping
from sim_world.build import world_from_scenario
from sim_world.errors import WorldConfigError
from sim_world.geometry import disc_clearance_to_map, make_static_map
from sim_world.lidar.spec import LidarSpec
from sim_world.monitor.metrics import pairwise_clearance
from sim_world.people.walkers import WaypointWalker
from sim_world.world import BodySpec, World

SCENARIOS = Path(__file__).resolve().parents[2] / "deploy" / "scenarios"
LIDAR = LidarSpec(beams=36, range_min=0.1, range_max=8.0)


def social(hid: str, start, waypoints, speed: float = 1.0) -> BodySpec:
    walker = WaypointWalker(np.array(waypoints, float), speed, loop=True)
    return BodySpec(hid, "human", 0.25, start, v_max=1.2, w_max=12.0, walker=walker,
                    social=True)


def corridor_world(hz: float = 50.0) -> World:
    """A 10 m x 3.6 m corridor with walls; three people walk east and three west, each
    on its own lane but the lanes of the two directions coincide (head-on)."""
    smap = make_static_map((-5.0, -1.8, 5.0, 1.8), True, [], [])
    bodies = []
    for k, y in enumerate((-0.9, 0.0, 0.9)):
        bodies.append(social(f"e{k}", (-4.3 + 0.3 * k, y, 0.0), [(4.3, y), (-4.3, y)]))
        bodies.append(social(f"w{k}", (4.3 - 0.3 * k, y + 0.05, np.pi), [(-4.3, y), (4.3, y)]))
    return World(smap, bodies, LIDAR, hz, 5.0, 0.5, np.random.default_rng(0), "corridor", 0)


def test_social_people_avoid_each_other_and_the_walls_in_a_corridor():
    world = corridor_world()
    closest, to_wall = np.inf, np.inf
    visited: dict[str, set[int]] = {i: set() for i in world.ids}
    for _ in range(40 * 50):
        world.step()
        snap = world.snapshot()
        closest = min(closest, float(pairwise_clearance(snap.poses[:, :2], snap.radii).min()))
        to_wall = min(to_wall, float(disc_clearance_to_map(snap.poses[:, :2], snap.radii,
                                                            world.smap).min()))
        for i, body in enumerate(snap.ids):
            goals = world.spec(body).walker.waypoints
            near = np.hypot(*(goals - snap.poses[i, :2]).T) < 0.4
            visited[body].update(np.flatnonzero(near).tolist())
        assert np.all(snap.speeds <= 1.2 + 1e-9)
    assert closest > -0.005, closest  # never more than a few mm of body compression
    assert to_wall > 0.0, to_wall
    # and they are not frozen by it: everyone got through the oncoming crowd and back
    assert all(v == {0, 1} for v in visited.values()), visited


def test_blind_walker_ignores_a_robot_in_its_way_but_a_social_one_does_not():
    smap = make_static_map((-4, -4, 4, 4), False, [], [])
    robot = BodySpec("r1", "robot", 0.105, (0.0, 0.0, 0.0), 0.22, 2.84)
    runs = {}
    for is_social in (False, True):
        walker = WaypointWalker(np.array([[3.0, 0.0], [-3.0, 0.0]]), 1.0, loop=False)
        h = BodySpec("h1", "human", 0.25, (-3.0, 0.0, 0.0), 1.2, 12.0, walker=walker,
                     social=is_social)
        world = World(smap, [robot, h], LIDAR, 50.0, 5.0, 0.5, np.random.default_rng(1))
        for _ in range(400):
            world.step()
        runs[is_social] = world.metrics.to_dict({}, {})
    assert runs[False]["n_collisions"] == 1 and runs[False]["n_human_at_fault_collisions"] == 1
    assert runs[True]["n_collisions"] == 0
    assert runs[True]["humans"]["h1"]["min_clearance_to_robots_m"] > 0.05


def test_social_body_needs_a_walker_and_teleop_humans_obey_the_human_limit():
    with pytest.raises(WorldConfigError, match="social"):
        BodySpec("h1", "human", 0.25, (0.0, 0.0, 0.0), 1.2, 12.0, social=True)
    scenario = scenario_from_mapping({
        "name": "t", "world": {"bounds": [-3, -3, 3, 3]},
        "sim": {"human_v_max": 1.0},
        "humans": [{"id": "h1", "mode": "social", "speed": 0.8,
                    "waypoints": [[-2, 0], [2, 0]]},
                   {"id": "h2", "mode": "teleop", "start": [0, 2, 0]}],
    })
    world = world_from_scenario(scenario, np.random.default_rng(0))
    assert world.ids == ["h1"]  # a teleop slot stays empty until someone joins
    assert world.spec("h1").social and world.spec("h1").v_max == 1.0


@pytest.mark.parametrize("name, robots, people", [("human_crossing", 5, 1), ("lobby", 8, 12)])
def test_scenario_files_build_with_their_people(name, robots, people):
    scenario = load_scenario(SCENARIOS / f"{name}.toml")
    world = world_from_scenario(scenario, np.random.default_rng(scenario.seed))
    snap = world.snapshot()
    assert snap.kinds.count("robot") == robots and snap.kinds.count("human") == people
    if name == "lobby":
        assert all(world.spec(h.id).social for h in scenario.humans)
    # a few seconds of walking (robots standing): people stay in the room, off the obstacles
    for _ in range(300):
        world.step()
    snap = world.snapshot()
    humans = [i for i, k in enumerate(snap.kinds) if k == "human"]
    assert np.all(disc_clearance_to_map(snap.poses[humans, :2], snap.radii[humans],
                                        world.smap) > -0.01)
