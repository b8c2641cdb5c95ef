"""Run metrics: path length, curvature, clearance, arrivals and collisions (metrics.json)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from sim_world.errors import InvalidInputError, UnknownBodyError
from sim_world.geometry import StaticMap, disc_clearance_to_map

__all__ = ["STATIC", "CollisionEvent", "MetricsAccumulator", "pairwise_clearance"]

#: the ``b`` id of a contact with the static map
STATIC = "static"
#: path is sampled for curvature every this much travel (m), so jitter is not curvature
CURVATURE_SAMPLE_M = 0.01


def pairwise_clearance(positions: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Surface-to-surface distances (centre distance minus both radii).

    positions: (K, 2) m; radii: (K,) m. Returns (K, K) m with +inf on the diagonal.
    """
    p = np.asarray(positions, dtype=np.float64)
    r = np.asarray(radii, dtype=np.float64).reshape(-1)
    if p.ndim != 2 or p.shape[1] != 2 or r.shape[0] != p.shape[0]:
        raise InvalidInputError(
            f"positions (K, 2) and radii (K,) expected, got {p.shape}, {r.shape}"
        )
    d = np.hypot(p[:, None, 0] - p[None, :, 0], p[:, None, 1] - p[None, :, 1])
    out = d - (r[:, None] + r[None, :])  # grouped so that out is exactly symmetric
    np.fill_diagonal(out, np.inf)
    return out


@dataclass(frozen=True)
class CollisionEvent:
    """A new contact: time (s), the two ids (``b`` may be ``"static"``), relative speed (m/s)."""

    t: float
    a: str
    b: str
    relative_speed: float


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


class MetricsAccumulator:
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
