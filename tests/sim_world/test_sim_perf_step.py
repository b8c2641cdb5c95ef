"""The cheaper physics step against what it replaced, bit for bit.

* ``_old_unicycle`` is the previous ``unicycle_step`` body verbatim; the in-place kernel must
  give the same bits (same operations, reordered only where IEEE operations commute).
* The metrics skip clearances that provably cannot lower a running minimum or be negative;
  the reference here computes ``pairwise_clearance`` and ``disc_clearance_to_map`` for every
  body at every update, as the accumulator did before, on walks that approach, touch and
  separate (including from far apart, where the skipping happens).
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_world.geometry import disc_clearance_to_map, make_static_map, pairwise_clearance
from sim_world.monitor.metrics import MetricsAccumulator
from sim_world.physics import unicycle_kernel, unicycle_step, wrap_angle

_EPS = float(np.finfo(np.float64).eps)


def _old_unicycle(state: np.ndarray, command: np.ndarray, dt: float) -> np.ndarray:
    s, u = state, command
    v, w = u[:, 0], u[:, 1]
    half = 0.5 * w * dt
    y = np.where(half == 0.0, _EPS, half)
    chord = v * dt * (np.sin(y) / y)
    heading = s[:, 2] + half
    out = np.empty_like(s)
    out[:, 0] = s[:, 0] + chord * np.cos(heading)
    out[:, 1] = s[:, 1] + chord * np.sin(heading)
    out[:, 2] = wrap_angle(s[:, 2] + w * dt)
    return out


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a).view(np.int64)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 70), st.sampled_from([0.0, 0.001, 0.01, 0.1]))
def test_unicycle_kernel_is_the_old_step_bit_for_bit(seed: int, k: int, dt: float) -> None:
    rng = np.random.default_rng(seed)
    state = np.column_stack([rng.normal(0, 10, (k, 2)), rng.uniform(-4, 4, k)])
    cmd = np.column_stack([rng.normal(0, 1, k), rng.choice([0.0, -0.0, 1e-300, 3.0], k)
                           * rng.normal(0, 1, k)])
    cmd[rng.random(k) < 0.2, 1] = 0.0
    old = _old_unicycle(state, cmd, dt)
    assert np.array_equal(_bits(unicycle_step(state, cmd, dt)), _bits(old))
    assert np.array_equal(_bits(unicycle_kernel(state, cmd[:, 0].copy(), cmd[:, 1].copy(), dt)),
                          _bits(old))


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
