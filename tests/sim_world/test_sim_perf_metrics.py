"""The array-based MetricsAccumulator against the per-robot loop it replaced.

``_OldAccumulator`` below is the previous implementation verbatim (renamed), driven with
the same random runs: robots and humans wandering with contacts, arrivals, goal changes,
bodies leaving and coming back, late-joining robots. Every step's new collisions and the
final metrics.json document must be equal, float for float.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from sim_world.errors import InvalidInputError, UnknownBodyError
from sim_world.geometry import StaticMap, disc_clearance_to_map, make_static_map
from sim_world.monitor.metrics import (
    CURVATURE_SAMPLE_M,
    STATIC,
    CollisionEvent,
    MetricsAccumulator,
    pairwise_clearance,
)


@dataclass
class _RobotTrack:
    goal: np.ndarray | None
    tolerance: float
    last: np.ndarray | None = None  # last position seen (m)
    path_length: float = 0.0
    samples: list[np.ndarray] = field(default_factory=list)  # last two curvature samples
    curv_weighted: float = 0.0  # sum of kappa * arc length it stands for
    curv_weight: float = 0.0
    reached_at: float | None = None
    min_clearance: float = math.inf


class _OldAccumulator:
    """Accumulates per-robot metrics over a run; humans only count as obstacles.

    Path length and curvature stop accumulating at a robot's first arrival (they describe
    the path to the goal); clearance and collisions are tracked for the whole run.
    """

    def __init__(
        self,
        robot_ids: Sequence[str],
        goals: np.ndarray,
        goal_tolerances: np.ndarray,
        scenario_name: str,
        seed: int,
    ) -> None:
        g = np.asarray(goals, dtype=np.float64).reshape(-1, 2)
        tol = np.asarray(goal_tolerances, dtype=np.float64).reshape(-1)
        if g.shape[0] != len(robot_ids) or tol.shape[0] != len(robot_ids):
            raise InvalidInputError("need one goal and one tolerance per robot id")
        self.scenario_name = scenario_name
        self.seed = seed
        self._tracks: dict[str, _RobotTrack] = {}
        self._active: set[tuple[str, str]] = set()
        self._events: list[CollisionEvent] = []
        for rid, goal, t in zip(robot_ids, g, tol, strict=True):
            self.add_robot(rid, None if np.any(np.isnan(goal)) else (goal[0], goal[1]), float(t))

    def add_robot(self, robot_id: str, goal: tuple[float, float] | None, tolerance: float) -> None:
        """Start tracking a robot (a late joiner); ``goal`` None until one is set."""
        if robot_id in self._tracks:
            raise InvalidInputError(f"robot {robot_id!r} is already tracked")
        self._tracks[robot_id] = _RobotTrack(goal=None, tolerance=tolerance)
        self.set_goal(robot_id, goal, tolerance)

    def set_goal(self, robot_id: str, goal: tuple[float, float] | None, tolerance: float) -> None:
        """Set or replace a robot's goal; a new goal does not undo an earlier arrival."""
        track = self._tracks.get(robot_id)
        if track is None:
            raise UnknownBodyError(f"robot {robot_id!r} is not tracked")
        if not (math.isfinite(tolerance) and tolerance > 0.0):
            raise InvalidInputError(f"goal tolerance must be > 0, got {tolerance}")
        g = None if goal is None else np.asarray(goal, dtype=np.float64).reshape(2)
        if g is not None and not np.all(np.isfinite(g)):
            raise InvalidInputError(f"goal must be finite, got {goal!r}")
        track.goal = g
        track.tolerance = tolerance

    @property
    def robot_ids(self) -> list[str]:
        return list(self._tracks)

    def reached(self, robot_id: str) -> bool:
        return self._tracks[robot_id].reached_at is not None

    def all_reached(self) -> bool:
        """True when there is at least one robot and every robot has arrived."""
        return bool(self._tracks) and all(t.reached_at is not None for t in self._tracks.values())

    @property
    def collisions(self) -> list[CollisionEvent]:
        return list(self._events)

    def update(
        self,
        t: float,
        ids: Sequence[str],
        kinds: Sequence[str],
        positions: np.ndarray,
        velocities: np.ndarray,
        radii: np.ndarray,
        smap: StaticMap,
    ) -> list[CollisionEvent]:
        """Account one instant for every body present.

        ids, kinds ("robot" | "human"): (K,); positions, velocities: (K, 2) m, m/s; radii (K,) m.

        Returns the collisions that started at this instant.
        """
        p = np.asarray(positions, dtype=np.float64)
        v = np.asarray(velocities, dtype=np.float64)
        r = np.asarray(radii, dtype=np.float64).reshape(-1)
        k = len(ids)
        if p.shape != (k, 2) or v.shape != (k, 2) or r.shape != (k,) or len(kinds) != k:
            raise InvalidInputError("ids, kinds, positions, velocities and radii disagree in size")
        # only robots get metrics rows; a human sharing a robot's id is still just an obstacle
        tracked = np.array(
            [kind == "robot" and i in self._tracks for i, kind in zip(ids, kinds, strict=True)],
            dtype=bool,
        )
        for j in np.flatnonzero(tracked):
            self._advance_path(t, self._tracks[ids[j]], p[j])
        if not tracked.any():
            self._active = set()
            return []
        pair = pairwise_clearance(p, r)
        static = disc_clearance_to_map(p, r, smap)
        for j in np.flatnonzero(tracked):
            track = self._tracks[ids[j]]
            track.min_clearance = min(track.min_clearance, float(pair[j].min()), float(static[j]))
        return self._contacts(t, ids, tracked, pair, static, v)

    def _advance_path(self, t: float, track: _RobotTrack, pos: np.ndarray) -> None:
        if track.reached_at is None:
            if track.last is not None:
                track.path_length += float(np.hypot(*(pos - track.last)))
            self._sample_curvature(track, pos)
            if track.goal is not None and float(np.hypot(*(pos - track.goal))) <= track.tolerance:
                track.reached_at = t
        track.last = pos.copy()

    @staticmethod
    def _sample_curvature(track: _RobotTrack, pos: np.ndarray) -> None:
        if track.samples and float(np.hypot(*(pos - track.samples[-1]))) < CURVATURE_SAMPLE_M:
            return
        track.samples.append(pos.copy())
        if len(track.samples) < 3:
            return
        a, b, c = track.samples[-3:]
        ab, bc, ac = (float(np.hypot(*x)) for x in (b - a, c - b, c - a))
        cross = abs(float((b - a)[0] * (c - b)[1] - (b - a)[1] * (c - b)[0]))
        # Menger curvature 4*area/(|ab||bc||ca|); ac > 0 because ab, bc >= 1 cm unless folded
        kappa = 2.0 * cross / (ab * bc * ac) if ac > 0.0 else 0.0
        weight = 0.5 * (ab + bc)
        track.curv_weighted += kappa * weight
        track.curv_weight += weight
        del track.samples[:-2]

    def _contacts(
        self,
        t: float,
        ids: Sequence[str],
        tracked: np.ndarray,
        pair: np.ndarray,
        static: np.ndarray,
        v: np.ndarray,
    ) -> list[CollisionEvent]:
        now: set[tuple[str, str]] = set()
        new: list[CollisionEvent] = []
        k = len(ids)
        for i in np.flatnonzero(tracked):
            a = ids[i]
            if static[i] < 0.0:
                key = (a, STATIC)
                now.add(key)
                if key not in self._active:
                    new.append(CollisionEvent(t, a, STATIC, float(np.hypot(*v[i]))))
            for j in range(k):
                # robot-robot pairs once (i < j); robot-human pairs from the robot's side
                if j == i or (tracked[j] and j < i) or pair[i, j] >= 0.0:
                    continue
                key = (a, ids[j]) if not tracked[j] else tuple(sorted((a, ids[j])))
                now.add(key)
                if key not in self._active:
                    rel = float(np.hypot(*(v[i] - v[j])))
                    new.append(CollisionEvent(t, key[0], key[1], rel))
        # a pair that is not in contact now (separated or gone) may collide anew later
        self._active = now
        self._events.extend(new)
        return new

    def to_dict(self, planner: dict, messages: dict) -> dict:
        """The metrics.json document of DESIGN.md (infinite clearances become None)."""
        robots = {}
        for rid, tr in self._tracks.items():
            robots[rid] = {
                "reached": tr.reached_at is not None,
                "time_to_goal_s": tr.reached_at,
                "path_length_m": tr.path_length,
                "mean_curvature": tr.curv_weighted / tr.curv_weight if tr.curv_weight else 0.0,
                "min_clearance_m": _finite_or_none(tr.min_clearance),
            }
        times = [tr.reached_at for tr in self._tracks.values()]
        all_in = bool(times) and all(x is not None for x in times)
        overall = min((tr.min_clearance for tr in self._tracks.values()), default=math.inf)
        return {
            "scenario": self.scenario_name,
            "seed": self.seed,
            "success": all_in and not self._events,
            "makespan_s": max(x for x in times if x is not None) if all_in else None,
            "n_collisions": len(self._events),
            "collisions": [
                {"t": e.t, "a": e.a, "b": e.b, "relative_speed": e.relative_speed}
                for e in self._events
            ],
            "min_clearance_m": _finite_or_none(overall),
            "robots": robots,
            "planner": dict(planner),
            "messages": dict(messages),
        }


def _finite_or_none(x: float) -> float | None:
    return x if math.isfinite(x) else None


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
    if starters and rng.random() < 0.3:
        goals[0] = np.nan  # no goal yet
    tol = rng.uniform(0.05, 0.4, starters)
    args = (ids[:starters], goals, tol, "s", seed)
    old, new = _OldAccumulator(*args), MetricsAccumulator(*args)
    smap = make_static_map((-2, -2, 2, 2), bool(rng.integers(0, 2)), [(0.5, 0.5, 0.2)],
                           [(-1.0, 0.0, -1.0, 1.0)])
    pos = rng.uniform(-1.5, 1.5, (len(ids), 2))
    step = float(rng.choice([0.003, 0.02, 0.1]))  # below and above the curvature spacing
    present = np.ones(len(ids), dtype=bool)
    for k in range(int(rng.integers(20, 120))):
        if k == 10 and starters < n_rob:
            for m in (old, new):
                m.add_robot(ids[n_rob - 1], (0.0, 0.0), 0.3)
        if rng.random() < 0.05:
            rid = ids[int(rng.integers(0, starters))]
            goal = None if rng.random() < 0.2 else tuple(rng.uniform(-1.0, 1.0, 2))
            for m in (old, new):
                m.set_goal(rid, goal, 0.2)
        if rng.random() < 0.1:
            present[int(rng.integers(0, len(ids)))] ^= True
        vel = rng.normal(0.0, 1.0, pos.shape)
        pos = np.clip(pos + step * vel, -1.9, 1.9)
        if rng.random() < 0.1:  # pile two bodies onto each other
            i, j = rng.integers(0, len(ids), 2)
            pos[i] = pos[j] + 0.01
        sel = np.flatnonzero(present)
        call = ([ids[i] for i in sel], [kinds[i] for i in sel], pos[sel], vel[sel], radii[sel],
                smap)
        assert new.update(0.1 * k, *call) == old.update(0.1 * k, *call)
        assert new.all_reached() == old.all_reached()
    assert new.robot_ids == old.robot_ids
    assert [new.reached(r) for r in new.robot_ids] == [old.reached(r) for r in old.robot_ids]
    assert new.collisions == old.collisions
    old_doc = old.to_dict({"p": 1}, {"m": 2})
    new_doc = new.to_dict({"p": 1}, {"m": 2})
    # the document has grown since (fault labels); what the old one had must be unchanged
    assert {k: new_doc[k] for k in old_doc} == old_doc


@settings(max_examples=80, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_array_accumulator_equals_the_per_robot_loop(seed: int) -> None:
    _run(seed)


def test_errors_match() -> None:
    for cls in (_OldAccumulator, MetricsAccumulator):
        m = cls(["r1"], np.zeros((1, 2)), np.array([0.1]), "s", 0)
        for bad in (lambda m=m: m.add_robot("r1", None, 0.1),
                    lambda m=m: m.set_goal("r1", (math.nan, 0.0), 0.1),
                    lambda m=m: m.set_goal("r1", (0.0, 0.0), 0.0)):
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
