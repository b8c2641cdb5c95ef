"""Clearance, collision bookkeeping, curvature, path length and the metrics.json document."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_world.geometry import make_static_map
from sim_world.monitor.metrics import MetricsAccumulator, pairwise_clearance

OPEN = make_static_map((-50, -50, 50, 50), False, [], [])


def acc(ids=("r1",), goals=((100.0, 100.0),), tol=0.05) -> MetricsAccumulator:
    return MetricsAccumulator(list(ids), np.array(goals, float), np.full(len(ids), tol), "s", 3)


def feed(m: MetricsAccumulator, path: np.ndarray, rid: str = "r1", dt: float = 0.1) -> None:
    for k, p in enumerate(path):
        m.update(k * dt, [rid], ["robot"], p[None, :], np.zeros((1, 2)), np.array([0.1]), OPEN)


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_pairwise_clearance_is_gap_between_outlines(seed: int):
    rng = np.random.default_rng(seed)
    pos = rng.uniform(-2, 2, (4, 2))
    radii = rng.uniform(0.05, 0.4, 4)
    got = pairwise_clearance(pos, radii)
    assert np.all(np.isinf(np.diag(got)))
    assert np.array_equal(got, got.T)
    a = np.linspace(0, 2 * math.pi, 800, endpoint=False)
    ring = np.column_stack([np.cos(a), np.sin(a)])
    for i in range(4):
        for j in range(i + 1, 4):
            if math.dist(pos[i], pos[j]) < radii[i] + radii[j]:
                assert got[i, j] < 0.0
                continue
            pi_, pj = pos[i] + radii[i] * ring, pos[j] + radii[j] * ring
            d = np.hypot(pi_[:, None, 0] - pj[None, :, 0], pi_[:, None, 1] - pj[None, :, 1])
            # sampling can only overestimate the gap, by well under a millimetre here
            assert got[i, j] <= d.min() + 1e-12
            assert got[i, j] >= d.min() - 1e-3


def test_collision_recorded_once_per_contact():
    m = acc(ids=("r1", "r2"), goals=((9, 9), (9, 9)))
    radii = np.array([0.1, 0.1])
    events = []
    # gap goes: apart, touching for 3 steps, apart, touching again
    gaps = [0.5, 0.1, -0.01, -0.05, -0.02, 0.01, 0.3, -0.03, 0.2]
    for k, g in enumerate(gaps):
        pos = np.array([[0.0, 0.0], [0.2 + g, 0.0]])
        vel = np.array([[0.3, 0.0], [-0.1, 0.0]])
        events += m.update(k * 0.5, ["r1", "r2"], ["robot", "robot"], pos, vel, radii, OPEN)
    assert [(e.t, e.a, e.b) for e in events] == [(1.0, "r1", "r2"), (3.5, "r1", "r2")]
    assert events[0].relative_speed == pytest.approx(0.4)
    d = m.to_dict({}, {})
    assert d["n_collisions"] == 2 and not d["success"]
    assert d["min_clearance_m"] == pytest.approx(-0.05)


def test_robot_human_and_static_contacts_count_human_human_not():
    smap = make_static_map((-5, -5, 5, 5), False, [(3.0, 0.0, 0.5)], [])
    m = acc()
    ids, kinds = ["r1", "h1", "h2"], ["robot", "human", "human"]
    radii = np.array([0.1, 0.2, 0.2])
    # the humans overlap each other all along; the robot meets h1, then the circle
    path = [(-2.0, 0.0), (-1.0, 0.0), (2.45, 0.0), (2.41, 0.0), (0.0, 3.0)]
    events = []
    for k, p in enumerate(path):
        pos = np.array([p, (-1.2, 0.0), (-1.25, 0.05)])
        vel = np.array([[1.0, 0.0], [0.0, 0.5], [0.0, 0.0]])
        events += m.update(float(k), ids, kinds, pos, vel, radii, smap)
    assert [(e.t, e.a, e.b) for e in events] == [
        (1.0, "r1", "h1"),
        (1.0, "r1", "h2"),
        (2.0, "r1", "static"),
    ]
    assert events[0].relative_speed == pytest.approx(math.hypot(1.0, 0.5))
    assert events[2].relative_speed == pytest.approx(1.0)


def test_contact_with_a_removed_body_ends():
    m = acc(ids=("r1",))
    radii = np.array([0.1, 0.1])
    touching = np.array([[0.0, 0.0], [0.15, 0.0]])
    ev = m.update(0.0, ["r1", "h1"], ["robot", "human"], touching, np.zeros((2, 2)), radii, OPEN)
    assert len(ev) == 1
    m.update(1.0, ["r1"], ["robot"], touching[:1], np.zeros((1, 2)), radii[:1], OPEN)
    ev = m.update(2.0, ["r1", "h1"], ["robot", "human"], touching, np.zeros((2, 2)), radii, OPEN)
    assert len(ev) == 1  # it left and came back: a new contact


@pytest.mark.parametrize("rho", [0.3, 1.0, 2.5])
def test_curvature_of_sampled_circle(rho: float):
    # 1 mm per update: far finer than the 1 cm curvature sampling
    n = int(2 * math.pi * rho / 1e-3)
    a = np.linspace(0, 2 * math.pi, n)
    m = acc()
    feed(m, np.column_stack([rho * np.cos(a), rho * np.sin(a)]))
    r = m.to_dict({}, {})["robots"]["r1"]
    assert r["mean_curvature"] == pytest.approx(1.0 / rho, rel=1e-3)
    assert r["path_length_m"] == pytest.approx(2 * math.pi * rho, rel=1e-6)


def test_curvature_ignores_sub_centimetre_jitter():
    rng = np.random.default_rng(0)
    x = np.arange(0, 3.0, 1e-3)
    jitter = rng.normal(0.0, 2e-4, x.size)  # 0.2 mm noise on a straight line
    m = acc()
    feed(m, np.column_stack([x, jitter]))
    # measured on raw 1 mm steps this noise would read as curvature of order 100 1/m
    assert m.to_dict({}, {})["robots"]["r1"]["mean_curvature"] < 5.0


def test_path_length_of_a_square_and_straight_line_curvature():
    side = np.linspace(0, 1, 101)
    sq = np.vstack(
        [
            np.column_stack([side, 0 * side]),
            np.column_stack([1 + 0 * side, side]),
            np.column_stack([1 - side, 1 + 0 * side]),
        ]
    )
    m = acc()
    feed(m, sq)
    assert m.to_dict({}, {})["robots"]["r1"]["path_length_m"] == pytest.approx(3.0)
    line = acc()
    feed(line, np.column_stack([side * 5, side * 2]))
    r = line.to_dict({}, {})["robots"]["r1"]
    assert r["mean_curvature"] == pytest.approx(0.0, abs=1e-9)
    assert r["path_length_m"] == pytest.approx(math.hypot(5, 2))


def test_arrival_success_makespan_and_document():
    m = MetricsAccumulator(
        ["r1", "r2"], np.array([[1.0, 0.0], [-1.0, 1.0]]), np.array([0.05, 0.2]), "swap", 9
    )
    radii = np.array([0.1, 0.1])
    for k in range(21):
        s = k / 10
        pos = np.array([[s, 0.0], [-1.0, s]])  # r2 arrives at 0.8 (tolerance 0.2)
        m.update(k * 0.5, ["r1", "r2"], ["robot", "robot"], pos, np.zeros((2, 2)), radii, OPEN)
    d = m.to_dict({"plans": 3}, {"rejected": 1})
    assert json.loads(json.dumps(d)) == d  # plain JSON, no inf/NaN
    assert list(d) == [
        "scenario",
        "seed",
        "success",
        "makespan_s",
        "n_collisions",
        "collisions",
        "min_clearance_m",
        "robots",
        "planner",
        "messages",
        "n_robot_at_fault_collisions",
        "n_human_at_fault_collisions",
        "humans",
    ]
    assert d["n_robot_at_fault_collisions"] == 0 and d["humans"] == {}
    assert d["scenario"] == "swap" and d["seed"] == 9
    assert d["success"] is True and d["n_collisions"] == 0 and d["collisions"] == []
    assert d["robots"]["r1"]["time_to_goal_s"] == pytest.approx(5.0)
    assert d["robots"]["r2"]["time_to_goal_s"] == pytest.approx(4.0)
    assert d["makespan_s"] == pytest.approx(5.0)
    # path stops at arrival: r2 arrived at 0.8 m although it drove on to 2 m
    assert d["robots"]["r2"]["path_length_m"] == pytest.approx(0.8)
    assert set(d["robots"]["r1"]) == {
        "reached",
        "time_to_goal_s",
        "path_length_m",
        "mean_curvature",
        "min_clearance_m",
    }
    assert d["planner"] == {"plans": 3} and d["messages"] == {"rejected": 1}
    assert d["min_clearance_m"] == pytest.approx(1.0 - 0.2)


def test_not_all_arrived():
    m = acc(ids=("r1", "r2"), goals=((1.0, 0.0), (9.0, 9.0)))
    pos = np.array([[1.0, 0.0], [0.0, 5.0]])
    m.update(2.0, ["r1", "r2"], ["robot", "robot"], pos, np.zeros((2, 2)), np.full(2, 0.1), OPEN)
    d = m.to_dict({}, {})
    assert d["success"] is False and d["makespan_s"] is None
    assert d["robots"]["r1"]["reached"] and not d["robots"]["r2"]["reached"]
    assert d["robots"]["r2"]["time_to_goal_s"] is None


def test_lone_robot_in_open_space_has_no_clearance_value():
    m = acc()
    feed(m, np.zeros((2, 2)))
    d = m.to_dict({}, {})
    assert d["min_clearance_m"] is None and d["robots"]["r1"]["min_clearance_m"] is None


def test_mean_curvature_is_averaged_over_path_length():
    # a quarter turn of radius 0.5 followed by a straight 2 m: kappa 2 over pi/4 m, 0 over 2 m
    a = np.linspace(0, math.pi / 2, 800)
    arc = np.column_stack([0.5 * np.sin(a), 0.5 - 0.5 * np.cos(a)])
    line = np.column_stack([np.full(2000, 0.5), 0.5 + np.linspace(0, 2, 2000)])
    m = acc()
    feed(m, np.vstack([arc, line]))
    expected = 2.0 * (math.pi / 4) / (math.pi / 4 + 2.0)
    assert m.to_dict({}, {})["robots"]["r1"]["mean_curvature"] == pytest.approx(expected, rel=0.02)
