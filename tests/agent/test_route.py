"""The route: field and line of sight against brute force, the U-trap, identity without a
map, Nav2 map files, and the launcher's map."""

from __future__ import annotations

import heapq
import itertools
import math
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import tomli_w
from agent_test_helpers import clearance_to_world, drive_both_and_compare, ray_cast
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.errors import InvalidParamsError
from agent.navigator import Navigator
from agent.params import NavigatorParams, params_from_mapping
from agent.route.grid import (
    OccupancyGrid,
    build_grid,
    inflate_cells,
    load_map_file,
    rasterize_geometry,
)
from agent.route.params import RouteParams
from agent.route.plan import Route, distance_field, free_graph, make_route, route_cells
from agent.route.sight import line_of_sight
from agent.scan import ScanInput
from deploy.run.launcher import agent_params, scenario_path
from schemas.scenario import Scenario, load_scenario, scenario_from_mapping

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

ROOM = [(-3.0, -2.5, 3.0, -2.5), (3.0, -2.5, 3.0, 2.5), (3.0, 2.5, -3.0, 2.5),
        (-3.0, 2.5, -3.0, -2.5)]
#: a cup open to the west around the start: the wall at x = 0.5 stands between the robot
#: and its goal, the way out is behind it
U_TRAP = [(0.5, -1.0, 0.5, 1.0), (-1.5, 1.0, 0.5, 1.0), (-1.5, -1.0, 0.5, -1.0)]
U_START, U_GOAL = (-0.5, 0.0, 0.0), (2.3, 0.0)


def u_trap_scenario() -> Scenario:
    """One robot in the U-trap of :data:`U_TRAP` in a 6 x 5 m walled room (run by hand
    with deploy.run.offline.run_offline; see deploy/docs/route.md)."""
    return scenario_from_mapping({
        "name": "u_trap", "duration_s": 180.0,
        "world": {"bounds": [-3.0, -2.5, 3.0, 2.5], "walls": True, "obstacles": [
            {"kind": "segment", "x1": x1, "y1": y1, "x2": x2, "y2": y2}
            for x1, y1, x2, y2 in U_TRAP]},
        "robots": [{"id": "r1", "start": list(U_START), "goal": list(U_GOAL)}],
    }, source="u_trap_scenario")


# -- brute-force oracles -----------------------------------------------------------------

_MOVES = [(di, dj) for di in (-1, 0, 1) for dj in (-1, 0, 1) if (di, dj) != (0, 0)]


def _legal(free: np.ndarray, a: tuple[int, int], di: int, dj: int) -> bool:
    ny, nx = free.shape
    i, j = a[0] + di, a[1] + dj
    if not (0 <= i < ny and 0 <= j < nx and free[a] and free[i, j]):
        return False
    return di == 0 or dj == 0 or bool(free[a[0] + di, a[1]] and free[a[0], a[1] + dj])


def _brute_dijkstra(free: np.ndarray, source: tuple[int, int], res: float,
                    factor: Callable[[tuple[int, int], int, int], float] | None = None,
                    ) -> np.ndarray:
    """Cost to go (m) from every cell to source: each step a -> a + (di, dj) costs its
    length times ``factor(a, di, dj)`` (None: 1); relaxed backwards from the source."""
    ny, nx = free.shape
    dist = np.full(free.shape, np.inf)
    dist[source] = 0.0
    heap = [(0.0, source)]
    while heap:
        d, cell = heapq.heappop(heap)
        if d > dist[cell]:
            continue
        for di, dj in _MOVES:  # the step from a onto cell
            a = (cell[0] - di, cell[1] - dj)
            if not (0 <= a[0] < ny and 0 <= a[1] < nx and _legal(free, a, di, dj)):
                continue
            nd = d + res * math.hypot(di, dj) * (1.0 if factor is None else factor(a, di, dj))
            if nd < dist[a]:
                dist[a] = nd
                heapq.heappush(heap, (nd, a))
    return dist


def _segment_hits_box(a: np.ndarray, b: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> bool:
    """Liang-Barsky: does the segment a-b meet the closed box [lo, hi]?"""
    t0, t1 = 0.0, 1.0
    for k in range(2):
        d = float(b[k] - a[k])
        if abs(d) < 1e-200:  # parallel to this axis (no overflow on subnormal spans)
            if not lo[k] <= a[k] <= hi[k]:
                return False
            continue
        ta, tb = (lo[k] - a[k]) / d, (hi[k] - a[k]) / d
        t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
    return t0 <= t1


@st.composite
def _grids(draw, max_side: int = 9) -> np.ndarray:
    ny = draw(st.integers(2, max_side))
    nx = draw(st.integers(2, max_side))
    cells = draw(st.lists(st.booleans(), min_size=ny * nx, max_size=ny * nx))
    return np.array(cells, dtype=bool).reshape(ny, nx)


# -- (a) the distance field and the route ----------------------------------------------

@settings(max_examples=150, deadline=None)
@given(occupied=_grids(), data=st.data())
def test_field_and_route_match_brute_force_dijkstra(occupied, data) -> None:
    free = ~occupied
    if not free.any():
        return
    res = 0.05
    cells = np.argwhere(free)
    src = tuple(cells[data.draw(st.integers(0, len(cells) - 1))])
    dist, pred = distance_field(free_graph(free, res), src[0] * free.shape[1] + src[1])
    want = _brute_dijkstra(free, src, res)
    got = dist.reshape(free.shape)
    assert np.array_equal(np.isinf(got), np.isinf(want))
    finite = np.isfinite(want)
    np.testing.assert_allclose(got[finite], want[finite], atol=1e-12)
    start = tuple(cells[data.draw(st.integers(0, len(cells) - 1))])
    if not np.isfinite(want[start]):
        return
    path = route_cells(pred, start[0] * free.shape[1] + start[1])
    steps = np.column_stack(np.divmod(path, free.shape[1]))
    assert tuple(steps[0]) == start and tuple(steps[-1]) == src
    length = 0.0
    for a, b in itertools.pairwise(steps):
        di, dj = int(b[0] - a[0]), int(b[1] - a[1])
        assert max(abs(di), abs(dj)) == 1 and _legal(free, (int(a[0]), int(a[1])), di, dj)
        length += res * math.hypot(di, dj)
    assert length == pytest.approx(want[start], abs=1e-9)  # the route is a shortest path


def test_open_grid_field_is_the_octile_distance() -> None:
    free = np.ones((7, 11), dtype=bool)
    dist, _ = distance_field(free_graph(free, 0.1), 3 * 11 + 4)
    i, j = np.divmod(np.arange(free.size), 11)
    di, dj = np.abs(i - 3), np.abs(j - 4)
    octile = 0.1 * (np.maximum(di, dj) - np.minimum(di, dj) + math.sqrt(2) * np.minimum(di, dj))
    np.testing.assert_allclose(dist, octile, atol=1e-12)


# -- (b) line of sight -----------------------------------------------------------------

@settings(max_examples=300, deadline=None)
@given(occupied=_grids(max_side=12), data=st.data())
def test_line_of_sight_matches_brute_force(occupied, data) -> None:
    ny, nx = occupied.shape
    coord = st.tuples(st.floats(0.0, nx, exclude_max=True), st.floats(0.0, ny, exclude_max=True))
    a = np.array(data.draw(coord))
    targets = np.array(data.draw(st.lists(coord, min_size=1, max_size=6)))
    seen = line_of_sight(occupied, a, targets)
    eps = 1e-6
    boxes = np.argwhere(occupied)
    t = np.linspace(0.0, 1.0, 20001)
    for b, ok in zip(targets, seen, strict=True):
        # exact oracle: meeting an occupied cell's interior blocks; missing every slightly
        # grown occupied cell is a clear view
        inner = any(_segment_hits_box(a, b, np.array([j + eps, i + eps]),
                                      np.array([j + 1 - eps, i + 1 - eps])) for i, j in boxes)
        outer = any(_segment_hits_box(a, b, np.array([j - eps, i - eps]),
                                      np.array([j + 1 + eps, i + 1 + eps])) for i, j in boxes)
        if inner:
            assert not ok
        if not outer:
            assert ok
        # dense sampling: a sample well inside an occupied cell means no line of sight
        pts = a + t[:, None] * (b - a)
        frac = pts - np.floor(pts)
        deep = np.all((frac > 1e-3) & (frac < 1 - 1e-3), axis=1)
        cells = np.floor(pts[deep]).astype(int)
        if np.any(occupied[cells[:, 1], cells[:, 0]]):
            assert not ok


# -- grids keep their clearance ------------------------------------------------------------

def _point_segment_distance(p: np.ndarray, segs: np.ndarray) -> np.ndarray:
    """(K,) distance from points (K, 2) to the nearest segment (S, 4), by projection."""
    a, b = segs[None, :, :2], segs[None, :, 2:]
    t = np.clip(np.sum((p[:, None] - a) * (b - a), axis=2) / np.sum((b - a) ** 2, axis=2),
                0.0, 1.0)
    return np.min(np.linalg.norm(p[:, None] - (a + t[..., None] * (b - a)), axis=2), axis=1)


@settings(max_examples=60, deadline=None)
@given(segs=st.lists(st.tuples(*[st.floats(-1.0, 1.0)] * 4), min_size=1, max_size=3),
       circ=st.lists(st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0),
                               st.floats(0.05, 0.4)), max_size=2),
       clearance=st.floats(0.05, 0.3))
def test_geometry_grid_free_cells_keep_the_clearance(segs, circ, clearance) -> None:
    segs = [s for s in segs if math.hypot(s[2] - s[0], s[3] - s[1]) > 1e-3]
    if not segs:
        return
    res, origin, shape = 0.1, (-1.6, -1.5), (30, 32)
    seg_arr, circ_arr = np.array(segs).reshape(-1, 4), np.array(circ).reshape(-1, 3)
    occ = rasterize_geometry(shape, origin, res, seg_arr, circ_arr, clearance)
    centres = OccupancyGrid(occ, origin, res).centres(np.arange(occ.size))

    def clearance_at(p: np.ndarray) -> np.ndarray:
        d = _point_segment_distance(p, seg_arr)
        for x, y, r in circ:
            d = np.minimum(d, np.hypot(p[:, 0] - x, p[:, 1] - y) - r)
        return d

    # corners and centre of every cell: the nearest point of a cell to a segment or a
    # circle can be inside it, so corners alone would not do; 5 x 5 samples bound it
    s = (np.linspace(-0.5, 0.5, 5) * res)
    offsets = np.stack(np.meshgrid(s, s), axis=-1).reshape(-1, 2)
    worst = np.min([clearance_at(centres + o) for o in offsets], axis=0)
    assert np.all(worst[~occ.ravel()] >= clearance - 1e-9)  # free cells keep the clearance
    assert np.all(occ.ravel()[clearance_at(centres) < clearance])  # no near cell is free


@settings(max_examples=80, deadline=None)
@given(occupied=_grids(max_side=10), clearance=st.floats(0.01, 0.35))
def test_inflated_cells_are_exactly_the_cells_within_clearance(occupied, clearance) -> None:
    res = 0.1
    got = inflate_cells(occupied, clearance, res)
    occ_cells = np.argwhere(occupied)
    if not occ_cells.size:
        assert not got.any()
        return
    # brute force: two lattice squares are closest at their corners, so the smallest
    # corner-to-corner distance is the distance between the squares
    corners = np.array([[0, 0], [0, 1], [1, 0], [1, 1]]) * res
    occ_corners = (occ_cells[:, None, ::-1] * res + corners[None]).reshape(-1, 2)
    for i, j in np.ndindex(occupied.shape):
        mine = np.array([j, i]) * res + corners
        best = float(np.min(np.linalg.norm(mine[:, None] - occ_corners[None], axis=2)))
        if abs(best - clearance) > 1e-9:
            assert got[i, j] == (best < clearance)


# -- (c) the U-trap --------------------------------------------------------------------------

def _u_route(extra: float = 0.05) -> Route:
    """The U-trap's shortest route (no clearance cost: the field is checked against the
    plain brute-force Dijkstra)."""
    p = NavigatorParams(route=RouteParams(segments=ROOM + U_TRAP, extra_clearance_m=extra,
                                          clearance_cost=0.0))
    route = make_route(p.route, p.r_inflated)
    assert route is not None
    return route


def test_u_trap_route_goal_leads_out_of_the_opening() -> None:
    route = _u_route()
    goal = np.array(U_GOAL)
    route.set_goal(goal)
    target = route.update(np.array(U_START[:2]))
    assert not target.is_goal
    # behind the robot, towards the opening at x = -1.5, never the straight-line goal
    assert target.point[0] < U_START[0] - 0.5
    assert abs(target.point[1]) < 1.0  # still inside the cup: the way out, not a wall
    # past the opening corner the route turns towards the goal side
    outside = route.update(np.array([-2.2, 1.6]))
    assert outside.changed and outside.point[0] > -1.5
    # once the goal is in sight the target is the goal itself (same array: exact latch)
    near = route.update(np.array([1.5, 1.8]))
    assert near.is_goal and near.point is goal


def test_u_trap_route_is_held_until_close_or_much_better() -> None:
    route = _u_route()
    route.set_goal(np.array(U_GOAL))
    first = route.update(np.array(U_START[:2]))
    again = route.update(np.array([U_START[0] - 0.05, 0.02]))  # a few cm on: same point
    assert not again.changed and again.point is first.point
    close = route.update(first.point + np.array([0.1, 0.0]))
    assert close.changed  # within advance_m of the held point: the next one


def test_a_robot_that_stays_put_sees_no_new_route_point() -> None:
    """Asked twice from the same place the route names the same point: near a way point,
    with no farther one in sight, it is chosen anew, not handed over (a "change" every scan
    would keep resetting the stall detector where robots jam: at the way point). Every
    place of the room 0.1 m apart; the near-a-way-point case must be among them."""
    route = _u_route()
    advance = RouteParams().advance_m
    near_way_point = 0
    for x in np.arange(-2.8, 2.81, 0.1):
        for y in np.arange(-2.3, 2.31, 0.1):
            route.set_goal(np.array(U_GOAL))
            position = np.array([x, y])
            first = route.update(position)
            again = route.update(position)
            assert not again.changed and np.array_equal(again.point, first.point), position
            near_way_point += (not first.is_goal
                               and math.dist(position, first.point) <= advance)
    assert near_way_point > 0


def test_route_length_to_go_is_the_route_and_shrinks_as_the_robot_follows_it() -> None:
    """to_go_m is the straight line to the route point plus the field's length from there:
    at least the straight distance to the goal, the straight distance once the goal is in
    sight, and it falls (by about each step) along the way, across hand-overs too."""
    route = _u_route()
    goal = np.array(U_GOAL)
    route.set_goal(goal)
    position = np.array(U_START[:2])
    last, handed_over = None, 0
    for _ in range(400):
        target = route.update(position)
        straight = math.dist(position, goal)
        assert target.to_go_m >= straight - 1e-9
        if target.is_goal:
            assert target.to_go_m == pytest.approx(straight)
            break
        if last is not None:
            handed_over += target.changed
            # a 2 cm step shortens the route by about 2 cm: never a jump (grid: 2 cells)
            assert target.to_go_m <= last + 2 * 0.05 + 1e-9
        last = target.to_go_m
        heading = target.point - position
        position = position + 0.02 * heading / np.linalg.norm(heading)
    assert target.is_goal and handed_over >= 1


def _drive(nav: Navigator, pose: np.ndarray, segments: list, circles: list, steps: int,
           beams: int = 180) -> tuple[np.ndarray, float, list]:
    """Closed loop at 100 Hz poses and 5 Hz scans (exact unicycle); returns the final pose,
    the smallest wall clearance of the body and every PlanResult."""
    angles = -np.pi + 2 * np.pi / beams * np.arange(beams)
    dt, per_scan = 0.01, 20
    min_clear, plans = np.inf, []
    for step in range(steps):
        if step % per_scan == 0:
            ranges = ray_cast(pose[:2], pose[2], angles, circles, segments, 8.0)
            plans.append(nav.on_scan(ScanInput(ranges, float(angles[0]), 2 * np.pi / beams),
                                     pose.copy(), step * dt))
        if nav.arrived(pose):
            break
        v, om = nav.on_pose(pose)
        if abs(om) > 1e-9:
            pose = pose + np.array([
                v / om * (np.sin(pose[2] + om * dt) - np.sin(pose[2])),
                -v / om * (np.cos(pose[2] + om * dt) - np.cos(pose[2])), om * dt])
        else:
            pose = pose + np.array([v * dt * np.cos(pose[2]), v * dt * np.sin(pose[2]), 0.0])
        min_clear = min(min_clear, clearance_to_world(pose[:2], circles, segments))
    return pose, min_clear, plans


def test_u_trap_closed_loop_arrives_with_the_route() -> None:
    p = NavigatorParams(route=RouteParams(segments=ROOM + U_TRAP))
    nav = Navigator(p)
    nav.set_goal(np.array(U_GOAL))
    pose, min_clear, _ = _drive(nav, np.array(U_START), ROOM + U_TRAP, [], 12_000)
    assert nav.arrived(pose), f"stopped at {pose}"
    assert min_clear > p.r_body


# -- (d) no map: today's navigator, bit for bit ----------------------------------------

OBSTACLES = [(0.0, 0.1, 0.3), (1.2, -0.6, 0.25)]


@pytest.mark.parametrize("route", [
    # no map, and not routing over the scans (with it, the circle on the straight line
    # would be routed round: tests/agent/test_route_observed.py)
    RouteParams(observe=False),
    RouteParams(enabled=False, segments=ROOM + U_TRAP),  # switched off
    # a convex room: the goal is always in sight on the map (its walls as obstacles off:
    # they would only add to what the scan shows)
    RouteParams(segments=ROOM, map_obstacles=False),
])
def test_without_a_useful_map_the_navigator_is_unchanged(route: RouteParams) -> None:
    reference = Navigator(NavigatorParams(route=RouteParams(enabled=False)))
    candidate = Navigator(NavigatorParams(route=route))
    goal = np.array([2.2, 0.7])
    drive_both_and_compare(reference, candidate, OBSTACLES, ROOM, goal, np.array([-2.0, -0.4, 0.3]))


# -- (e) Nav2 map files ----------------------------------------------------------------------

#: 4 x 3 pixels, top row first: 0 = black (occupied), 254 = free, 205 = unknown
PIXELS = np.array([[0, 254, 254, 205],
                   [254, 254, 0, 254],
                   [254, 205, 254, 0]], dtype=np.uint8)


def _write_map(tmp_path: Path, pixels: np.ndarray = PIXELS, *, negate: int = 0,
               yaml_extra: str = "", origin: str = "[-1.0, 2.0, 0.0]",
               header: bytes | None = None) -> Path:
    h, w = pixels.shape
    (tmp_path / "lab.pgm").write_bytes(
        (header if header is not None else f"P5\n# lab map\n{w} {h}\n255\n".encode())
        + pixels.tobytes())
    yaml = tmp_path / "lab.yaml"
    yaml.write_text(f"image: lab.pgm\nmode: trinary\nresolution: 0.5\norigin: {origin}\n"
                    f"negate: {negate}\noccupied_thresh: 0.65\nfree_thresh: 0.196  # Nav2\n"
                    + yaml_extra)
    return yaml


def test_map_file_cells_and_origin(tmp_path: Path) -> None:
    mf = load_map_file(_write_map(tmp_path))
    assert mf.origin == (-1.0, 2.0) and mf.resolution == 0.5
    # grid row 0 is the image's bottom row
    np.testing.assert_array_equal(mf.occupied, (PIXELS == 0)[::-1])
    np.testing.assert_array_equal(mf.unknown, (PIXELS == 205)[::-1])
    # the raw cells sit where the origin says: the top-left pixel covers x in [-1, -0.5),
    # y in [3, 3.5); the bottom-right one x in [0.5, 1), y in [2, 2.5)
    raw = OccupancyGrid(mf.occupied, mf.origin, mf.resolution)
    assert raw.cell_of(np.array([-0.9, 3.4])) == (2, 0) and raw.occupied[2, 0]
    assert raw.cell_of(np.array([0.9, 2.1])) == (0, 3) and raw.occupied[0, 3]
    assert not raw.occupied[raw.cell_of(np.array([-0.4, 3.4]))]
    assert raw.cell_of(np.array([-1.01, 2.5])) is None
    # below one cell of clearance, a cell is blocked when it touches an obstacle cell
    grid = build_grid(np.zeros((0, 4)), np.zeros((0, 3)), str(tmp_path / "lab.yaml"), 0.05,
                      0.0, 1e-3, allow_unknown=True)
    assert grid is not None and grid.origin == mf.origin and grid.resolution == 0.5
    padded = np.pad(mf.occupied, 1)
    touching = np.zeros_like(mf.occupied)
    for di, dj in np.ndindex(3, 3):
        touching |= padded[di:di + 3, dj:dj + 4]
    np.testing.assert_array_equal(grid.occupied, touching)


def test_map_file_negate_and_unknown_as_obstacle(tmp_path: Path) -> None:
    mf = load_map_file(_write_map(tmp_path, negate=1))
    # negated, occ = pixel / 255: above 0.65 (205 and 254) occupied, black free
    np.testing.assert_array_equal(mf.occupied, (PIXELS > 0.65 * 255)[::-1])
    np.testing.assert_array_equal(mf.unknown, np.zeros_like(mf.unknown))
    # Of PIXELS only the bottom-left pixel touches neither a black one nor (by default an
    # obstacle) the unknown pixel next to it
    args = (np.zeros((0, 4)), np.zeros((0, 3)), str(_write_map(tmp_path)), 0.05, 0.0, 0.01)
    strict, lenient = build_grid(*args, allow_unknown=False), build_grid(*args, allow_unknown=True)
    assert strict is not None and lenient is not None
    assert strict.occupied.all()
    assert np.argwhere(~lenient.occupied).tolist() == [[0, 0]]
    assert lenient.cell_of(np.array([-0.9, 2.1])) == (0, 0)


def test_map_file_ascii_pgm_and_png_read_alike(tmp_path: Path) -> None:
    binary = load_map_file(_write_map(tmp_path))
    h, w = PIXELS.shape
    (tmp_path / "ascii.pgm").write_text(
        f"P2\n{w} {h}\n255\n" + "\n".join(" ".join(map(str, r)) for r in PIXELS) + "\n")
    from PIL import Image

    Image.fromarray(PIXELS).save(tmp_path / "lab.png")
    for image in ("ascii.pgm", "lab.png"):
        yaml = tmp_path / f"{image}.yaml"
        yaml.write_text((tmp_path / "lab.yaml").read_text().replace("lab.pgm", image))
        other = load_map_file(yaml)
        np.testing.assert_array_equal(other.occupied, binary.occupied)
        np.testing.assert_array_equal(other.unknown, binary.unknown)


@pytest.mark.parametrize(("kind", "needle"), [
    ("missing_yaml", "cannot read map file"),
    ("missing_key", "missing 'resolution'"),
    ("bad_magic", "not a PGM"),
    ("truncated", "bytes of pixels"),
    ("missing_image", "cannot read image"),
    ("yaw", "yaw"),
    ("thresholds", "free_thresh"),
])
def test_bad_map_files_raise_invalid_params(tmp_path: Path, kind: str, needle: str) -> None:
    yaml = _write_map(tmp_path)
    if kind == "missing_yaml":
        yaml = tmp_path / "nope.yaml"
    elif kind == "missing_key":
        yaml.write_text(yaml.read_text().replace("resolution: 0.5\n", ""))
    elif kind == "bad_magic":
        _write_map(tmp_path, header=b"P6\n4 3\n255\n")
    elif kind == "truncated":
        (tmp_path / "lab.pgm").write_bytes(b"P5\n4 3\n255\n" + PIXELS.tobytes()[:7])
    elif kind == "missing_image":
        (tmp_path / "lab.pgm").unlink()
    elif kind == "yaw":
        _write_map(tmp_path, origin="[0.0, 0.0, 0.5]")
    else:
        yaml.write_text(yaml.read_text().replace("free_thresh: 0.196", "free_thresh: 0.9"))
    with pytest.raises(InvalidParamsError, match=needle):
        load_map_file(yaml)
    # loading the parameters already fails, naming the key and the file
    with pytest.raises(InvalidParamsError, match=r"route\.map_file") as err:
        params_from_mapping({"route": {"map_file": str(yaml)}})
    assert str(yaml.name) in str(err.value)


@pytest.mark.parametrize(("route", "key"), [
    ({"circles": [[0.0, 0.0, -0.2]]}, "route.circles"),
    ({"segments": [[1.0, 1.0, 1.0, 1.0]]}, "route.segments"),
    ({"segments": [[1.0, 2.0, 3.0]]}, "route.segments.0"),
    ({"resolution_m": 0.0}, "route.resolution_m"),
    ({"mapfile": "x.yaml"}, "route.mapfile"),
])
def test_bad_route_params_name_the_key(route: dict, key: str) -> None:
    with pytest.raises(InvalidParamsError, match=key.replace(".", r"\.")):
        params_from_mapping({"route": route})


# -- the launcher hands every agent the room's map ----------------------------------------

def test_launcher_passes_the_static_map_and_the_scenario_wins() -> None:
    scenario = load_scenario(scenario_path("doorway"))
    mapping = agent_params(scenario, scenario.robots[0])
    params = params_from_mapping(tomllib.loads(tomli_w.dumps(mapping)))  # as agents read it
    xmin, ymin, xmax, ymax = scenario.world.bounds
    want = {tuple(s) for s in scenario.world.segments().tolist()} | {
        (xmin, ymin, xmax, ymin), (xmax, ymin, xmax, ymax), (xmax, ymax, xmin, ymax),
        (xmin, ymax, xmin, ymin)}
    assert set(params.route.segments) == want and len(params.route.segments) == len(want)
    assert params.route.enabled and params.route.circles == []
    lobby = load_scenario(scenario_path("lobby"))
    lobby_route = params_from_mapping(agent_params(lobby, lobby.robots[0])).route
    assert sorted(lobby_route.circles) == sorted(map(tuple, lobby.world.circles().tolist()))
    # an [agent.route] table wins key by key
    tuned = scenario.model_copy(update={"agent": {"route": {"advance_m": 1.0}}})
    got = params_from_mapping(agent_params(tuned, tuned.robots[0])).route
    assert got.advance_m == 1.0 and set(got.segments) == want
    off = scenario.model_copy(update={"agent": {"route": {"enabled": False, "segments": []}}})
    got = params_from_mapping(agent_params(off, off.robots[0])).route
    assert not got.enabled and got.segments == []
    no_walls = scenario.model_copy(update={"world": scenario.world.model_copy(
        update={"walls": False})})
    got = params_from_mapping(agent_params(no_walls, no_walls.robots[0])).route
    assert set(got.segments) == {tuple(s) for s in scenario.world.segments().tolist()}
