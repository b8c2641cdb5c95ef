"""Runtime check of the invariant-set contract against ground truth (pure, no I/O).

Each planning instance (a PlanInfo) adopts the disc ``L = {q : |q - W| <= R0}``
(deploy/docs/navigator.md sections 1-3; deploy/docs/safety.md section 4). The contract has
two halves, checked here on the sim's true body positions at every physics step:

* **self containment** (``left_set``): from adoption until the robot's next plan is adopted its
  true centre obeys ``|p(t) - W| <= max(R0, |p(t_a) - W|) + tol``. ``t_a`` is the first step
  at or after the caller's ``t_adopt`` (the sim learns of a plan when its PlanInfo arrives, in
  lockstep one mocap frame after the scan). The plan was computed on the pose at the scan
  stamp, and the robot kept moving on its previous set until the agent adopted the new W, so
  at ``t_a`` it can be up to ``v_max * delay`` (plus the mocap error) off the plan's pose, on
  either side of the circle. The controller only promises that R never increases *from where
  it starts*, hence the ``max``: the check tests the controller's invariance exactly, and how
  far the start was outside L (``R(t_a) - R0``) is reported separately as
  ``adopt_offset_max_m`` because that offset is what ``r_margin`` must absorb.
  ``tol`` covers what is left: the zero-order hold of commands between pose updates, commands
  still in flight at ``t_a``, and noise in the poses the controller sees (mocap sigma).
  A holding plan (radius 0) requires ``|p(t) - p(t_a)| <= tol`` instead (``moved_while_holding``).
* **others stay out** (``body_entered``): over ``[t_adopt, t_adopt + horizon_s]`` every other
  body ``j`` (disc of radius ``r_j``) keeps ``|p_j - W| - r_j >= R0 + r_body - tol``: the disc
  the robot's footprint can sweep stays free. ``r_body`` is the robot's true radius from the
  step data. ``tol`` here covers the mocap error in the pose that placed L in the world.
  ``static_overlap``: the same inflated disc must not overlap the static map at adoption
  (walls do not move, so once per plan).

Depths are metres beyond the contract's boundary (the tolerance not subtracted); a violation is
a depth above ``tol``. One event per (plan, kind, other body), kept with the first step it
happened and its worst depth over the plan's life. Bodies absent from a step are skipped.
"""

from __future__ import annotations

import heapq
import math
import numbers
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from sim_world.errors import InvalidInputError, WorldConfigError
from sim_world.geometry import StaticMap, disc_clearance_to_map
from sim_world.monitor.contract_types import (
    KINDS,
    MAX_LISTED_EVENTS,
    MODES,
    STATUSES,
    ContractEvent,
    PlanLike,
    PlanRecord,
    ViolationKind,
    all_finite,
    event_dict,
    finite,
)

__all__ = ["KINDS", "MAX_LISTED_EVENTS", "ContractEvent", "ContractMonitor", "PlanLike"]

class ContractMonitor:
    """Checks every adopted plan of every robot at every physics step (whole-fleet arrays).

    horizon_s: how long after adoption others must stay out of L (s, > 0; the planner's
    ``1/scan_rate_hz`` plus its latency allowance). tolerance_m: depth below which nothing is
    reported (m, >= 0; see the module docstring for what it must cover). static_map: walls
    and obstacles for ``static_overlap``, None to skip that check.
    """

    def __init__(self, horizon_s: float, tolerance_m: float,
                 static_map: StaticMap | None = None) -> None:
        if not (finite(horizon_s) and horizon_s > 0.0):
            raise WorldConfigError(f"contract horizon_s must be finite and > 0, got {horizon_s!r}")
        if not (finite(tolerance_m) and tolerance_m >= 0.0):
            raise WorldConfigError(f"contract tolerance_m must be finite and >= 0, got "
                                   f"{tolerance_m!r}")
        if static_map is not None and not isinstance(static_map, StaticMap):
            raise WorldConfigError(
                f"static_map must be a StaticMap or None, got {type(static_map).__name__}")
        self.horizon_s = float(horizon_s)
        self.tolerance_m = float(tolerance_m)
        self.static_map = static_map
        # accepted, not yet adopted, all robots: (t_adopt, number, plan); t_adopt never
        # decreases per robot and number always grows, so each robot's plans pop in order
        self._pending: list[tuple[float, int, PlanRecord]] = []
        self._newest: dict[str, PlanRecord] = {}  # newest accepted plan per robot
        self._current: dict[str, PlanRecord] = {}  # the plan whose self window is open
        self._last: dict[str, tuple[float, int]] = {}  # (stamp, seq) of the newest accepted
        self._radius: dict[str, float] = {}  # last true radius seen per body
        self._due_adopt = math.inf  # earliest pending t_adopt
        self._due_close = math.inf  # earliest end of an open body window
        self._n_accepted = 0
        self._n_ignored = 0
        self._n_unchecked = 0
        self._n_checked = 0
        self._adopt_offset = 0.0
        # violations still open (their plan is checked) or among the first MAX_LISTED_EVENTS;
        # the others live on only in the counts, so a long jammed run does not grow
        self._records: dict[tuple[int, str, str | None], ContractEvent] = {}
        self._listed: set[tuple[int, str, str | None]] = set()
        #: plan number -> the keys of its violations (dropped when the plan is released)
        self._keys_of: dict[int, list[tuple[int, str, str | None]]] = {}
        self._n_events = 0
        self._by_kind: dict[str, int] = dict.fromkeys(KINDS, 0)
        self._by_status: dict[str, int] = {}
        self._worst: ContractEvent | None = None
        # per-slot arrays (capacity grows by doubling); free slots are inert:
        # in = -inf (no body can be inside), bound = +inf (no position is outside)
        self._slots: list[PlanRecord | None] = []
        self._free: list[int] = []
        # points are complex x + iy (m): one |z - w| per pair instead of five float ops
        self._w = np.empty(0, dtype=np.complex128)  # W
        self._in = np.empty(0)  # R0 + r_body, -inf once the body window closed (m)
        self._end = np.empty(0)  # t_adopt + horizon_s, +inf once the body window closed (s)
        self._c = np.empty(0, dtype=np.complex128)  # self-check centre: W, or holding anchor
        self._bound = np.empty(0)  # self-check radius, +inf once superseded (m)
        self._w_col, self._in_col = self._w[:, None], self._in[:, None]
        self._ids: tuple[str, ...] | None = None
        self._index: dict[str, int] = {}
        # kept per slot as owners come and go, so a step needs no rebuilding:
        self._own = np.empty(0, dtype=np.int64)  # owner's row in the current ids (0: absent)
        self._excl = np.empty(0)  # +inf where the owner is present (subtracted), else 0
        self._ebound = np.empty(0)  # bound where the owner is present, +inf elsewhere
        # (N, K) R0 + r_body + r_j, -inf on each slot's owner: rebuilt (None) whenever a slot,
        # an owner or the radii change, which is rarer than steps
        self._base: np.ndarray | None = None
        self._base_r: np.ndarray | None = None  # the radii it was built from

    # ------------------------------------------------------------------ plans

    def on_plan(self, robot_id: str, plan: PlanLike, t_adopt: float) -> bool:
        """Accept a plan of ``robot_id``, adopted at sim time ``t_adopt`` (s).

        Checking starts at the first :meth:`on_step` with ``t >= t_adopt`` (raised to the
        robot's previous ``t_adopt`` if earlier: plans are adopted in order). A plan older than
        the robot's newest (smaller stamp) or a duplicate (same stamp and seq) is ignored, as
        the agent never adopts a stale scan's plan: returns False for those, True otherwise.
        """
        if not (isinstance(robot_id, str) and robot_id):
            raise InvalidInputError(f"robot_id must be a non-empty string, got {robot_id!r}")
        nums = (plan.stamp, plan.waypoint_x, plan.waypoint_y, plan.radius, t_adopt)
        if not all_finite(nums):
            raise InvalidInputError(f"plan of {robot_id!r}: stamp, waypoint, radius and "
                                    f"t_adopt must be finite numbers, got {nums!r}")
        if (plan.radius < 0.0 or plan.status not in STATUSES or plan.mode not in MODES
                or not isinstance(plan.seq, numbers.Integral)):
            raise InvalidInputError(f"plan of {robot_id!r}: radius {plan.radius!r} < 0, seq "
                                    f"{plan.seq!r} not an integer, or unknown status "
                                    f"{plan.status!r} / mode {plan.mode!r}")
        key = (float(plan.stamp), int(plan.seq))
        last = self._last.get(robot_id)
        if last is not None and (key[0] < last[0] or key == last):
            self._n_ignored += 1
            return False
        previous = self._newest.get(robot_id)
        t_adopt = float(t_adopt)
        if previous is not None:  # a robot adopts its plans in order: never before the last
            t_adopt = max(t_adopt, previous.t_adopt)
        self._last[robot_id] = key
        new = PlanRecord(robot_id, key[1], key[0],
                         (float(plan.waypoint_x), float(plan.waypoint_y)),
                         float(plan.radius), str(plan.mode), str(plan.status), t_adopt,
                         number=self._n_accepted)
        self._newest[robot_id] = new
        heapq.heappush(self._pending, (t_adopt, new.number, new))
        self._n_accepted += 1
        self._due_adopt = self._pending[0][0]
        return True

    def drop_robot(self, robot_id: str) -> None:
        """Forget a robot (removed from the world, or its agent restarted elsewhere).

        Its pending and adopted plans stop being checked; unknown ids are ignored.
        """
        kept = [e for e in self._pending if e[2].robot_id != robot_id]
        self._n_unchecked += len(self._pending) - len(kept)
        heapq.heapify(kept)
        self._pending = kept
        self._newest.pop(robot_id, None)
        self._last.pop(robot_id, None)
        self._radius.pop(robot_id, None)
        self._ids = None  # relearn the radii present at the next step
        plan = self._current.pop(robot_id, None)
        for p in self._slots:
            if p is not None and p.robot_id == robot_id:
                p.self_open = p.body_open = False
                self._release(p)
        if plan is not None:
            plan.self_open = False
        self._refresh_due()

    # ------------------------------------------------------------------ steps

    def on_step(self, t: float, ids: Sequence[str], positions: np.ndarray,
                radii: np.ndarray) -> None:
        """Check one physics step at sim time ``t`` (s).

        ids: (K,) body ids present (robots and humans); positions: (K, 2) true centres (m,
        world, finite: the sim's own state); radii: (K,) m. Cost: O(N K) numpy for N plan
        slots (open plans, rounded up to a power of two), Python only on adoptions, on ids
        changing and on violations.
        """
        p = np.ascontiguousarray(positions, dtype=np.float64)
        r = np.asarray(radii, dtype=np.float64)
        k = len(ids)
        if p.shape != (k, 2) or r.shape != (k,):
            raise InvalidInputError(f"{k} ids need positions (K, 2) and radii (K,), got "
                                    f"{p.shape} and {r.shape}")
        key = ids if isinstance(ids, tuple) else tuple(ids)
        if key is not self._ids and key != self._ids:
            self._ids = key
            self._index = {b: i for i, b in enumerate(key)}
            self._radius.update(zip(key, r.tolist(), strict=True))  # radii are fixed per body
            for s, plan in enumerate(self._slots):
                if plan is not None:
                    self._place(s, self._index.get(plan.robot_id), float(self._bound[s]))
        z = p.view(np.complex128)[:, 0]  # (K,) x + iy, no copy
        if t >= self._due_adopt or t > self._due_close:
            self._advance(t, z, r)
        if not (k and self._slots):
            return
        tol = self.tolerance_m
        # R0 + r_body - (|p_j - W| - r_j), (N, K)
        depth = np.abs(z - self._w_col)
        np.subtract(self._depth_base(radii, r), depth, out=depth)
        out = np.abs(z[self._own] - self._c) - self._ebound  # (N,)
        if depth.max() > tol:
            for s, j in zip(*np.nonzero(depth > tol), strict=True):
                plan = self._slots[s]
                if plan is not None:
                    self._note(plan, "body_entered", key[j], float(depth[s, j]), t)
        if out.max() > tol:
            for s in np.flatnonzero(out > tol):
                plan = self._slots[s]
                if plan is None:
                    continue
                kind = "moved_while_holding" if plan.radius == 0.0 else "left_set"
                self._note(plan, kind, None, float(out[s]), t)

    # ------------------------------------------------------------------ results

    @property
    def n_open_plans(self) -> int:
        """Plans still being checked (bounded by robots x plans per horizon, not run length)."""
        return sum(p is not None for p in self._slots)

    @property
    def events(self) -> list[ContractEvent]:
        """The violations kept, in the order they started: the first MAX_LISTED_EVENTS and
        those of plans still checked (all of them until that many were seen)."""
        return list(self._records.values())

    @property
    def n_events(self) -> int:
        """Every violation so far, kept or not."""
        return self._n_events

    def summary(self) -> dict:
        """The ``contract`` part of metrics.json (plain JSON types, finite floats)."""
        listed = [e for k, e in self._records.items() if k in self._listed]
        worst = self._worst
        return {
            "contract_violations": self._n_events,
            "by_kind": dict(self._by_kind),
            "by_status": dict(self._by_status),
            "worst_m": worst.depth_m if worst is not None else 0.0,
            "worst": event_dict(worst) if worst is not None else None,
            "plans_checked": self._n_checked,
            "plans_ignored": self._n_ignored,
            "plans_unchecked": self._n_unchecked,
            "adopt_offset_max_m": self._adopt_offset,
            "horizon_s": self.horizon_s,
            "tolerance_m": self.tolerance_m,
            "events": [event_dict(e) for e in listed],
        }

    # ------------------------------------------------------------------ internals

    def _advance(self, t: float, z: np.ndarray, r: np.ndarray) -> None:
        """Adopt the plans due at t, close the body windows that ended before t."""
        if t > self._due_close:
            for s in np.flatnonzero(t > self._end):
                plan = self._slots[s]
                self._in[s], self._end[s] = -np.inf, np.inf
                self._base = None
                if plan is not None:
                    plan.body_open = False
                    self._release(plan)
        pending = self._pending
        while pending and pending[0][0] <= t:
            self._adopt(heapq.heappop(pending)[2], t, z, r)
        self._refresh_due()

    def _adopt(self, plan: PlanRecord, t: float, z: np.ndarray, r: np.ndarray) -> None:
        old = self._current.pop(plan.robot_id, None)
        if old is not None:
            old.self_open = False
            if old.slot >= 0:
                self._bound[old.slot] = self._ebound[old.slot] = np.inf  # owner stays excluded
                self._release(old)
        row = self._index.get(plan.robot_id)
        if row is not None:
            self._radius[plan.robot_id] = float(r[row])
        r_body = self._radius.get(plan.robot_id)
        if r_body is None:  # never seen since the start or a drop: no footprint to check with
            self._n_unchecked += 1
            return
        self._current[plan.robot_id] = plan
        self._n_checked += 1
        wx, wy = plan.w
        r_in = plan.radius + r_body
        if self.static_map is not None:
            clear = disc_clearance_to_map(np.array([[wx, wy]]), np.array([r_in]),
                                          self.static_map)[0]
            if -clear > self.tolerance_m:
                self._note(plan, "static_overlap", None, float(-clear), t)
        w = complex(wx, wy)
        centre, bound = w, np.inf  # owner absent at adoption: no anchor, no self check
        if row is not None:
            start = abs(complex(z[row]) - w)
            if plan.radius == 0.0:
                centre, bound = complex(z[row]), 0.0
            else:
                bound = max(plan.radius, start)
                self._adopt_offset = max(self._adopt_offset, start - plan.radius)
        slot = self._free.pop() if self._free else self._grow()
        plan.slot, plan.self_open, plan.body_open = slot, True, True
        self._slots[slot] = plan
        self._w[slot], self._in[slot], self._end[slot] = w, r_in, plan.t_adopt + self.horizon_s
        self._base = None
        self._c[slot] = centre
        self._place(slot, row, bound)

    def _depth_base(self, radii: object, r: np.ndarray) -> np.ndarray:
        """R0 + r_body + r_j per (slot, body), -inf where the body is the slot's owner (never
        an intruder in its own set): the same numbers as adding and then subtracting
        ``_excl`` there. Reused while nothing changed (the same read-only radii object, as
        the world passes, is trusted by identity)."""
        base, old = self._base, self._base_r
        if base is not None and old is not None and (
                (old is radii and not old.flags.writeable)
                or (old.shape == r.shape and np.array_equal(old, r))):
            return base
        base = self._in_col + r
        base[np.arange(base.shape[0]), self._own] -= self._excl
        self._base = base
        self._base_r = radii if isinstance(radii, np.ndarray) and not radii.flags.writeable \
            else r.copy()
        return base

    def _grow(self) -> int:
        n = len(self._slots)
        cap = max(8, 2 * n)
        self._slots.extend([None] * (cap - n))
        more = cap - n
        self._w = np.concatenate([self._w, np.zeros(more, dtype=np.complex128)])
        self._c = np.concatenate([self._c, np.zeros(more, dtype=np.complex128)])
        self._in = np.concatenate([self._in, np.full(more, -np.inf)])
        self._end = np.concatenate([self._end, np.full(more, np.inf)])
        self._bound = np.concatenate([self._bound, np.full(more, np.inf)])
        self._own = np.concatenate([self._own, np.zeros(more, dtype=np.int64)])
        self._excl = np.concatenate([self._excl, np.zeros(more)])
        self._ebound = np.concatenate([self._ebound, np.full(more, np.inf)])
        self._base = None
        self._w_col, self._in_col = self._w[:, None], self._in[:, None]  # (N, 1) views
        self._free.extend(range(cap - 1, n, -1))
        return n

    def _release(self, plan: PlanRecord) -> None:
        """Free a plan's slot once neither of its windows is open."""
        if plan.slot < 0 or plan.self_open or plan.body_open:
            return
        for key in self._keys_of.pop(plan.number, ()):
            if key not in self._listed:
                del self._records[key]  # closed: counted, no longer kept
        s = plan.slot
        self._slots[s] = None
        self._in[s], self._end[s] = -np.inf, np.inf
        self._base = None
        self._place(s, None, np.inf)
        self._free.append(s)
        plan.slot = -1

    def _refresh_due(self) -> None:
        self._due_adopt = self._pending[0][0] if self._pending else math.inf
        self._due_close = float(self._end.min()) if self._end.size else math.inf

    def _place(self, s: int, row: int | None, bound: float) -> None:
        """Slot s's owner row (None: absent from the current ids) and self-check bound."""
        self._bound[s] = bound
        self._base = None
        if row is None:
            self._own[s], self._excl[s], self._ebound[s] = 0, 0.0, np.inf
        else:
            self._own[s], self._excl[s], self._ebound[s] = row, np.inf, bound

    def _note(self, plan: PlanRecord, kind: ViolationKind, other: str | None, depth: float,
              t: float) -> None:
        key = (plan.number, kind, other)
        old = self._records.get(key)
        if old is None:
            event = self._records[key] = ContractEvent(
                plan.robot_id, kind, other, depth, t, depth, t, plan.seq, plan.stamp,
                plan.t_adopt, plan.mode, plan.status, plan.w, plan.radius)
            self._n_events += 1
            self._by_kind[kind] += 1
            self._by_status[plan.status] = self._by_status.get(plan.status, 0) + 1
            if len(self._listed) < MAX_LISTED_EVENTS:
                self._listed.add(key)
            self._keys_of.setdefault(plan.number, []).append(key)
        elif depth > old.depth_m:
            event = self._records[key] = replace(old, depth_m=depth, t_worst=t)
        else:
            return
        worst = self._worst
        if worst is None or event.depth_m > worst.depth_m:
            self._worst = event
