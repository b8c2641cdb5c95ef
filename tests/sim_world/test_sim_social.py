"""Social force model: forces against brute force, and the behaviour it must produce."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from sim_world.errors import InvalidInputError, WorldConfigError
from sim_world.geometry import make_static_map
from sim_world.people.social import (
    Discs,
    SocialForceParams,
    make_social_force,
    social_accelerations,
)

P = SocialForceParams()
NO_MAP = make_static_map((-20, -20, 20, 20), False, [], [])


def alone(pos, vel, r=0.25) -> Discs:
    return Discs(np.array([pos], float), np.array([vel], float), np.array([r]))


def wall_potential(point, smap, r) -> tuple[float, float]:
    """Helbing & Molnar's U0 exp(-d/R) summed over obstacles, d the distance from the centre
    found by dense sampling of every segment and circle (no closed form); and the smallest
    surface distance d - r."""
    total, nearest = 0.0, math.inf
    s = np.linspace(0.0, 1.0, 20001)
    for x1, y1, x2, y2 in smap.segments:
        pts = np.column_stack([x1 + s * (x2 - x1), y1 + s * (y2 - y1)])
        d = np.min(np.hypot(pts[:, 0] - point[0], pts[:, 1] - point[1]))
        total += P.wall_u0 * math.exp(-d / P.wall_r)
        nearest = min(nearest, d - r)
    a = np.linspace(0.0, 2 * np.pi, 20001)
    for cx, cy, cr in smap.circles:
        d = np.min(np.hypot(cx + cr * np.cos(a) - point[0], cy + cr * np.sin(a) - point[1]))
        total += P.wall_u0 * math.exp(-d / P.wall_r)
        nearest = min(nearest, d - r)
    return total, nearest


@settings(max_examples=40, deadline=None)
@given(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5))
def test_wall_force_is_minus_the_gradient_of_the_sampled_potential(x, y):
    smap = make_static_map((-2, -2, 2, 2), True, [(0.8, -0.9, 0.3)], [(-1.0, 1.2, 0.5, 0.4)])
    r = 0.2
    here = alone((x, y), (0, 0), r)
    assume(wall_potential((x, y), smap, r)[1] > 0.01)  # not touching: no contact force
    # (inside the circle obstacle counts as touching: sampled d is the distance to its rim)
    assume(math.hypot(x - 0.8, y + 0.9) > 0.3)
    # the force without goal: desired speed 0 and at rest -> only the obstacle terms
    f = social_accelerations(P, here, np.array([[x, y]]), np.zeros(1), Discs.empty(), smap)[0]
    h = 1e-4
    def u(px: float, py: float) -> float:
        return wall_potential((px, py), smap, r)[0]

    gx = (u(x + h, y) - u(x - h, y)) / (2 * h)
    gy = (u(x, y + h) - u(x, y - h)) / (2 * h)
    scale = max(1.0, math.hypot(gx, gy))
    assert f[0] == pytest.approx(-gx, abs=2e-3 * scale)
    assert f[1] == pytest.approx(-gy, abs=2e-3 * scale)


def moussaid_pair(pi, vi, ri, pj, vj, rj) -> tuple[float, float]:
    """Moussaid et al. 2009 Eq. 2-4 for one pair, in scalar math, plus body contact."""
    dx, dy = pj[0] - pi[0], pj[1] - pi[1]
    dist = math.hypot(dx, dy)
    ex, ey = dx / dist, dy / dist
    gap = dist - ri - rj
    bx, by = P.lam * (vi[0] - vj[0]) + ex, P.lam * (vi[1] - vj[1]) + ey
    size = math.hypot(bx, by)
    tx, ty = bx / size, by / size
    theta = math.atan2(tx * ey - ty * ex, tx * ex + ty * ey)  # signed angle from t to e
    b = P.gamma * size
    k = 1.0 if theta >= 0 else -1.0
    f_v = -P.a * math.exp(-max(gap, 0) / b - (P.n_prime * b * theta) ** 2)
    f_a = -P.a * k * math.exp(-max(gap, 0) / b - (P.n * b * theta) ** 2)
    fx = f_v * tx + f_a * (-ty) - P.contact_k * max(-gap, 0) * ex
    fy = f_v * ty + f_a * tx - P.contact_k * max(-gap, 0) * ey
    return fx, fy


@settings(max_examples=100, deadline=None)
@given(st.lists(st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-1.3, 1.3),
                          st.floats(-1.3, 1.3)), min_size=2, max_size=6),
       st.floats(-3, 3), st.floats(-3, 3))
def test_people_and_robot_forces_equal_the_per_pair_formula(rows, rx, ry):
    pos = np.array([r[:2] for r in rows])
    vel = np.array([r[2:] for r in rows])
    rad = np.full(len(rows), 0.25)
    robot = Discs(np.array([[rx, ry]]), np.array([[0.2, 0.0]]), np.array([0.105]))
    allpos = np.vstack([pos, robot.positions])
    gaps = np.hypot(*(allpos[:, None] - allpos[None]).transpose(2, 0, 1))
    assume(np.all(gaps[np.triu_indices(len(allpos), 1)] > 1e-3))
    goals = pos.copy()  # at the goal and desired speed 0: the goal term is -v / tau
    got = social_accelerations(P, Discs(pos, vel, rad), goals, np.zeros(len(rows)), robot,
                               NO_MAP)
    for i in range(len(rows)):
        fx, fy = -vel[i, 0] / P.tau, -vel[i, 1] / P.tau
        others = [(pos[j], vel[j], 0.25) for j in range(len(rows)) if j != i]
        others.append((robot.positions[0], robot.velocities[0], 0.105))
        for pj, vj, rj in others:
            gx, gy = moussaid_pair(pos[i], vel[i], 0.25, pj, vj, rj)
            fx, fy = fx + gx, fy + gy
        assert got[i] == pytest.approx([fx, fy], rel=1e-9, abs=1e-9)


def test_head_on_pair_brakes_and_steps_right():
    people = Discs(np.array([[0.0, 0.0], [2.0, 0.0]]), np.array([[1.0, 0.0], [-1.0, 0.0]]),
                   np.full(2, 0.25))
    f = social_accelerations(P, people, np.array([[5.0, 0.0], [-3.0, 0.0]]), np.full(2, 1.0),
                             Discs.empty(), NO_MAP)
    assert f[0, 0] < 0 and f[0, 1] < 0  # i walks +x: brakes, pushed to its right (-y)
    assert f[1, 0] > 0 and f[1, 1] > 0  # j walks -x: its right is +y
    far = Discs(np.array([[0.0, 0.0], [30.0, 0.0]]), np.zeros((2, 2)), np.full(2, 0.25))
    f_far = social_accelerations(P, far, far.positions, np.zeros(2), Discs.empty(), NO_MAP)
    assert np.all(np.abs(f_far) < 1e-12)


def test_free_walker_relaxes_to_its_desired_speed_like_the_closed_form():
    """dv/dt = (v0 - v) / tau from rest: v(t) = v0 (1 - exp(-t / tau)); semi-implicit Euler
    at dt = 1 ms is within O(dt)."""
    step = make_social_force()
    v0, dt = 1.2, 0.001
    people = alone((0.0, 0.0), (0.0, 0.0))
    for k in range(1, 1501):
        pos, vel = step(people, np.array([[100.0, 0.0]]), np.array([v0]), np.array([2.0]),
                        Discs.empty(), NO_MAP, dt)
        people = Discs(pos, vel, people.radii)
        if k % 500 == 0:
            t = k * dt
            assert vel[0, 0] == pytest.approx(v0 * (1 - math.exp(-t / P.tau)), abs=3e-3)
            assert vel[0, 1] == 0.0


def test_speed_capped_and_final_goal_reached_at_rest():
    step = make_social_force()
    people = alone((0.0, 0.0), (0.0, 0.0))
    top = 0.0
    for _ in range(1500):
        pos, vel = step(people, np.array([[4.0, 3.0]]), np.array([1.0]), np.array([0.8]),
                        Discs.empty(), NO_MAP, 0.01)
        people = Discs(pos, vel, people.radii)
        top = max(top, float(np.hypot(*vel[0])))
    assert top == pytest.approx(0.8)  # the sim's limit, below 1.3 v0
    assert pos[0] == pytest.approx([4.0, 3.0], abs=0.02) and np.hypot(*vel[0]) < 0.02


def test_person_walks_around_a_standing_robot():
    step = make_social_force()
    people = alone((-3.0, 0.02), (0.0, 0.0))
    robot = Discs(np.array([[0.0, 0.0]]), np.zeros((1, 2)), np.array([0.105]))
    closest = np.inf
    for _ in range(1000):
        pos, vel = step(people, np.array([[3.0, 0.0]]), np.array([1.0]), np.array([1.2]),
                        robot, NO_MAP, 0.01)
        people = Discs(pos, vel, people.radii)
        closest = min(closest, float(np.hypot(*pos[0])) - 0.25 - 0.105)
    assert closest > 0.05 and pos[0, 0] > 2.5


def test_bad_parameters_and_inputs_are_refused():
    with pytest.raises(WorldConfigError, match="tau"):
        make_social_force(SocialForceParams(tau=0.0))
    with pytest.raises(WorldConfigError, match="max_speed_factor"):
        make_social_force(SocialForceParams(max_speed_factor=0.5))
    step = make_social_force()
    with pytest.raises(InvalidInputError):
        step(alone((0, 0), (0, 0)), np.zeros((2, 2)), np.ones(1), np.ones(1), Discs.empty(),
             NO_MAP, 0.01)
    with pytest.raises(InvalidInputError):
        step(alone((0, 0), (math.nan, 0)), np.zeros((1, 2)), np.ones(1), np.ones(1),
             Discs.empty(), NO_MAP, 0.01)
    with pytest.raises(InvalidInputError):
        step(alone((0, 0), (0, 0)), np.zeros((1, 2)), np.ones(1), np.ones(1), Discs.empty(),
             NO_MAP, 0.0)
