"""The route's clearance cost: checked values, the term against its definition, and the
route through a door's middle instead of past its post. The weighted field and segment cost
against brute force are in test_route_lanes.py (lanes and clearance together).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_route_lanes import ROOM, WALL, _door_crossing

from agent.errors import InvalidParamsError
from agent.route.params import RouteParams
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
