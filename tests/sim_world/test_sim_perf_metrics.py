"""The array-based MetricsAccumulator against the metrics recomputed from the whole run.

The reference keeps every update (who was where, with which goal) and works each metric out
afterwards, robot by robot: arrival is the first sighting within tolerance of the goal then
in force; path length and curvature (Menger curvature over samples at least
CURVATURE_SAMPLE_M apart, weighted by arc length) run over the sightings up to it; the
minimum clearance runs over every update; a contact is new when it was not in contact at the
previous update (none carry over an update without any tracked robot). Runs have robots and
humans wandering with contacts, arrivals, goal changes, bodies leaving and coming back,
late-joining robots and a human sharing a robot's id (an obstacle only).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_world.errors import InvalidInputError, UnknownBodyError
from sim_world.geometry import disc_clearance_to_map, make_static_map
from sim_world.monitor.metrics import (
    CURVATURE_SAMPLE_M,
    STATIC,
    MetricsAccumulator,
    pairwise_clearance,
)


def _curvature(points: list[tuple[float, float]]) -> float:
    samples: list[tuple[float, float]] = []
    for p in points:
        if not samples or math.dist(p, samples[-1]) >= CURVATURE_SAMPLE_M:
            samples.append(p)
    num = den = 0.0
    for a, b, c in zip(samples, samples[1:], samples[2:], strict=False):
        ab, bc, ac = math.dist(a, b), math.dist(b, c), math.dist(a, c)
        cross = abs((b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0]))
        kappa = 2.0 * cross / (ab * bc * ac) if ac > 0.0 else 0.0
        num += kappa * 0.5 * (ab + bc)
        den += 0.5 * (ab + bc)
    return num / den if den else 0.0


def _replay(history: list[dict], robots: list[str]) -> tuple[dict, list[list[tuple]], list[bool]]:
    """Per-robot metrics, the new contacts of every update and all_reached after each."""
    out = {}
    arrival_step: dict[str, int | None] = {}
    for rid in robots:
        seen: list[tuple[float, float]] = []
        reached_at = None
        clear = math.inf
        for k, h in enumerate(history):
            if rid not in h["tracked"]:
                continue
            i = h["tracked"][rid]
            clear = min(clear, h["clear"][i])
            if reached_at is None:
                seen.append(tuple(h["pos"][i]))
                goal, tol = h["goals"][rid]
                if goal is not None and math.dist(seen[-1], goal) <= tol:
                    reached_at, arrival_step[rid] = h["t"], k
        arrival_step.setdefault(rid, None)
        out[rid] = {"reached": reached_at is not None, "time_to_goal_s": reached_at,
                    "path_length_m": sum(math.dist(a, b) for a, b in itertools.pairwise(seen)),
                    "mean_curvature": _curvature(seen),
                    "min_clearance_m": clear if math.isfinite(clear) else None}
    new_contacts, all_reached, active = [], [], set()
    for k, h in enumerate(history):
        now = {}
        for rid, i in h["tracked"].items():
            v = h["vel"]
            if h["static"][i] < 0.0:
                now[(rid, STATIC)] = math.hypot(*v[i])
            for j, other in enumerate(h["ids"]):
                if j != i and h["pair"][i][j] < 0.0:
                    tracked_j = h["kinds"][j] == "robot" and other in h["tracked"]
                    key = tuple(sorted((rid, other))) if tracked_j else (rid, other)
                    now[key] = math.hypot(v[i][0] - v[j][0], v[i][1] - v[j][1])
        new_contacts.append(sorted((h["t"], a, b, s) for (a, b), s in now.items()
                                   if (a, b) not in active))
        active = set(now) if h["tracked"] else set()
        joined = [r for r in robots if r in h["joined"]]
        all_reached.append(bool(joined) and all(arrival_step[r] is not None
                                                and arrival_step[r] <= k for r in joined))
    return out, new_contacts, all_reached


def _run(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n_rob, n_hum = int(rng.integers(1, 7)), int(rng.integers(0, 3))
    ids = [f"r{i}" for i in range(n_rob)] + [f"h{i}" for i in range(n_hum)]
    if n_hum and rng.random() < 0.3:
        ids[-1] = "r0"  # a human sharing a robot's id is an obstacle only
    kinds = ["robot"] * n_rob + ["human"] * n_hum
    radii = rng.uniform(0.05, 0.3, len(ids))
    starters = max(1, n_rob - int(rng.integers(0, 2)))  # sometimes one robot joins late
    goals = rng.uniform(-1.0, 1.0, (starters, 2))
    tol = rng.uniform(0.05, 0.4, starters)
    goal_now = {ids[i]: (tuple(goals[i]), float(tol[i])) for i in range(starters)}
    if rng.random() < 0.3:
        goals[0] = np.nan  # no goal yet
        goal_now[ids[0]] = (None, float(tol[0]))
    acc = MetricsAccumulator(ids[:starters], goals, tol, "s", seed)
    smap = make_static_map((-2, -2, 2, 2), bool(rng.integers(0, 2)), [(0.5, 0.5, 0.2)],
                           [(-1.0, 0.0, -1.0, 1.0)])
    pos = rng.uniform(-1.5, 1.5, (len(ids), 2))
    step = float(rng.choice([0.003, 0.02, 0.1]))  # below and above the curvature spacing
    present = np.ones(len(ids), dtype=bool)
    history, got_new, got_all = [], [], []
    for k in range(int(rng.integers(20, 120))):
        if k == 10 and starters < n_rob:
            acc.add_robot(ids[n_rob - 1], (0.0, 0.0), 0.3)
            goal_now[ids[n_rob - 1]] = ((0.0, 0.0), 0.3)
        if rng.random() < 0.05:
            rid = ids[int(rng.integers(0, starters))]
            goal = None if rng.random() < 0.2 else tuple(rng.uniform(-1.0, 1.0, 2))
            acc.set_goal(rid, goal, 0.2)
            goal_now[rid] = (goal, 0.2)
        if rng.random() < 0.1:
            present[int(rng.integers(0, len(ids)))] ^= True
        vel = rng.normal(0.0, 1.0, pos.shape)
        pos = np.clip(pos + step * vel, -1.9, 1.9)
        if rng.random() < 0.1:  # pile two bodies onto each other
            i, j = rng.integers(0, len(ids), 2)
            pos[i] = pos[j] + 0.01
        sel = np.flatnonzero(present)
        sid, skind = [ids[i] for i in sel], [kinds[i] for i in sel]
        new = acc.update(0.1 * k, sid, skind, pos[sel], vel[sel], radii[sel], smap)
        got_new.append(sorted((e.t, e.a, e.b, e.relative_speed) for e in new))
        got_all.append(acc.all_reached())
        pair = pairwise_clearance(pos[sel], radii[sel])
        static = disc_clearance_to_map(pos[sel], radii[sel], smap)
        tracked = {rid: i for i, (rid, kind) in enumerate(zip(sid, skind, strict=True))
                   if kind == "robot" and rid in goal_now}
        history.append({"t": 0.1 * k, "ids": sid, "kinds": skind, "pos": pos[sel].tolist(),
                        "vel": vel[sel].tolist(), "tracked": tracked, "goals": dict(goal_now),
                        "joined": set(goal_now), "pair": pair.tolist(), "static": static.tolist(),
                        "clear": [min(min(pair[i]), static[i]) for i in range(len(sid))]})
    want, want_new, want_all = _replay(history, acc.robot_ids)
    assert got_all == want_all
    assert len(got_new) == len(want_new)
    for g, w in zip(got_new, want_new, strict=True):
        assert [e[:3] for e in g] == [e[:3] for e in w]
        assert np.allclose([e[3] for e in g], [e[3] for e in w], rtol=1e-12, atol=0.0)
    doc = acc.to_dict({"p": 1}, {"m": 2})
    assert acc.robot_ids == list(want)
    for rid, w in want.items():
        g = doc["robots"][rid]
        for key in ("reached", "time_to_goal_s", "min_clearance_m"):
            assert g[key] == w[key], (rid, key)
        for key in ("path_length_m", "mean_curvature"):
            assert math.isclose(g[key], w[key], rel_tol=1e-12, abs_tol=1e-12), (rid, key)
    events = [e for step_events in want_new for e in step_events]
    times = [w["time_to_goal_s"] for w in want.values()]
    all_in = all(x is not None for x in times)
    clearances = [w["min_clearance_m"] for w in want.values() if w["min_clearance_m"] is not None]
    assert doc["success"] == (all_in and not events)
    assert doc["makespan_s"] == (max(times) if all_in else None)
    assert doc["n_collisions"] == len(events)
    assert doc["min_clearance_m"] == (min(clearances) if clearances else None)
    assert (doc["scenario"], doc["seed"], doc["planner"], doc["messages"]) == ("s", seed,
                                                                                {"p": 1},
                                                                                {"m": 2})


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_array_accumulator_equals_the_replayed_run(seed: int) -> None:
    _run(seed)


def test_errors() -> None:
    m = MetricsAccumulator(["r1"], np.zeros((1, 2)), np.array([0.1]), "s", 0)
    for bad in (lambda: m.add_robot("r1", None, 0.1),
                lambda: m.set_goal("r1", (math.nan, 0.0), 0.1),
                lambda: m.set_goal("r1", (0.0, 0.0), 0.0)):
        try:
            bad()
        except InvalidInputError:
            pass
        else:
            raise AssertionError("expected InvalidInputError")
    try:
        m.set_goal("nobody", None, 0.1)
    except UnknownBodyError:
        pass
    else:
        raise AssertionError("expected UnknownBodyError")
