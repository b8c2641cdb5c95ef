"""The route's clearance cost: checked values, the term against its definition, and the
route through a door's middle instead of past its post. The weighted field and segment cost
against brute force are in test_route_lanes.py (lanes and clearance together).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from test_route_lanes import ROOM, WALL, _door_crossing

from agent.errors import InvalidParamsError
from agent.params import NavigatorParams
from agent.route.params import RouteParams
from agent.route.plan import Route, make_route
from agent.route.weights import ClearanceRule, StepWeights


def test_clearance_rule_checks_its_values() -> None:
    for bad in ((-1.0, 0.3), (1.0, 0.0), (math.inf, 0.3), (1.0, math.nan)):
        with pytest.raises(InvalidParamsError):
            ClearanceRule(*bad)
    assert RouteParams(clearance_cost=0.0).clearance_rule() is None
    assert RouteParams(clearance_cost=1.5, clearance_m=0.2).clearance_rule() == ClearanceRule(
        1.5, 0.2)


def test_the_clearance_term_falls_off_with_the_distance_from_the_inflation() -> None:
    """A grid with one occupied column: the free cell beside it carries the whole cost, the
    term falls by one cell's share per cell, and it is 0 from ``distance_m`` on."""
    occupied = np.zeros((3, 12), dtype=bool)
    occupied[:, 0] = True
    extra = StepWeights(occupied, 0.05, None, ClearanceRule(2.0, 0.2)).extra
    want = [0.0] + [2.0 * max(1.0 - 0.05 * k / 0.2, 0.0) for k in range(11)]
    np.testing.assert_allclose(extra[1], want, atol=1e-12)


@pytest.mark.parametrize("start_y", [-0.8, 0.8])
def test_routes_through_a_door_keep_off_its_posts(start_y: float) -> None:
    """From beside the door's axis, the shortest way passes the near post as close as the
    inflation lets it (0.23 m off the middle); with the clearance cost it crosses near the
    middle, within 0.1 m."""
    shortest = RouteParams(segments=ROOM + WALL, clearance_cost=0.0)
    clear = RouteParams(segments=ROOM + WALL, clearance_cost=2.0, clearance_m=0.3)
    for start, goal in (((-2.5, start_y), (2.5, start_y)), ((2.5, start_y), (-2.5, start_y))):
        assert abs(_door_crossing(shortest, start, goal)) > 0.2
        assert abs(_door_crossing(clear, start, goal)) < 0.1


def _route_to(p: NavigatorParams, goal: np.ndarray) -> Route:
    """A fresh map route of ``p`` with nothing held yet, to ``goal`` (2,) m."""
    route = make_route(p.route, p.r_inflated)
    assert route is not None
    route.set_goal(goal)
    return route


def test_a_robot_wobbling_behind_a_pillar_keeps_its_way_round() -> None:
    """A robot walks straight at a pillar towards a goal behind it, 2 cm either side of the
    symmetry line in turn: the two ways round are equally long, and its own cell's route
    runs one way or the other by a hair at every step. The held route point must not flip
    with it (without the hold's slack it flipped at 19 of these 30 steps, and a robot that
    turns towards each new side in turn makes no way: random16, seed index 2)."""
    p = NavigatorParams(route=RouteParams(segments=ROOM, circles=[(0.0, 0.0, 0.4)]))
    route = _route_to(p, np.array([2.3, 0.0]))
    sides = []
    for k, x in enumerate(np.arange(-2.0, -0.45, 0.05)):
        target = route.update(np.array([x, 0.02 if k % 2 else -0.02]))
        assert not target.is_goal  # the pillar hides the goal all the way
        sides.append(np.sign(target.point[1]))
    flips = sum(a != b for a, b in itertools.pairwise(sides))
    assert flips <= 3, sides


def test_near_its_held_point_the_route_goes_on_along_that_points_way() -> None:
    """The hand-over: a robot walking at a post (0.2 m) on its symmetry line, wobbling 2 cm,
    comes within ``advance_m`` of its held point on the north way while its own cell's
    route runs south (a route with nothing held, asked there, names a southern point). The
    next point is taken along the held point's way, north, not from the robot's own route."""
    p = NavigatorParams(route=RouteParams(segments=ROOM, circles=[(0.0, 0.0, 0.2)]))
    goal = np.array([2.3, 0.0])

    route = _route_to(p, goal)
    walk = [np.array([x, 0.02 if k % 2 else -0.02])
            for k, x in enumerate(np.arange(-2.0, -0.575, 0.05))]
    for position in walk[:-1]:
        held = route.update(position).point
    here = walk[-1]
    assert held[1] > 0.0 and math.dist(here, held) <= p.route.advance_m
    assert _route_to(p, goal).update(here).point[1] < 0.0  # the robot's own route: south
    target = route.update(here)
    assert target.changed and target.point[1] > 0.0


def test_a_robot_between_two_ways_keeps_the_held_way() -> None:
    """The hand-over between two ways round a pillar set 0.15 m off the goal's line: a
    robot comes up the south side, its held point south within ``advance_m``, and stops on
    the ridge where its own cell's route runs north (the longer way, by less than
    ``advance_m``). The route point stays on the held way, south: no point beyond the
    held one is in sight measured against the robot's own route, and the route went
    north; a robot that stands between the two turns from one to the other (random16,
    seed index 20)."""
    cy = -0.15
    p = NavigatorParams(route=RouteParams(segments=ROOM, circles=[(0.0, cy, 0.3)]))
    goal = np.array([2.3, 0.0])

    start, stop = np.array([-1.3, -0.6]), np.array([-0.82, -0.2])
    steps = int(math.dist(start, stop) / 0.05) + 1
    route = _route_to(p, goal)
    for k in range(steps):
        held = route.update(start + (stop - start) * k / steps).point
    assert held[1] < cy and math.dist(stop, held) <= p.route.advance_m
    assert _route_to(p, goal).update(stop).point[1] > cy  # the robot's own route: north
    target = route.update(stop)
    assert target.point[1] < cy
