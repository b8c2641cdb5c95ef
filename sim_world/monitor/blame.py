"""Who was at fault in a contact, and what happened to each person (pure).

A contact between a robot and a person is **robot-at-fault** when, at the instant it starts,
the robot was itself moving toward the person (its own velocity has a component of more than
``approach_eps`` m/s along the centre line) *and* the two were closing (relative velocity
along the centre line > 0). Otherwise the person walked into a robot that was standing or
moving away: **human-at-fault** (a robot that stops or backs off cannot avoid a person who
runs into it).

Contacts without a person (robot-robot, robot-wall) are robot-at-fault by definition: the
map does not move, and every robot is ours.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from sim_world.errors import InvalidInputError

__all__ = ["APPROACH_EPS", "STATIC", "CollisionEvent", "ContactLog", "HumanRecord",
           "new_contacts", "robot_at_fault"]

#: the ``b`` id of a contact with the static map
STATIC = "static"
#: m/s: a robot creeping toward a person slower than this is standing (noise-level commands)
APPROACH_EPS = 0.01


@dataclass(frozen=True)
class CollisionEvent:
    """A new contact: time (s), the two ids (``b`` may be ``"static"``), relative speed (m/s)."""

    t: float
    a: str
    b: str
    relative_speed: float


def robot_at_fault(
    robot_pos: np.ndarray,
    robot_vel: np.ndarray,
    other_pos: np.ndarray,
    other_vel: np.ndarray,
    approach_eps: float = APPROACH_EPS,
) -> np.ndarray:
    """Fault of N contacts: True where the robot was at fault.

    robot_pos, other_pos: (N, 2) m; robot_vel, other_vel: (N, 2) world m/s at the contact.
    Coincident centres (no centre line) count as robot-at-fault when the robot moves faster
    than ``approach_eps``. Returns (N,) bool.
    """
    arrays = [np.asarray(a, dtype=np.float64) for a in (robot_pos, robot_vel, other_pos,
                                                          other_vel)]
    shape = arrays[0].shape
    if len(shape) != 2 or shape[1] != 2 or any(a.shape != shape for a in arrays):
        raise InvalidInputError(f"need four (N, 2) arrays, got {[a.shape for a in arrays]}")
    if not all(np.all(np.isfinite(a)) for a in arrays):
        raise InvalidInputError("contact positions and velocities must be finite")
    if not (math.isfinite(approach_eps) and approach_eps >= 0.0):
        raise InvalidInputError(f"approach_eps must be finite and >= 0, got {approach_eps}")
    pr, vr, po, vo = arrays
    line = po - pr
    dist = np.hypot(line[:, 0], line[:, 1])
    safe = np.where(dist > 0.0, dist, 1.0)
    n = line / safe[:, None]  # unit vector robot -> other (garbage where dist == 0, masked)
    toward = np.einsum("ij,ij->i", vr, n)
    closing = np.einsum("ij,ij->i", vr - vo, n)
    moving = np.hypot(vr[:, 0], vr[:, 1]) > approach_eps
    return np.where(dist > 0.0, (toward > approach_eps) & (closing > 0.0), moving)


def new_contacts(
    t: float,
    ids: Sequence[str],
    rows: np.ndarray,
    tracked: np.ndarray,
    keep: np.ndarray,
    pair: np.ndarray | None,
    static: np.ndarray | None,
    v: np.ndarray,
    active: set[tuple[str, str]],
) -> tuple[set[tuple[str, str]], list[CollisionEvent]]:
    """The contacts at one instant, and those of them not in ``active`` (the previous ones).

    rows (J,): the bodies of the tracked robots among the K of ``ids``; tracked (K,) bool;
    keep (J, K): the pairs looked at (robot pairs once, from the lower index); pair (J, K) and
    static (J,): clearances (m), None where known to be positive; v (K, 2) m/s. Contacts
    with the map are keyed (robot, STATIC), robot pairs sorted, robot-human (robot, human).
    """
    hit_static = static < 0.0 if static is not None else None
    touching = pair < 0.0 if pair is not None else None
    if not ((hit_static is not None and np.count_nonzero(hit_static))
            or (touching is not None and np.count_nonzero(touching))):
        return set(), []
    if hit_static is None:
        hit_static = np.zeros(rows.size, dtype=bool)
    if touching is None:
        touching = np.zeros(keep.shape, dtype=bool)
    touching &= keep
    # (row, -1) is a row's contact with the map, (row, j) with body j: sorted, the events
    # come per robot, the map first, then the bodies in index order
    found = [(row, -1) for row in np.flatnonzero(hit_static).tolist()]
    pair_rows, pair_cols = np.nonzero(touching)
    found.extend(zip(pair_rows.tolist(), pair_cols.tolist(), strict=True))
    found.sort()
    now: set[tuple[str, str]] = set()
    new: list[CollisionEvent] = []
    for row, j in found:
        i = int(rows[row])
        a = ids[i]
        if j < 0:
            key = (a, STATIC)
            now.add(key)
            if key not in active:
                new.append(CollisionEvent(t, a, STATIC, float(np.hypot(*v[i]))))
            continue
        key = (a, ids[j]) if not tracked[j] else tuple(sorted((a, ids[j])))
        now.add(key)
        if key not in active:
            rel = float(np.hypot(*(v[i] - v[j])))
            new.append(CollisionEvent(t, key[0], key[1], rel))
    return now, new


@dataclass
class HumanRecord:
    """One person's run: when seen (s), distance walked (m), closest approach of any robot
    (surface to surface, m), contacts with robots and how many of them the robot caused."""

    first_seen_s: float
    last_seen_s: float
    path_length_m: float = 0.0
    min_clearance_to_robots_m: float = math.inf
    n_collisions: int = 0
    n_robot_at_fault: int = 0
    last_xy: tuple[float, float] | None = None

    def to_dict(self) -> dict:
        clear = self.min_clearance_to_robots_m
        return {
            "first_seen_s": self.first_seen_s,
            "last_seen_s": self.last_seen_s,
            "path_length_m": self.path_length_m,
            "min_clearance_to_robots_m": clear if math.isfinite(clear) else None,
            "n_collisions": self.n_collisions,
            "n_robot_at_fault_collisions": self.n_robot_at_fault,
        }


@dataclass
class ContactLog:
    """Fault labels of every new contact and one :class:`HumanRecord` per person seen.

    Fed by the metrics once per instant; a person who leaves and comes back keeps one
    record (their path does not jump: the gap is not walked).
    """

    n_robot_at_fault: int = 0
    n_human_at_fault: int = 0
    faults: list[bool] = field(default_factory=list)  # per contact, in event order
    humans: dict[str, HumanRecord] = field(default_factory=dict)
    _present: set[str] = field(default_factory=set)
    #: (ids, kinds, human indices, robot indices) of the last layout seen
    _layout: tuple[tuple[str, ...], tuple[str, ...], np.ndarray, np.ndarray] | None = field(
        default=None, repr=False, compare=False)

    def update(
        self,
        t: float,
        ids: Sequence[str],
        kinds: Sequence[str],
        positions: np.ndarray,
        velocities: np.ndarray,
        radii: np.ndarray,
        contacts: Sequence[tuple[str, str]],
    ) -> None:
        """Account one instant. ids, kinds: (K,); positions, velocities (K, 2) m, m/s;
        radii (K,) m; contacts: the (a, b) id pairs of the contacts that started now, ``b``
        possibly a static-map tag (any id not among ``ids``)."""
        human, robot = self._split(ids, kinds)
        if not (human.size or self._present or contacts):
            return  # nobody to follow, nobody who just left, nothing to label
        p = np.asarray(positions, dtype=np.float64)
        v = np.asarray(velocities, dtype=np.float64)
        r = np.asarray(radii, dtype=np.float64).reshape(-1)
        present = {ids[i] for i in human}
        for i in human:
            self._see(t, ids[i], float(p[i, 0]), float(p[i, 1]))
        for gone in self._present - present:
            self.humans[gone].last_xy = None
        self._present = present
        if human.size and robot.size:
            gap = np.hypot(p[human, None, 0] - p[None, robot, 0],
                           p[human, None, 1] - p[None, robot, 1])
            gap -= r[human, None] + r[None, robot]
            for i, g in zip(human, gap.min(axis=1), strict=True):
                rec = self.humans[ids[i]]
                rec.min_clearance_to_robots_m = min(rec.min_clearance_to_robots_m, float(g))
        if contacts:
            index = {body: i for i, body in enumerate(ids)}
            for a, b in contacts:
                self._label(ids, index, kinds, p, v, a, b)

    def _split(self, ids: Sequence[str], kinds: Sequence[str]) -> tuple[np.ndarray, np.ndarray]:
        """Indices of the humans and of the robots among ``kinds``, cached per (ids, kinds):
        the layout only changes when bodies come or go, and this runs every physics step."""
        cached = self._layout
        if cached is not None and (
                (cached[0] is ids and cached[1] is kinds)
                or (tuple(ids) == cached[0] and tuple(kinds) == cached[1])):
            return cached[2], cached[3]
        kind = np.asarray(kinds)
        human = np.flatnonzero(kind == "human")
        robot = np.flatnonzero(kind == "robot")
        # ids and kinds are held as tuples, so later mutation of the caller's lists is seen
        self._layout = (ids if isinstance(ids, tuple) else tuple(ids),
                        kinds if isinstance(kinds, tuple) else tuple(kinds), human, robot)
        return human, robot

    def _see(self, t: float, hid: str, x: float, y: float) -> None:
        rec = self.humans.get(hid)
        if rec is None:
            rec = self.humans[hid] = HumanRecord(first_seen_s=t, last_seen_s=t)
        if rec.last_xy is not None:
            rec.path_length_m += math.hypot(x - rec.last_xy[0], y - rec.last_xy[1])
        rec.last_xy = (x, y)
        rec.last_seen_s = t

    def _label(self, ids: Sequence[str], index: dict[str, int], kind: Sequence[str],
               p: np.ndarray, v: np.ndarray, a: str, b: str) -> None:
        ia, ib = index.get(a), index.get(b)
        people = [i for i in (ia, ib) if i is not None and kind[i] == "human"]
        if not people or ia is None or ib is None:
            fault = True  # robot-robot or robot-map
        else:
            h = people[0]
            rob = ib if h == ia else ia
            fault = bool(robot_at_fault(p[rob][None], v[rob][None], p[h][None], v[h][None])[0])
        for i in people:
            rec = self.humans[ids[i]]
            rec.n_collisions += 1
            rec.n_robot_at_fault += int(fault)
        self.faults.append(fault)
        if fault:
            self.n_robot_at_fault += 1
        else:
            self.n_human_at_fault += 1

    def to_dict(self) -> dict:
        """The metrics.json keys: ``n_robot_at_fault_collisions``,
        ``n_human_at_fault_collisions`` and ``humans`` (id -> record)."""
        return {
            "n_robot_at_fault_collisions": self.n_robot_at_fault,
            "n_human_at_fault_collisions": self.n_human_at_fault,
            "humans": {hid: rec.to_dict() for hid, rec in self.humans.items()},
        }
