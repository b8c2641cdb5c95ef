"""Fault of contacts (robot moving toward the person or not) and per-human records."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from sim_world.errors import InvalidInputError
from sim_world.geometry import make_static_map
from sim_world.monitor.blame import APPROACH_EPS, ContactLog, robot_at_fault
from sim_world.monitor.metrics import MetricsAccumulator

OPEN = make_static_map((-10, -10, 10, 10), False, [], [])
coord = st.floats(-5, 5, allow_nan=False)
speed = st.floats(-1.5, 1.5, allow_nan=False)


def rate_of_gap(pa, va, pb, vb, tau=1e-6) -> float:
    """-d/dt |pb(t) - pa(t)| at t = 0 by a forward difference (> 0: getting closer)."""
    now = math.dist(pa, pb)
    later = math.dist((pa[0] + va[0] * tau, pa[1] + va[1] * tau),
                      (pb[0] + vb[0] * tau, pb[1] + vb[1] * tau))
    return (now - later) / tau


@settings(max_examples=200, deadline=None)
@given(coord, coord, speed, speed, coord, coord, speed, speed)
def test_fault_matches_finite_differences_of_the_gap(x1, y1, u1, w1, x2, y2, u2, w2):
    pr, vr, po, vo = (x1, y1), (u1, w1), (x2, y2), (u2, w2)
    assume(math.dist(pr, po) > 0.05)
    toward = rate_of_gap(pr, vr, po, (0.0, 0.0))  # the robot's own motion only
    closing = rate_of_gap(pr, vr, po, vo)
    assume(abs(toward - APPROACH_EPS) > 1e-3 and abs(closing) > 1e-3)
    expected = toward > APPROACH_EPS and closing > 0.0
    got = robot_at_fault(np.array([pr]), np.array([vr]), np.array([po]), np.array([vo]))
    assert got.tolist() == [expected]


def test_fault_cases_by_hand():
    pr = np.zeros((4, 2))
    po = np.array([[1.0, 0.0]] * 4)
    vr = np.array([[0.2, 0.0], [0.0, 0.0], [-0.1, 0.0], [0.2, 0.0]])
    vo = np.array([[0.0, 0.0], [-1.0, 0.0], [-1.0, 0.0], [0.5, 0.0]])
    # drives in / stands while walked into / backs off / chases someone walking away faster
    assert robot_at_fault(pr, vr, po, vo).tolist() == [True, False, False, False]
    same = np.zeros((2, 2))
    assert robot_at_fault(same, np.array([[0.2, 0.0], [0.0, 0.0]]), same,
                          np.zeros((2, 2))).tolist() == [True, False]
    with pytest.raises(InvalidInputError):
        robot_at_fault(np.zeros((1, 2)), np.zeros((2, 2)), np.zeros((1, 2)), np.zeros((1, 2)))
    with pytest.raises(InvalidInputError):
        robot_at_fault(np.full((1, 2), np.nan), np.zeros((1, 2)), np.zeros((1, 2)),
                       np.zeros((1, 2)))


def test_metrics_split_contacts_by_fault():
    """A robot driving into a standing person, then a person walking into a standing robot,
    then a robot into a wall: 2 robot-at-fault, 1 human-at-fault."""
    smap = make_static_map((-10, -10, 10, 10), False, [], [(5.0, -1.0, 5.0, 1.0)])
    m = MetricsAccumulator(["r1"], np.array([[9.0, 9.0]]), np.array([0.05]), "f", 0)
    ids, kinds, radii = ["r1", "h1"], ["robot", "human"], np.array([0.1, 0.25])
    dt = 0.1
    # robot at 0.2 m/s toward h1 standing at x = 1: contact when x_r >= 0.65
    t = 0.0
    for k in range(40):
        xr = 0.2 * k * dt
        m.update(t, ids, kinds, np.array([[xr, 0.0], [1.0, 0.0]]),
                 np.array([[0.2, 0.0], [0.0, 0.0]]), radii, smap)
        t += dt
    # apart again, then h1 walks into the standing robot from above
    m.update(t, ids, kinds, np.array([[0.0, 0.0], [0.0, 2.0]]), np.zeros((2, 2)), radii, smap)
    for k in range(30):
        t += dt
        m.update(t, ids, kinds, np.array([[0.0, 0.0], [0.0, 2.0 - 0.1 * k]]),
                 np.array([[0.0, 0.0], [0.0, -1.0]]), radii, smap)
    # h1 gone; the robot drives into the wall at x = 5
    for k in range(60):
        t += dt
        m.update(t, ["r1"], ["robot"], np.array([[4.0 + 0.02 * k, 0.0]]),
                 np.array([[0.2, 0.0]]), radii[:1], smap)
    d = m.to_dict({}, {})
    assert d["n_collisions"] == 3
    assert d["n_robot_at_fault_collisions"] == 2 and d["n_human_at_fault_collisions"] == 1
    h1 = d["humans"]["h1"]
    assert h1["n_collisions"] == 2 and h1["n_robot_at_fault_collisions"] == 1
    assert h1["min_clearance_to_robots_m"] < 0.0


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_human_records_match_brute_force(seed):
    """Random walks of 2 robots and 3 people who leave and come back: path length (gaps not
    walked) and closest approach computed by plain loops."""
    rng = np.random.default_rng(seed)
    steps = 40
    pos = np.cumsum(rng.normal(0, 0.1, (steps, 5, 2)), axis=0)
    radii = np.array([0.1, 0.1, 0.25, 0.2, 0.3])
    ids = ["r1", "r2", "h1", "h2", "h3"]
    present = rng.random((steps, 5)) < 0.7
    present[:, :2] = True
    log = ContactLog()
    for k in range(steps):
        idx = np.flatnonzero(present[k])
        log.update(k * 0.5, [ids[i] for i in idx], ["robot" if i < 2 else "human" for i in idx],
                   pos[k, idx], np.zeros((idx.size, 2)), radii[idx], [])
    for j in (2, 3, 4):
        seen = np.flatnonzero(present[:, j])
        if seen.size == 0:
            assert ids[j] not in log.humans
            continue
        rec = log.humans[ids[j]].to_dict()
        walked = sum(math.dist(pos[k - 1, j], pos[k, j]) for k in range(1, steps)
                     if present[k - 1, j] and present[k, j])
        closest = min(math.dist(pos[k, j], pos[k, r]) - radii[j] - radii[r]
                      for k in seen for r in (0, 1))
        assert rec["path_length_m"] == pytest.approx(walked, rel=1e-9, abs=1e-12)
        assert rec["min_clearance_to_robots_m"] == pytest.approx(closest, rel=1e-9, abs=1e-12)
        assert rec["first_seen_s"] == seen[0] * 0.5 and rec["last_seen_s"] == seen[-1] * 0.5
