"""The in-place physics step against exact arc integration, and the metrics' skipped
clearances against computing every clearance at every update.

* ``unicycle_step`` moves along the chord of the arc; the reference integrates constant
  (v, omega) in closed form (``x + v/omega (sin(th + omega dt) - sin th)``, a straight line
  for omega = 0), and the yaw is :func:`schemas.angles.wrap_angle` of ``yaw + omega dt``,
  bit for bit.
* The metrics skip clearances that provably cannot lower a running minimum or be negative;
  the reference here computes ``pairwise_clearance`` and ``disc_clearance_to_map`` for every
  body at every update, on walks that approach, touch and separate (including from far
  apart, where the skipping happens).
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from schemas.angles import wrap_angle
from sim_world.geometry import disc_clearance_to_map, make_static_map, pairwise_clearance
from sim_world.monitor.metrics import MetricsAccumulator
from sim_world.physics import unicycle_step


def _arc(x: float, y: float, th: float, v: float, w: float, dt: float) -> tuple[float, float]:
    """Position after dt of constant (v, w) from (x, y, th), integrated in closed form."""
    a = w * dt
    if abs(a) < 1e-4:  # v dt (1 - a^2 / 24) along th + a / 2: the series, error ~ a^4
        chord = v * dt * (1.0 - a * a / 24.0)
        return x + chord * math.cos(th + 0.5 * a), y + chord * math.sin(th + 0.5 * a)
    return x + v / w * (math.sin(th + a) - math.sin(th)), y - v / w * (math.cos(th + a)
                                                                       - math.cos(th))


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a).view(np.int64)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 70), st.sampled_from([0.0, 0.001, 0.01, 0.1]))
def test_unicycle_step_is_the_exact_arc(seed: int, k: int, dt: float) -> None:
    rng = np.random.default_rng(seed)
    state = np.column_stack([rng.normal(0, 10, (k, 2)), rng.uniform(-4, 4, k)])
    cmd = np.column_stack([rng.normal(0, 1, k), rng.choice([0.0, -0.0, 1e-300, 3.0], k)
                           * rng.normal(0, 1, k)])
    cmd[rng.random(k) < 0.2, 1] = 0.0
    got = unicycle_step(state, cmd, dt)
    assert np.array_equal(_bits(got[:, 2]), _bits(wrap_angle(state[:, 2] + cmd[:, 1] * dt)))
    want = np.array([_arc(*s[:3], *u, dt) for s, u in zip(state.tolist(), cmd.tolist(),
                                                          strict=True)])
    np.testing.assert_allclose(got[:, :2], want, rtol=0.0, atol=1e-12)
    assert np.all(got[:, 2] > -math.pi) and np.all(got[:, 2] <= math.pi)


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 6), st.integers(0, 3), st.booleans())
def test_skipped_clearances_change_nothing(seed: int, n_robots: int, n_humans: int,
                                           walls: bool) -> None:
    """Bodies drift from far apart into contact and out again: every running minimum (bits),
    every contact and the whole metrics document equal computing everything every update."""
    rng = np.random.default_rng(seed)
    smap = make_static_map((0.0, 0.0, 20.0, 20.0), walls, [(10.0, 10.0, 1.0)],
                           [(2.0, 15.0, 6.0, 15.0)])
    k = n_robots + n_humans
    ids = tuple(f"b{i}" for i in range(k))
    kinds = tuple("robot" if i < n_robots else "human" for i in range(k))
    radii = rng.uniform(0.1, 0.5, k)
    radii.setflags(write=False)  # as the world passes them: trusted by identity
    acc = MetricsAccumulator(ids[:n_robots], rng.uniform(2, 18, (n_robots, 2)),
                             np.full(n_robots, 0.05), "t", 0)
    pos = rng.uniform(1.0, 19.0, (k, 2))
    target = rng.uniform(1.0, 19.0, (k, 2))
    ref_min = np.full(n_robots, np.inf)
    ref_active: set[tuple[str, str]] = set()
    for step in range(400):
        if step % 50 == 0:  # new targets: gather, then spread again
            target = (np.full((k, 2), 10.0) + rng.normal(0, 1.5, (k, 2)) if step % 100 == 0
                      else rng.uniform(1.0, 19.0, (k, 2)))
        vel = (target - pos) * rng.uniform(0.0, 0.1, (k, 1))
        pos = pos + vel
        t = 0.01 * step
        new = acc.update(t, ids, kinds, pos, vel, radii, smap)
        pair = pairwise_clearance(pos, radii)[:n_robots]
        static = disc_clearance_to_map(pos, radii, smap)[:n_robots]
        ref_min = np.minimum(ref_min, np.minimum(pair.min(axis=1), static))
        now = {(ids[i], "static") for i in range(n_robots) if static[i] < 0.0}
        for i, j in zip(*np.nonzero(pair < 0.0), strict=True):
            if j >= n_robots or i < j:
                now.add((ids[i], ids[j]))
        assert {(e.a, e.b) for e in new} == now - ref_active
        ref_active = now
        robots = acc.to_dict({}, {})["robots"]
        got = np.array([robots[rid]["min_clearance_m"] if robots[rid]["min_clearance_m"]
                        is not None else np.inf for rid in ids[:n_robots]])
        assert np.array_equal(_bits(got), _bits(ref_min)), step
