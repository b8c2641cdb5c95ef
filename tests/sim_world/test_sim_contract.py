"""The runtime contract monitor against constructed cases, the paper's controller and a loop.

Constructed cases have depths worked out by hand; the closed-loop runs drive the real
controller (agent/controller.py) with exact unicycle steps at 1 kHz; the hypothesis run
compares the vectorised monitor with ``_Ref``, a plain per-plan, per-body loop of the same
rules written independently below.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from agent.controller import choose_reverse, make_controller
from schemas.messages import PlanInfo
from sim_world.errors import InvalidInputError, WorldConfigError
from sim_world.geometry import StaticMap, disc_clearance_to_map, make_static_map
from sim_world.monitor.contract import KINDS, MAX_LISTED_EVENTS, ContractMonitor
from sim_world.physics import unicycle_step


@dataclass(frozen=True)
class Plan:
    """The PlanInfo fields the monitor reads."""

    stamp: float
    seq: int
    waypoint_x: float
    waypoint_y: float
    radius: float
    mode: str = "forward"
    status: str = "ok"


def _holding(stamp: float, seq: int, x: float, y: float) -> Plan:
    return Plan(stamp, seq, x, y, 0.0, "forward", "holding")


def _step(m: ContractMonitor, t: float, bodies: dict[str, tuple[float, float, float]]) -> None:
    """bodies: id -> (x, y, radius)."""
    ids = list(bodies)
    arr = np.array([bodies[b] for b in ids], dtype=np.float64).reshape(-1, 3)
    m.on_step(t, ids, arr[:, :2], arr[:, 2])


# ------------------------------------------------------------------ validation


@pytest.mark.parametrize("horizon, tol, smap", [
    (0.0, 0.01, None), (-1.0, 0.01, None), (math.nan, 0.01, None), (math.inf, 0.01, None),
    ("0.1", 0.01, None), (0.1, -0.01, None), (0.1, math.nan, None), (0.1, math.inf, None),
    (0.1, 0.01, "walls"),
])
def test_constructor_rejects_bad_parameters(horizon, tol, smap) -> None:
    with pytest.raises(WorldConfigError):
        ContractMonitor(horizon, tol, smap)


def test_bad_plans_and_steps_are_rejected() -> None:
    m = ContractMonitor(0.1, 0.01)
    for rid, plan, ta in [
        ("", Plan(0.0, 1, 0.0, 0.0, 1.0), 0.0),
        ("r1", Plan(0.0, 1, math.nan, 0.0, 1.0), 0.0),
        ("r1", Plan(0.0, 1, "0", 0.0, 1.0), 0.0),  # type: ignore[arg-type]
        ("r1", Plan(0.0, 1, 0.0, 0.0, -1.0), 0.0),
        ("r1", Plan(0.0, 1, 0.0, 0.0, 1.0, status="fine"), 0.0),
        ("r1", Plan(0.0, 1, 0.0, 0.0, 1.0, mode="sideways"), 0.0),
        ("r1", Plan(0.0, 1, 0.0, 0.0, 1.0), math.inf),
        ("r1", Plan(0.0, 1.5, 0.0, 0.0, 1.0), 0.0),  # type: ignore[arg-type]
    ]:
        with pytest.raises(InvalidInputError):
            m.on_plan(rid, plan, ta)
    with pytest.raises(InvalidInputError):
        m.on_step(0.0, ["r1"], np.zeros((2, 2)), np.ones(2))
    with pytest.raises(InvalidInputError):
        m.on_step(0.0, ["r1"], np.zeros((1, 2)), np.ones((1, 1)))


def test_stale_and_duplicate_plans_are_ignored() -> None:
    m = ContractMonitor(0.1, 0.01)
    assert m.on_plan("r1", Plan(1.0, 5, 0.0, 0.0, 1.0), 1.0)
    assert not m.on_plan("r1", Plan(1.0, 5, 0.0, 0.0, 1.0), 1.0)  # duplicated message
    assert not m.on_plan("r1", Plan(0.9, 4, 9.0, 9.0, 1.0), 1.0)  # reordered: older scan
    assert m.on_plan("r1", Plan(1.0, 6, 0.0, 0.0, 1.0), 1.0)  # same scan, planned again
    assert m.on_plan("r2", Plan(0.5, 1, 0.0, 0.0, 1.0), 1.0)  # other robots are separate
    assert m.summary()["plans_ignored"] == 2


def test_a_real_planinfo_is_accepted() -> None:
    info = PlanInfo(stamp=0.0, seq=1, pose_x=1.0, pose_y=0.0, pose_yaw=0.0, waypoint_x=0.0,
                    waypoint_y=0.0, radius=1.0, mode="reverse", status="margin_relaxed",
                    directions=np.zeros(0, np.float32), D=np.zeros(0, np.float32),
                    compute_ms=1.0)
    m = ContractMonitor(0.1, 0.01)
    assert m.on_plan("r1", info, 0.0)
    _step(m, 0.0, {"r1": (1.0, 0.0, 0.1)})
    _step(m, 0.01, {"r1": (1.5, 0.0, 0.1)})
    (e,) = m.events
    assert (e.kind, e.mode, e.status, e.plan_seq) == ("left_set", "reverse", "margin_relaxed", 1)
    assert e.depth_m == pytest.approx(0.5)


# ------------------------------------------------------------------ self containment


def test_a_teleported_robot_is_reported_once_with_its_worst_depth() -> None:
    m = ContractMonitor(0.1, 0.01)
    m.on_plan("r1", Plan(0.0, 1, 0.0, 0.0, 1.0), 0.0)
    for t, x in [(0.0, 1.0), (0.01, 0.5), (0.02, 1.7), (0.03, 1.4), (0.04, 0.5), (0.05, 1.2)]:
        _step(m, t, {"r1": (x, 0.0, 0.1)})
    (e,) = m.events
    assert (e.robot_id, e.kind, e.other_id) == ("r1", "left_set", None)
    assert e.depth_m == pytest.approx(0.7) and e.t_worst == 0.02
    assert e.first_depth_m == pytest.approx(0.7) and e.t_first == 0.02
    s = m.summary()
    assert s["contract_violations"] == 1 and s["by_kind"]["left_set"] == 1
    assert s["worst_m"] == pytest.approx(0.7)
    json.dumps(s, allow_nan=False)


def test_driving_straight_away_is_reported_from_the_first_step_past_tolerance() -> None:
    tol, speed, dt = 0.01, 0.2, 0.01
    m = ContractMonitor(0.1, tol)
    m.on_plan("r1", Plan(0.0, 1, 0.0, 0.0, 1.0), 0.0)
    xs = 1.0 + speed * dt * np.arange(100)
    for k, x in enumerate(xs):
        _step(m, k * dt, {"r1": (float(x), 0.0, 0.1)})
    (e,) = m.events
    first = int(np.flatnonzero(xs - 1.0 > tol)[0])
    assert e.t_first == first * dt and e.first_depth_m == pytest.approx(xs[first] - 1.0)
    assert e.depth_m == pytest.approx(xs[-1] - 1.0) and e.t_worst == 99 * dt


def test_the_set_is_checked_from_adoption_until_the_next_adoption() -> None:
    m = ContractMonitor(0.1, 0.01)
    m.on_plan("r1", Plan(0.0, 1, 0.0, 0.0, 1.0), 0.05)
    _step(m, 0.0, {"r1": (3.0, 0.0, 0.1)})  # before adoption: not this plan's business
    _step(m, 0.05, {"r1": (1.0, 0.0, 0.1)})
    m.on_plan("r1", Plan(0.1, 2, 5.0, 0.0, 4.0), 0.1)
    _step(m, 0.1, {"r1": (1.0, 0.0, 0.1)})
    _step(m, 0.11, {"r1": (3.0, 0.0, 0.1)})  # outside plan 1, inside plan 2
    assert m.events == []


def test_a_plan_is_never_adopted_before_the_one_it_follows() -> None:
    m = ContractMonitor(0.1, 0.01)
    m.on_plan("r1", Plan(0.0, 1, 0.0, 0.0, 1.0), 0.1)
    m.on_plan("r1", Plan(0.05, 2, 5.0, 0.0, 4.0), 0.05)  # claimed earlier: adopted at 0.1
    _step(m, 0.05, {"r1": (1.0, 0.0, 0.1)})
    assert m.n_open_plans == 0
    _step(m, 0.1, {"r1": (1.0, 0.0, 0.1)})
    _step(m, 0.11, {"r1": (3.0, 0.0, 0.1)})  # outside plan 1, inside plan 2: plan 2 holds
    assert m.events == [] and m.n_open_plans == 2
    _step(m, 0.18, {"r1": (3.0, 0.0, 0.1), "h1": (9.0, 0.0, 0.2)})  # in [0.1, 0.2], not 0.15
    (e,) = m.events
    assert (e.plan_seq, e.other_id, e.t_adopt) == (2, "h1", 0.1)
    assert e.depth_m == pytest.approx(4.1 - 3.8)


def test_the_bound_starts_where_the_robot_really_was_at_adoption() -> None:
    """Planned at (1, 0) with R0 = 1; the robot drifted to (1.05, 0) before adoption."""
    m = ContractMonitor(0.1, 0.01)
    m.on_plan("r1", Plan(0.0, 1, 0.0, 0.0, 1.0), 0.02)
    for t, x in [(0.02, 1.05), (0.03, 1.055), (0.04, 1.0)]:
        _step(m, t, {"r1": (x, 0.0, 0.1)})
    assert m.events == []
    assert m.summary()["adopt_offset_max_m"] == pytest.approx(0.05)
    _step(m, 0.05, {"r1": (1.08, 0.0, 0.1)})
    (e,) = m.events
    assert e.depth_m == pytest.approx(0.03)  # measured from 1.05, not from R0 = 1


def _closed_loop(seed: int, flip: bool, forward_only: bool) -> tuple[ContractMonitor, int]:
    """Plans every 0.1 s on the pose at the scan, adopted 20 ms later; 1 kHz exact steps."""
    rng = np.random.default_rng(seed)
    ctrl = make_controller(0.22, 1.4, forward_only=forward_only, v_max=0.22, w_max=2.84)
    dt, period, delay = 1e-3, 100, 20  # steps
    m = ContractMonitor(0.1, 1e-5)
    pose = np.array([[*rng.uniform(-2, 2, 2), rng.uniform(-np.pi, np.pi)]])
    w, reverse, pending, plans = pose[0, :2].copy(), False, None, 0
    for k in range(2000):
        if k % period == 0:
            d, th = rng.uniform(0.05, 1.5), rng.uniform(-np.pi, np.pi)
            wn = pose[0, :2] + d * np.array([np.cos(th), np.sin(th)])
            pending = (k + delay, wn, Plan(k * dt, k, float(wn[0]), float(wn[1]), float(d)))
        if pending is not None and k == pending[0]:
            w, plan = pending[1], pending[2]
            reverse = choose_reverse(pose[0], w, forward_only)
            m.on_plan("r1", plan, k * dt)
            plans, pending = plans + 1, None
        m.on_step(k * dt, ("r1",), pose[:, :2], np.array([0.1]))
        v, om = ctrl(pose[0], w, reverse)
        pose = unicycle_step(pose, np.array([[-v if flip else v, om]]), dt)
    return m, plans


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), forward_only=st.booleans())
def test_the_papers_controller_never_leaves_its_set(seed: int, forward_only: bool) -> None:
    m, plans = _closed_loop(seed, flip=False, forward_only=forward_only)
    assert m.events == [] and plans == 20
    # between scan and adoption the robot drove at most v_max * 20 ms on the old set
    assert m.summary()["adopt_offset_max_m"] <= 0.22 * 0.02 + 1e-9


@pytest.mark.parametrize("seed", [1, 2])
def test_a_controller_driving_away_is_caught_once_per_plan(seed: int) -> None:
    m, plans = _closed_loop(seed, flip=True, forward_only=False)
    keys = [(e.plan_seq, e.kind, e.other_id) for e in m.events]
    assert keys and len(set(keys)) == len(keys) <= plans
    assert {e.kind for e in m.events} == {"left_set"}


# ------------------------------------------------------------------ holding


def test_holding_must_stand_still() -> None:
    m = ContractMonitor(0.1, 0.01)
    m.on_plan("r1", _holding(0.0, 1, 0.0, 0.0), 0.02)
    _step(m, 0.0, {"r1": (0.0, 0.0, 0.1)})
    _step(m, 0.01, {"r1": (0.004, 0.0, 0.1)})  # before adoption: still braking, fine
    _step(m, 0.02, {"r1": (0.008, 0.0, 0.1)})  # the anchor: where it really is at adoption
    _step(m, 0.03, {"r1": (0.015, 0.0, 0.1)})  # 7 mm from the anchor: within tolerance
    assert m.events == []
    _step(m, 0.04, {"r1": (0.058, 0.0, 0.1)})
    (e,) = m.events
    assert (e.kind, e.status) == ("moved_while_holding", "holding")
    assert e.depth_m == pytest.approx(0.05)


# ------------------------------------------------------------------ others stay out


@pytest.mark.parametrize("horizon, expected", [(1.0, True), (0.5, False)])
def test_a_walker_is_reported_only_inside_the_horizon(horizon: float, expected: bool) -> None:
    """W = (1, 0), R0 = 1, r_body 0.1: a 0.2 m walker from x = 3 at 1 m/s enters at t = 0.7 s."""
    tol, dt = 0.01, 0.01
    m = ContractMonitor(horizon, tol)
    m.on_plan("r1", Plan(0.0, 1, 1.0, 0.0, 1.0), 0.0)
    for k in range(150):
        t = k * dt
        _step(m, t, {"r1": (0.0, 0.0, 0.1), "h1": (3.0 - t, 0.0, 0.2)})
    if not expected:
        assert m.events == []
        return
    (e,) = m.events  # the robot itself overlaps its inflated set and is not an intruder
    assert (e.kind, e.other_id, e.robot_id) == ("body_entered", "h1", "r1")
    depth = 1.0 + 0.1 - (np.abs(3.0 - np.arange(150) * dt - 1.0) - 0.2)
    inside = np.flatnonzero((depth > tol) & (np.arange(150) * dt <= horizon))
    assert e.t_first == inside[0] * dt and e.t_worst == inside[-1] * dt
    assert e.depth_m == pytest.approx(depth[inside[-1]]) == pytest.approx(0.3)


def test_another_robot_is_an_intruder_too_and_absent_bodies_are_skipped() -> None:
    m = ContractMonitor(0.5, 0.0)
    m.on_plan("r1", Plan(0.0, 1, 1.0, 0.0, 1.0), 0.0)
    _step(m, 0.0, {"r1": (0.0, 0.0, 0.1), "r2": (3.0, 0.0, 0.1)})
    _step(m, 0.1, {"r1": (0.0, 0.0, 0.1)})  # r2 gone: skipped, no crash
    _step(m, 0.2, {"r2": (1.5, 0.0, 0.1), "r1": (0.2, 0.0, 0.1)})  # reordered ids
    (e,) = m.events
    assert (e.other_id, e.depth_m) == ("r2", pytest.approx(1.0 + 0.1 - 0.4))


# ------------------------------------------------------------------ static map


def test_a_set_overlapping_a_wall_is_reported_once() -> None:
    smap = make_static_map((-3, -3, 3, 3), False, [(0.0, 2.0, 0.1)], [(2.0, -1.0, 2.0, 1.0)])
    m = ContractMonitor(0.1, 0.01, smap)
    m.on_plan("r1", Plan(0.0, 1, 1.0, 0.0, 0.8), 0.0)  # reaches x = 1.9: clear of the wall
    m.on_plan("r1", Plan(0.1, 2, 1.0, 0.0, 0.95), 0.1)  # reaches x = 2.05
    m.on_plan("r1", Plan(0.2, 3, 0.0, 1.0, 1.5), 0.2)  # swallows the round obstacle whole
    for k in range(30):
        _step(m, k * 0.01, {"r1": (0.2, 0.0, 0.1)})
    e1, e2 = m.events
    assert (e1.kind, e1.plan_seq, e1.t_first) == ("static_overlap", 2, 0.1)
    assert e1.depth_m == pytest.approx(0.05)
    assert (e2.kind, e2.plan_seq) == ("static_overlap", 3)


# ------------------------------------------------------------------ life cycle


def test_robots_removed_and_unknown_robots_do_not_crash_it() -> None:
    m = ContractMonitor(0.2, 0.01)
    m.on_plan("ghost", Plan(0.0, 1, 0.0, 0.0, 1.0), 0.0)  # never in the world: unchecked
    _step(m, 0.0, {"r1": (1.0, 0.0, 0.1)})  # r1 seen: its radius is known
    m.on_plan("r1", Plan(0.0, 1, 0.0, 0.0, 1.0), 0.01)
    _step(m, 0.01, {"h1": (5.0, 5.0, 0.2)})  # r1 absent at adoption: no anchor, no self check
    _step(m, 0.02, {"r1": (9.0, 0.0, 0.1), "h1": (0.5, 0.0, 0.2)})  # others still checked
    _step(m, 0.03, {})
    m.drop_robot("r1")
    m.drop_robot("nobody")
    _step(m, 0.04, {"h1": (0.5, 0.0, 0.2)})  # r1's set is forgotten: h1 is inside nothing
    m.on_plan("r1", Plan(0.0, 1, 0.0, 0.0, 1.0), 0.05)  # restarted agent, seq from 1 again
    _step(m, 0.05, {"r1": (1.0, 0.0, 0.1)})
    _step(m, 0.06, {"r1": (1.5, 0.0, 0.1)})
    assert [(e.robot_id, e.kind, e.other_id, e.t_first) for e in m.events] == [
        ("r1", "body_entered", "h1", 0.02), ("r1", "left_set", None, 0.06)]
    s = m.summary()
    assert s["plans_unchecked"] == 1 and s["plans_checked"] == 2 and m.n_open_plans == 1


def test_a_long_run_keeps_one_event_per_plan_kind_and_body() -> None:
    """30 s at 100 Hz, a plan every 0.1 s: a walker parked in r1's set, r2 creeping out."""
    dt, horizon = 0.01, 0.15  # windows of consecutive plans overlap
    m = ContractMonitor(horizon, 0.01)
    x2, plans = 5.0, 0
    for k in range(3000):
        t = k * dt
        if k % 10 == 0:
            m.on_plan("r1", Plan(t, k, 0.5, 0.0, 0.5), t)
            m.on_plan("r2", Plan(t, k, x2 - 0.3, 0.0, 0.3), t)
            plans += 1
        x2 += 0.2 * dt
        _step(m, t, {"r1": (0.0, 0.0, 0.1), "h1": (0.9, 0.0, 0.2), "r2": (x2, 0.0, 0.1)})
        assert m.n_open_plans <= 6
        # only the first MAX_LISTED_EVENTS and the open plans' violations are kept
        assert len(m.events) <= MAX_LISTED_EVENTS + 2 * m.n_open_plans
    keys = [(e.robot_id, e.plan_seq, e.kind, e.other_id) for e in m.events]
    assert len(keys) == len(set(keys))
    for e in m.events:
        if e.kind == "body_entered":  # 0.5 + 0.1 - (0.4 - 0.2), all along
            assert e.depth_m == pytest.approx(0.4) and e.first_depth_m == pytest.approx(0.4)
        else:  # adopted 2 mm out, then 9 more steps at 2 mm before the next plan
            assert e.depth_m == pytest.approx(0.018, abs=1e-9)
    summary = m.summary()
    # every violation is counted, one per plan, kind and body
    assert m.n_events == summary["contract_violations"] == 2 * plans
    assert summary["by_kind"] == {"left_set": plans, "body_entered": plans,
                                  "static_overlap": 0, "moved_while_holding": 0}
    listed = summary["events"]
    assert len(listed) == MAX_LISTED_EVENTS
    assert [e["t_first"] for e in listed] == sorted(e["t_first"] for e in listed)
    assert listed[0]["t_first"] == 0.0 and summary["worst_m"] == pytest.approx(0.4)


# ------------------------------------------------------------------ against a plain loop


class _Ref:
    """The contract as literal loops: one plan, one body, one step at a time."""

    def __init__(self, horizon: float, tol: float, smap: StaticMap | None) -> None:
        self.h, self.tol, self.smap = horizon, tol, smap
        self.pending: dict[str, list[dict]] = {}
        self.current: dict[str, dict] = {}
        self.open: list[dict] = []
        self.last: dict[str, tuple[float, int]] = {}
        self.radius: dict[str, float] = {}
        self.events: dict[tuple, list[float]] = {}

    def on_plan(self, rid: str, plan: Plan, ta: float) -> None:
        key = (plan.stamp, plan.seq)
        if rid in self.last and (key[0] < self.last[rid][0] or key == self.last[rid]):
            return
        self.last[rid] = key
        queue = self.pending.setdefault(rid, [])
        before = queue[-1] if queue else self.current.get(rid)
        if before is not None and ta < before["ta"]:  # adopted in order
            ta = before["ta"]
        queue.append({"rid": rid, "plan": plan, "ta": ta})

    def drop(self, rid: str) -> None:
        self.pending.pop(rid, None)
        self.last.pop(rid, None)
        self.radius.pop(rid, None)
        self.current.pop(rid, None)
        self.open = [pl for pl in self.open if pl["rid"] != rid]

    def note(self, pl: dict, kind: str, other: str | None, depth: float, t: float) -> None:
        if depth <= self.tol:
            return
        key = (pl["rid"], pl["plan"].seq, pl["plan"].stamp, kind, other)
        if key not in self.events:
            self.events[key] = [t, depth, depth, t]
        elif depth > self.events[key][2]:
            self.events[key][2:] = [depth, t]

    def step(self, t: float, ids: list[str], pos: np.ndarray, radii: np.ndarray) -> None:
        where = {b: i for i, b in enumerate(ids)}
        self.radius.update(zip(ids, map(float, radii), strict=True))  # last seen per body
        for pl in self.open:
            if t > pl["ta"] + self.h:
                pl["body"] = False
        for queue in self.pending.values():
            while queue and queue[0]["ta"] <= t:
                self.adopt(queue.pop(0), t, where, pos, radii)
        self.open = [pl for pl in self.open if pl["body"] or pl["self"]]
        for pl in self.open:
            plan = pl["plan"]
            for j, b in enumerate(ids):
                if pl["body"] and b != pl["rid"]:
                    dx, dy = pos[j, 0] - plan.waypoint_x, pos[j, 1] - plan.waypoint_y
                    d = math.sqrt(dx * dx + dy * dy)
                    self.note(pl, "body_entered", b, pl["r_in"] - (d - radii[j]), t)
                if pl["self"] and pl["bound"] is not None and b == pl["rid"]:
                    dx, dy = pos[j, 0] - pl["c"][0], pos[j, 1] - pl["c"][1]
                    kind = "moved_while_holding" if plan.radius == 0.0 else "left_set"
                    self.note(pl, kind, None, math.sqrt(dx * dx + dy * dy) - pl["bound"], t)

    def adopt(self, pl: dict, t: float, where: dict, pos: np.ndarray, radii: np.ndarray) -> None:
        rid, plan = pl["rid"], pl["plan"]
        if rid in self.current:
            self.current.pop(rid)["self"] = False
        if rid not in self.radius:
            return
        w = (plan.waypoint_x, plan.waypoint_y)
        pl.update(r_in=plan.radius + self.radius[rid], body=True, self=True, c=w, bound=None)
        if self.smap is not None:
            clear = disc_clearance_to_map(np.array([w]), np.array([pl["r_in"]]), self.smap)[0]
            self.note(pl, "static_overlap", None, -clear, t)
        if rid in where:
            x, y = pos[where[rid]]
            if plan.radius == 0.0:
                pl.update(c=(x, y), bound=0.0)
            else:
                pl["bound"] = max(plan.radius, math.hypot(x - w[0], y - w[1]))
        self.current[rid] = pl
        self.open.append(pl)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_the_vectorised_monitor_equals_the_plain_loop(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n_rob, n_hum = int(rng.integers(1, 7)), int(rng.integers(0, 4))
    ids = [f"r{i}" for i in range(n_rob)] + [f"h{i}" for i in range(n_hum)]
    radii = rng.uniform(0.05, 0.3, len(ids))
    horizon, tol, dt = float(rng.uniform(0.01, 0.3)), float(rng.uniform(0.0, 0.05)), 0.01
    smap = make_static_map((-3, -3, 3, 3), True, [(1.0, 1.0, 0.3)], []) \
        if rng.random() < 0.5 else None
    mon, ref = ContractMonitor(horizon, tol, smap), _Ref(horizon, tol, smap)
    pos = rng.uniform(-2.0, 2.0, (len(ids), 2))
    present = np.ones(len(ids), dtype=bool)
    seq, stamps = 0, dict.fromkeys(ids[:n_rob], 0.0)
    for k in range(int(rng.integers(30, 150))):
        t = k * dt
        for rid in ids[:n_rob]:
            if rng.random() < 0.15:
                i = ids.index(rid)
                seq += 1
                stamp = stamps[rid] + float(rng.choice([-dt, 0.0, dt]))  # some stale
                stamps[rid] = max(stamps[rid], stamp)
                r0 = 0.0 if rng.random() < 0.2 else float(rng.uniform(0.0, 1.0))
                th = rng.uniform(-np.pi, np.pi)
                w = pos[i] + r0 * np.array([np.cos(th), np.sin(th)])
                plan = Plan(stamp, seq, float(w[0]), float(w[1]), r0,
                            status="holding" if r0 == 0.0 else "ok")
                ta = t + float(rng.choice([0.0, dt, 2.5 * dt]))
                for m in (mon.on_plan, ref.on_plan):
                    m(rid, plan, ta)
        if rng.random() < 0.03:
            rid = ids[int(rng.integers(0, n_rob))]
            mon.drop_robot(rid)
            ref.drop(rid)
        if rng.random() < 0.1:
            present[int(rng.integers(0, len(ids)))] ^= True
        pos = pos + rng.normal(0.0, 0.02, pos.shape)
        if rng.random() < 0.05:  # a teleport
            pos[int(rng.integers(0, len(ids)))] += rng.normal(0.0, 0.5, 2)
        sel = np.flatnonzero(present)
        mon.on_step(t, [ids[i] for i in sel], pos[sel], radii[sel])
        ref.step(t, [ids[i] for i in sel], pos[sel], radii[sel])
    got = {(e.robot_id, e.plan_seq, e.plan_stamp, e.kind, e.other_id):
           [e.t_first, e.first_depth_m, e.depth_m, e.t_worst] for e in mon.events}
    # every violation is counted; closed plans' ones beyond the first MAX_LISTED_EVENTS are
    # not kept, and each one kept is exactly the reference's
    assert mon.n_events == mon.summary()["contract_violations"] == len(ref.events)
    assert got.keys() <= ref.events.keys()
    assert len(got) >= min(len(ref.events), MAX_LISTED_EVENTS)
    if len(ref.events) <= MAX_LISTED_EVENTS:
        assert got.keys() == ref.events.keys()
    for key, val in got.items():
        assert val == pytest.approx(ref.events[key], rel=0, abs=1e-12), key
    assert set(mon.summary()["by_kind"]) == set(KINDS)


# ------------------------------------------------------------------ cost


def step_costs(k: int, n_rob: int, steps: int = 2000) -> tuple[float, float, float]:
    """Cost of on_step (us): median, 90th percentile, and mean per on_plan call.

    K bodies 1 m apart on a grid, the first ``n_rob`` of them robots, each planning every
    10 steps (10 Hz scans at 100 Hz physics) at its own phase, horizon 0.15 s: two open plans
    per robot, about n_rob / 10 adoptions per step, no violations.
    """
    ids = [f"r{i}" for i in range(n_rob)] + [f"h{i}" for i in range(k - n_rob)]
    side = math.ceil(math.sqrt(k))
    grid = np.stack(np.meshgrid(np.arange(side * 1.0), np.arange(side * 1.0)), axis=-1)
    pos, radii = grid.reshape(-1, 2)[:k], np.full(k, 0.1)
    m = ContractMonitor(0.15, 0.01)
    step_s, plan_s = [], []
    for n in range(steps):
        t = n * 0.01
        t0 = time.perf_counter()
        due = [i for i in range(n_rob) if (n - i) % 10 == 0]
        for i in due:
            m.on_plan(ids[i], Plan(t, n, float(pos[i, 0]) + 0.1, float(pos[i, 1]), 0.1), t)
        if due:
            plan_s.append((time.perf_counter() - t0) / len(due))
        t0 = time.perf_counter()
        m.on_step(t, ids, pos, radii)
        step_s.append(time.perf_counter() - t0)
    if m.events:
        raise AssertionError(f"unexpected violations: {m.events[:3]}")
    us = np.array(step_s[100:]) * 1e6
    return float(np.median(us)), float(np.percentile(us, 90)), float(np.mean(plan_s)) * 1e6


def print_step_costs() -> None:
    """The table of the report: ``python -c "import sys; sys.path[:0] = ['.',
    'tests/sim_world']; import test_sim_contract as t; t.print_step_costs()"``."""
    print(f"{'K':>3} {'robots':>6} {'on_step median us':>17} {'p90 us':>7} {'on_plan us':>10}")
    for k, n_rob in [(8, 8), (32, 8), (32, 32), (64, 8), (64, 64)]:
        med, p90, plan = step_costs(k, n_rob)
        print(f"{k:>3} {n_rob:>6} {med:17.1f} {p90:7.1f} {plan:10.1f}")


def test_a_step_costs_well_under_a_millisecond_for_64_bodies() -> None:
    """Generous bound for a shared machine (the quiet numbers are in the report)."""
    median_us, _, _ = step_costs(64, 64, steps=400)
    assert median_us < 1000.0
