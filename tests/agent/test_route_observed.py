"""The route without a map, over what the robot's own scans showed to be static: the grid
update against a brute-force oracle, what never becomes a wall, clearing, identity in an
open room, the U-trap, and that a map leaves it out."""

from __future__ import annotations

import itertools
import math
import sys

import numpy as np
import pytest
import tomli_w
from agent_test_helpers import drive_both_and_compare, ray_cast
from hypothesis import given, settings
from hypothesis import strategies as st
from test_route import (
    ROOM,
    U_GOAL,
    U_START,
    U_TRAP,
    _brute_dijkstra,
    _drive,
    _u_route,
    u_trap_scenario,
)

from agent.errors import InvalidParamsError
from agent.navigator import Navigator
from agent.params import NavigatorParams, params_from_mapping
from agent.route.grid import OccupancyGrid
from agent.route.observed import (
    ObservedGrid,
    ObservedRoute,
    beam_cells,
    make_observed_route,
    window_origin,
)
from agent.route.params import RouteParams
from agent.scan import ScanInput
from deploy.run.launcher import agent_params, scenario_path
from deploy.run.offline import run_offline
from schemas.scenario import load_scenario

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

#: cell units: a segment or point this close to a cell's boundary may go either way
_EPS = 1e-9


# -- (a) the grid update against brute force ------------------------------------------------

def _clip(a: tuple[float, float], b: tuple[float, float], lo: float, hi_u: float,
          lo_v: float, hi_v: float) -> tuple[float, float] | None:
    """Liang-Barsky: the parameter interval of segment a-b inside the closed box, or None."""
    t0, t1 = 0.0, 1.0
    for p0, d, low, high in ((a[0], b[0] - a[0], lo, hi_u), (a[1], b[1] - a[1], lo_v, hi_v)):
        if d == 0.0:
            if not low <= p0 <= high:
                return None
            continue
        ta, tb = (low - p0) / d, (high - p0) / d
        t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
    return (t0, t1) if t0 <= t1 else None


def _oracle(shape: tuple[int, int], a: tuple[float, float], ends: list[tuple[float, float]],
            marks: list[bool]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per cell, by brute force over every cell and beam: hit (a marked beam ends in it),
    through (a beam passes through its interior before the cell it ends in, and no marked
    beam ends in it) and ambiguous (within _EPS of a boundary: either answer is right)."""
    ny, nx = shape
    hit = np.zeros(shape, dtype=bool)
    through = np.zeros(shape, dtype=bool)
    ambiguous = np.zeros(shape, dtype=bool)
    for b, mark in zip(ends, marks, strict=True):
        end_cells = {(math.floor(b[1] + dv), math.floor(b[0] + du))
                     for du in (-_EPS, 0.0, _EPS) for dv in (-_EPS, 0.0, _EPS)}
        for i in range(ny):
            for j in range(nx):
                at_end = (i, j) in end_cells
                if mark and at_end:
                    if len(end_cells) > 1:
                        ambiguous[i, j] = True
                    else:
                        hit[i, j] = True
                inner = _clip(a, b, j + _EPS, j + 1 - _EPS, i + _EPS, i + 1 - _EPS)
                outer = _clip(a, b, j - _EPS, j + 1 + _EPS, i - _EPS, i + 1 + _EPS)
                surely = inner is not None and inner[1] - inner[0] > 0.0
                maybe = outer is not None
                if at_end:
                    if len(end_cells) > 1 and maybe:
                        ambiguous[i, j] = True
                    continue
                if surely:
                    through[i, j] = True
                elif maybe:
                    ambiguous[i, j] = True
    return hit, through & ~hit, ambiguous


_RES, _CELLS, _ORIGIN = 0.25, 12, (-1.5, -1.5)
_RANGE_MIN, _RANGE_MAX, _CLEAR = 0.1, 2.5, 2.0


@st.composite
def _scans(draw) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    pose = np.array([draw(st.floats(-2.0, 2.0)), draw(st.floats(-2.0, 2.0)),
                     draw(st.floats(-math.pi, math.pi))])
    n = draw(st.integers(1, 24))
    ranges = np.array([draw(st.one_of(st.floats(0.0, 3.5), st.sampled_from(
        [math.inf, -math.inf, math.nan, 0.05, _RANGE_MAX, _RANGE_MAX + 0.01]))) for _ in range(n)])
    angles = np.array([draw(st.floats(-math.pi, math.pi)) for _ in range(n)])
    static = np.array(draw(st.lists(st.booleans(), min_size=n, max_size=n)))
    return pose, ranges, angles, static


@settings(max_examples=80, deadline=None)
@given(scans=st.lists(_scans(), min_size=1, max_size=4), gain=st.integers(1, 3),
       extra=st.integers(0, 3))
def test_grid_update_matches_brute_force(scans, gain, extra) -> None:
    """Scan after scan, every cell's evidence is the rule applied to the oracle's cells:
    +gain (at most top) where a static return lies, -1 (at least 0) where a beam passed
    through and no static return lies."""
    top = gain + extra
    grid = ObservedGrid(_ORIGIN, _CELLS, _RES, gain, top)
    want = np.zeros((_CELLS, _CELLS), dtype=np.int64)
    ambiguous = np.zeros((_CELLS, _CELLS), dtype=bool)
    for pose, ranges, angles, static in scans:
        grid.update(pose, ranges, angles, static, _RANGE_MIN, _RANGE_MAX, _CLEAR)
        a = ((pose[0] - _ORIGIN[0]) / _RES, (pose[1] - _ORIGIN[1]) / _RES)
        ends, marks = [], []
        for r, th, s in zip(ranges.tolist(), angles.tolist(), static.tolist(), strict=True):
            if math.isfinite(r) and _RANGE_MIN <= r <= _RANGE_MAX:
                reach, mark = r, s
            elif r > _RANGE_MAX:  # +inf included: no return, seen through up to _CLEAR
                reach, mark = _CLEAR, False
            else:  # NaN, -inf, too close: nothing
                continue
            x = pose[0] + reach * np.cos(th + pose[2])
            y = pose[1] + reach * np.sin(th + pose[2])
            ends.append(((x - _ORIGIN[0]) / _RES, (y - _ORIGIN[1]) / _RES))
            marks.append(mark)
        hit, through, unsure = _oracle((_CELLS, _CELLS), a, ends, marks)
        ambiguous |= unsure
        want = np.where(through, np.maximum(want - 1, 0), want)
        want = np.where(hit, np.minimum(want + gain, top), want)
        sure = ~ambiguous
        assert np.array_equal(grid.evidence[sure], want[sure])
        assert np.array_equal(grid.occupied[sure], want[sure] > 0)
    assert ambiguous.mean() < 0.5  # the comparison covers most of the grid


@pytest.mark.parametrize(("start", "end", "crossed"), [
    ((0.5, 0.5), (3.5, 3.5), {(0, 0), (1, 1), (2, 2)}),  # rising through (1, 1), (2, 2)
    ((0.5, 3.5), (3.5, 0.5), {(3, 0), (2, 1), (1, 2)}),  # u rising, v falling
    ((3.5, 3.5), (0.5, 0.5), {(3, 3), (2, 2), (1, 1)}),  # both falling
    ((3.5, 0.5), (0.5, 3.5), {(0, 3), (1, 2), (2, 1)}),  # u falling, v rising
    ((0.5, 0.5), (3.0, 0.5), {(0, 0), (0, 1), (0, 2)}),  # ends on a grid line: in cell 3
    ((3.5, 0.5), (1.0, 0.5), {(0, 3), (0, 2)}),  # going back, ends on the line u = 1
])
def test_beams_through_grid_vertices_go_diagonal_to_diagonal(start, end, crossed) -> None:
    """Exact cases the random test leaves to "either": through a vertex a segment goes on
    into the diagonal cell (the cells beside it are touched at a point only); a segment
    that ends on a grid line ends in the cell that holds its end ([j, j+1))."""
    hit, through = beam_cells((5, 5), np.array(start), np.array([end]), np.array([True]))
    assert set(zip(*np.nonzero(through), strict=True)) == crossed
    assert set(zip(*np.nonzero(hit), strict=True)) == {(math.floor(end[1]), math.floor(end[0]))}


# -- (b) what never becomes a wall --------------------------------------------------------

_BEAMS = 120
_ANGLES = -np.pi + 2 * np.pi / _BEAMS * np.arange(_BEAMS)
_PEOPLE = [(1.0, 0.3, 0.25), (-0.8, -1.2, 0.2), (0.2, 1.6, 0.3)]


def _observed(**route: object) -> ObservedRoute:
    p = NavigatorParams(route=RouteParams(**route))
    observed = make_observed_route(p.route, p.r_inflated, p.range_min, p.range_max)
    assert observed is not None
    return observed


@settings(max_examples=30, deadline=None)
@given(data=st.data())
def test_bodies_moving_and_unconfirmed_returns_never_become_walls(data) -> None:
    observed = _observed()
    observed.set_goal(np.array([2.0, 0.0]))
    static_cells: set[tuple[int, int]] = set()
    for k in range(data.draw(st.integers(1, 6))):
        pose = np.array([data.draw(st.floats(-2.5, 2.5)), data.draw(st.floats(-2.0, 2.0)),
                         data.draw(st.floats(-math.pi, math.pi))])
        ranges = ray_cast(pose[:2], pose[2], _ANGLES, _PEOPLE, ROOM, 8.0)
        to_people = ray_cast(pose[:2], pose[2], _ANGLES, _PEOPLE, [], 8.0)
        on_person = np.isfinite(to_people) & (to_people == ranges)
        # every return on a person carries one flag or another; a random share of the
        # wall returns too (flagged returns must never mark a cell)
        rng = np.random.default_rng(data.draw(st.integers(0, 2**32 - 1)))
        kind = rng.choice(["moving", "velocity", "unconfirmed", "body"], size=_BEAMS)
        extra = rng.random(_BEAMS) < data.draw(st.sampled_from([0.0, 0.3, 1.0]))
        flagged = on_person | extra
        # moving as the planner reads it: the moving array, or without one a non-zero
        # velocity
        moves = flagged & ((kind == "moving") | (kind == "velocity"))
        scan = ScanInput(ranges, float(_ANGLES[0]), 2 * np.pi / _BEAMS,
                         velocities=np.where(moves[:, None], [0.3, -0.1], 0.0),
                         moving=moves if k % 2 else None,
                         unconfirmed=flagged & (kind == "unconfirmed"),
                         bodies=flagged & (kind == "body"))
        observed.observe(scan, pose, 0.2 * k)
        grid = observed.observed
        assert grid is not None
        static = np.isfinite(ranges) & ~flagged
        world = pose[2] + scan.angles()[static]
        xy = np.column_stack((pose[0] + ranges[static] * np.cos(world),
                              pose[1] + ranges[static] * np.sin(world)))
        uv = (xy - np.asarray(grid.origin)) / grid.resolution
        for du in (-_EPS, 0.0, _EPS):  # a return on a cell boundary: either cell
            for dv in (-_EPS, 0.0, _EPS):
                static_cells |= {(math.floor(v + dv), math.floor(u + du)) for u, v in uv}
        occupied = {(int(i), int(j)) for i, j in zip(*np.nonzero(grid.occupied), strict=True)}
        assert occupied <= static_cells
    if not static_cells:
        return
    # and the walls themselves are there: the check above is not vacuous
    assert observed.observed is not None and observed.observed.occupied.any()


def test_a_scan_of_only_bodies_marks_nothing() -> None:
    observed = _observed()
    observed.set_goal(np.array([2.0, 0.0]))
    pose = np.array([-1.0, 0.0, 0.0])
    ranges = ray_cast(pose[:2], pose[2], _ANGLES, _PEOPLE, [], 8.0)
    for flags in ({"moving": np.isfinite(ranges)}, {"unconfirmed": np.isfinite(ranges)},
                  {"bodies": np.isfinite(ranges)},
                  {"velocities": np.where(np.isfinite(ranges)[:, None], [0.5, 0.0], 0.0)}):
        observed.observe(ScanInput(ranges, float(_ANGLES[0]), 2 * np.pi / _BEAMS, **flags),
                         pose, 0.0)
        assert observed.observed is not None and not observed.observed.occupied.any()
    # the same scan unflagged: the people are walls (the check can fail)
    observed.observe(ScanInput(ranges, float(_ANGLES[0]), 2 * np.pi / _BEAMS), pose, 0.0)
    assert observed.observed.occupied.any()


# -- (c) clearing --------------------------------------------------------------------------

def _scan(ranges: np.ndarray) -> ScanInput:
    return ScanInput(ranges, float(_ANGLES[0]), 2 * np.pi / _BEAMS)


def test_a_wall_that_is_gone_is_cleared_after_enough_scans_see_through_it() -> None:
    """A blob misread as static (a box carried away): its cells are walls at the first
    scan; once it is gone, a cell hit n times is free after min(n gain, top) scans that see
    through it, not one scan earlier; then the route hands the planner the real goal."""
    gain, top = 3, 7
    observed = _observed(observe_hit_gain=gain, observe_evidence_max=top,
                         observe_replan_period_s=0.2)
    goal = np.array([2.5, 0.0])
    observed.set_goal(goal)
    pose = np.array([-2.0, 0.0, 0.0])
    box = [(0.0, -0.6, 0.0, 0.6)]  # across the straight line to the goal
    with_box = ray_cast(pose[:2], pose[2], _ANGLES, [], ROOM + box, 8.0)
    without = ray_cast(pose[:2], pose[2], _ANGLES, [], ROOM, 8.0)
    stamp, hits = 0.0, 3  # a cell hit n times has min(n gain, top) scans of evidence
    for _ in range(hits):
        observed.observe(_scan(with_box), pose, stamp)
        stamp += 0.2
    grid = observed.observed
    assert grid is not None
    world = pose[2] + _scan(with_box).angles()
    on_box = np.abs(with_box - without) > 1e-9
    cells = {(math.floor((pose[1] + r * math.sin(a) - grid.origin[1]) / grid.resolution),
              math.floor((pose[0] + r * math.cos(a) - grid.origin[0]) / grid.resolution))
             for r, a in zip(with_box[on_box], world[on_box], strict=True)}
    assert cells and all(grid.occupied[c] for c in cells)
    assert not observed.update(pose[:2]).is_goal  # the route goes round the box
    need = min(hits * gain, top)
    for seen in range(1, need + 1):
        observed.observe(_scan(without), pose, stamp)
        stamp += 0.2
        # every beam that hit the box now passes through its cells to the room's wall
        still = [c for c in cells if grid.occupied[c]]
        assert (len(still) == len(cells)) if seen < need else not still, seen
    target = observed.update(pose[:2])
    assert target.is_goal and target.point is goal


def test_a_cell_hit_once_in_every_gain_scans_stays_a_wall() -> None:
    """A wall cell that beams mostly pass through but one hits once in every ``gain``
    scans (a wall seen at grazing incidence) is never free; hit once in every gain + 1
    scans it is free now and then (the rule's edge, so the first check can fail)."""
    gain, top = 3, 9
    for period, always in ((gain, True), (gain + 1, False)):
        grid = ObservedGrid((0.0, 0.0), 8, 1.0, gain, top)
        pose = np.array([0.5, 0.5, 0.0])
        occupied = []
        for k in range(40):
            hit = k % period == 0  # hit the cell (0, 4), else see through it to (0, 6)
            grid.update(pose, np.array([4.0 if hit else 6.0]), np.array([0.0]),
                        np.array([True]), 0.0, 10.0, 10.0)
            occupied.append(bool(grid.occupied[0, 4]))
        assert all(occupied) == always, occupied


# -- (d) an open room: bit for bit the navigator without a route ---------------------------

def test_open_room_with_observe_plans_bit_for_bit_as_without_a_route() -> None:
    """Nothing stands between the robot and its goal (the room's walls and a pillar off
    the way): the route over the scans always hands the planner the goal itself, so every
    plan and command is the navigator's without a route."""
    pillar = [(0.3, -1.7, 0.3)]
    reference = Navigator(NavigatorParams(route=RouteParams(enabled=False)))
    candidate = Navigator(NavigatorParams(route=RouteParams()))
    goal = np.array([2.2, 0.7])
    drive_both_and_compare(reference, candidate, pillar, ROOM, goal, np.array([-2.0, -0.4, 0.3]))


# -- (e) the U-trap without a map --------------------------------------------------------

def test_u_trap_without_a_map_arrives_by_what_the_scans_show() -> None:
    """No map: observing, the robot turns out of the cup and arrives; without it the
    greedy rule pins it against the wall between it and its goal (perception off: the
    scans' returns are all static)."""
    world = ROOM + U_TRAP
    arrived = {}
    for observe in (True, False):
        p = NavigatorParams(route=RouteParams(observe=observe))
        nav = Navigator(p)
        nav.set_goal(np.array(U_GOAL))
        pose, min_clear, _ = _drive(nav, np.array(U_START), world, [], 8_000)
        arrived[observe] = nav.arrived(pose)
        assert min_clear > p.r_body
    assert arrived == {True: True, False: False}


def test_u_trap_without_a_map_closed_loop_with_perception() -> None:
    """The agents' own runtime (deploy/run/offline.py), perception on, the scenario's
    [agent.route] taking the room's map away: observing, the robot arrives (55 s when
    measured); not observing, it is still in the cup when the run ends."""
    scene = u_trap_scenario().model_copy(update={"duration_s": 80.0})
    reached = {}
    for observe in (True, False):
        no_map = {"route": {"segments": [], "circles": [], "observe": observe}}
        metrics = run_offline(scene.model_copy(update={"agent": no_map})).metrics
        reached[observe] = metrics["robots"]["r1"]["reached"]
        assert metrics["n_collisions"] == 0
    assert reached == {True: True, False: False}


# -- a map leaves it out ---------------------------------------------------------------------

def test_with_a_map_observed_routing_is_not_built() -> None:
    assert make_observed_route(RouteParams(segments=ROOM), 0.135, 0.1, 8.0) is None
    assert make_observed_route(RouteParams(enabled=False), 0.135, 0.1, 8.0) is None
    assert make_observed_route(RouteParams(observe=False), 0.135, 0.1, 8.0) is None
    assert make_observed_route(RouteParams(), 0.135, 0.1, 8.0) is not None
    # every scenario the suite runs gives its agents a map (its bound walls at least)
    for path in sorted(scenario_path("doorway").parent.glob("*.toml")):
        scenario = load_scenario(path)
        for robot in scenario.robots:
            mapping = agent_params(scenario, robot)
            route = params_from_mapping(tomllib.loads(tomli_w.dumps(mapping))).route
            assert route.has_map and not route.observes, (path.name, robot.id)


def test_with_a_map_observe_changes_nothing() -> None:
    """The U-trap with its map: observe on and off plan bit for bit alike."""
    plans = []
    for observe in (True, False):
        nav = Navigator(NavigatorParams(route=RouteParams(segments=ROOM + U_TRAP,
                                                          observe=observe)))
        nav.set_goal(np.array(U_GOAL))
        plans.append(_drive(nav, np.array(U_START), ROOM + U_TRAP, [], 3000)[2])
    assert len(plans[0]) == len(plans[1])
    for a, b in zip(*plans, strict=True):
        assert a.status == b.status and np.array_equal(a.waypoint, b.waypoint)


# -- Route.set_grid -----------------------------------------------------------------------

def test_a_new_grid_keeps_the_held_point_while_it_is_valid() -> None:
    route = _u_route()
    route.set_goal(np.array(U_GOAL))
    first = route.update(np.array(U_START[:2]))
    assert not first.is_goal
    route.set_grid(route.grid)  # the same walls: the same point, no hand-over
    again = route.update(np.array(U_START[:2]))
    assert not again.changed and again.point is first.point
    assert again.to_go_m == pytest.approx(first.to_go_m)
    # the held point's cell is a wall now: handed over to another point
    cell = route.grid.cell_of(first.point)
    assert cell is not None
    occupied = route.grid.occupied.copy()
    occupied[max(0, cell[0] - 2):cell[0] + 3, max(0, cell[1] - 2):cell[1] + 3] = True
    route.set_grid(OccupancyGrid(occupied, route.grid.origin, route.grid.resolution))
    moved = route.update(np.array(U_START[:2]))
    assert moved.changed and not np.array_equal(moved.point, first.point)
    assert not occupied[route.grid.cell_of(moved.point)]


def test_a_new_grid_costs_the_held_point_anew() -> None:
    """A wall across the far end of the route (in front of the goal) lengthens it but
    leaves the held point in sight and reachable: it is kept, and its length to go is the
    new field's (brute-force Dijkstra over the new grid), not the old one's."""
    route = _u_route()
    goal = np.array(U_GOAL)
    route.set_goal(goal)
    position = np.array(U_START[:2])
    first = route.update(position)
    grid = route.grid
    occupied = grid.occupied.copy()
    u, v = grid.to_cells(np.array([[1.3, -1.6], [1.5, 1.6]])).astype(int).T
    occupied[v[0]:v[1] + 1, u[0]:u[1] + 1] = True
    route.set_grid(OccupancyGrid(occupied, grid.origin, grid.resolution))
    again = route.update(position)
    assert not again.changed and again.point is first.point
    free = ~occupied
    source = grid.cell_of(goal)
    field = _brute_dijkstra(free, source, grid.resolution)
    held = grid.cell_of(first.point)
    want = math.dist(position, first.point) + field[held]
    assert again.to_go_m == pytest.approx(want, abs=1e-9)
    assert again.to_go_m > first.to_go_m + 0.5  # the detour round the new wall


def test_the_route_takes_a_changed_grid_at_most_every_replan_period() -> None:
    """Scans 0.2 s apart, each with a new box: the route's grid changes at the first scan
    and then at most once a period; scans that change nothing leave it alone."""
    observed = _observed(observe_replan_period_s=1.0)
    observed.set_goal(np.array([2.5, 0.0]))
    pose = np.array([-2.0, 0.0, 0.0])
    changes = []
    last = None
    for k in range(25):
        boxes = [(-1.0 + 0.1 * k, 1.2, -0.9 + 0.1 * k, 1.2)] if k < 15 else []
        scan = _scan(ray_cast(pose[:2], pose[2], _ANGLES, [], ROOM + boxes, 8.0))
        observed.observe(scan, pose, 0.2 * k)
        if observed.grid is not last:
            changes.append(round(0.2 * k, 6))
            last = observed.grid
    assert changes[0] == 0.0 and len(changes) >= 3
    assert all(b - a >= 1.0 - 1e-9 for a, b in itertools.pairwise(changes))
    # once the boxes' cells are cleared (at most evidence_max scans), the same scan again
    # and again changes nothing: the grid stays
    room = _scan(ray_cast(pose[:2], pose[2], _ANGLES, [], ROOM, 8.0))
    for k in range(25, 50):
        observed.observe(room, pose, 0.2 * k)
    settled = observed.grid
    for k in range(50, 70):
        observed.observe(room, pose, 0.2 * k)
        assert observed.grid is settled


# -- the window and the parameters ----------------------------------------------------------

@settings(max_examples=200, deadline=None)
@given(robot=st.tuples(st.floats(-50, 50), st.floats(-50, 50)),
       goal=st.tuples(st.floats(-50, 50), st.floats(-50, 50)),
       width=st.floats(1.0, 40.0), resolution=st.sampled_from([0.05, 0.1, 0.25]))
def test_window_holds_the_robot_well_inside_and_a_goal_within_half_a_width(
        robot, goal, width, resolution) -> None:
    """The window is placed between robot and goal: the robot at least a quarter width
    (less a cell) from every edge, and a goal within three quarters of a width (per axis,
    less a cell) inside."""
    r, g = np.array(robot), np.array(goal)
    x0, y0 = window_origin(r, g, width, resolution)
    extent = math.ceil(width / resolution) * resolution  # the grid's cells
    for k, lo in ((0, x0), (1, y0)):
        assert r[k] - lo >= 0.25 * width - 1e-9
        assert lo + extent - r[k] >= 0.25 * width - resolution - 1e-9
        if abs(g[k] - r[k]) <= 0.75 * width - resolution:
            assert lo - 1e-9 <= g[k] <= lo + extent + 1e-9
    assert abs(x0 / resolution - round(x0 / resolution)) < 1e-6


def test_a_goal_outside_the_window_places_a_new_one() -> None:
    observed = _observed(observe_window_m=4.0)
    observed.set_goal(np.array([1.0, 0.0]))
    pose = np.array([0.0, 0.0, 0.0])
    pillar = [(1.0, 1.0, 0.2)]
    observed.observe(_scan(ray_cast(pose[:2], 0.0, _ANGLES, pillar, ROOM, 8.0)), pose, 0.0)
    first = observed.observed
    assert first is not None and first.occupied.any()
    observed.set_goal(np.array([1.5, 0.5]))  # inside: the window and what it saw stay
    assert observed.observed is first
    observed.set_goal(np.array([9.0, 0.0]))  # outside: a new window at the next scan
    assert observed.observed is None
    assert observed.update(pose[:2]).is_goal
    observed.observe(_scan(ray_cast(pose[:2], 0.0, _ANGLES, [], ROOM, 8.0)), pose, 0.2)
    assert observed.observed is not None and observed.observed.origin[0] > first.origin[0]


@pytest.mark.parametrize(("route", "key"), [
    ({"observe": "maybe"}, "route.observe"),
    ({"observe_resolution_m": 0.0}, "route.observe_resolution_m"),
    ({"observe_window_m": -1.0}, "route.observe_window_m"),
    ({"observe_window_m": 500.0}, "route.observe_window_m"),  # more cells than allowed
    ({"observe_hit_gain": 0}, "route.observe_hit_gain"),
    ({"observe_hit_gain": 5, "observe_evidence_max": 4}, "route.observe_evidence_max"),
    ({"observe_clear_range_m": 0.0}, "route.observe_clear_range_m"),
    ({"observe_replan_period_s": math.inf}, "route.observe_replan_period_s"),
])
def test_bad_observe_params_name_the_key(route: dict, key: str) -> None:
    with pytest.raises(InvalidParamsError, match=key.replace(".", r"\.")):
        params_from_mapping({"route": route})
