"""A real sim_world process, in real time over loopback zenoh, counts its scans end to end.

This test plays the agents itself, so it knows exactly which scans it answered: r1 answers
every scan it gets; r2 answers every other one and, for the rest, repeats a command on its
previous plan (an agent that never planned that scan); r3 has no agent at all. Timings are
not asserted (CI: 2 loaded cores), only which scan counts as answered and which as missed.
"""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest

from schemas.bus import Bus, Inbox
from schemas.keys import KeySpace
from schemas.messages import LaserScan, Twist2D
from sim_world.monitor.scan_answers import MISS_OUTCOMES, TRIAL_OUTCOMES, read_outcomes
from tests.integration.conftest import children, router  # noqa: F401  # fixtures

pytestmark = pytest.mark.integration

SCENARIO = """
name = "answers"
seed = 1
duration_s = 6.0
lockstep = false
[world]
bounds = [-3.0, -3.0, 3.0, 3.0]
[[robots]]
id = "r1"
start = [-2.0, 0.0, 0.0]
goal = [2.0, 0.0]
[[robots]]
id = "r2"
start = [0.0, -2.0, 1.5708]
goal = [0.0, 2.0]
[[robots]]
id = "r3"
start = [2.0, 2.0, 3.14159]
goal = [-2.0, -2.0]
"""


def test_sim_world_counts_answered_and_unanswered_scans(tmp_path: Path, router,  # noqa: F811
                                                        children) -> None:  # noqa: F811
    endpoint, session = router
    keys = KeySpace("answers")
    scenario = tmp_path / "answers.toml"
    scenario.write_text(SCENARIO)
    out = tmp_path / "run"
    bus = Bus(session, keys)
    inbox = Inbox()
    bus.subscribe(inbox, keys.robot_scan("*"), LaserScan, "scan", keep_every=16)
    cmd_pubs = {rid: bus.publisher(keys.robot_cmd_vel(rid), Twist2D, express=True)
                for rid in ("r1", "r2")}
    for rid in cmd_pubs:
        bus.liveliness_token(keys.alive("agent", rid))
    answered: dict[str, set[float]] = {"r1": set(), "r2": set()}
    ignored: set[float] = set()  # r2's scans answered only on its previous plan
    previous: float | None = None
    sim = children.start("sim", "sim", str(scenario), "--out", str(out),
                         "--connect", endpoint, "--namespace", keys.ns)
    deadline = time.monotonic() + 120.0
    while sim.poll() is None and time.monotonic() < deadline:
        inbox.wait(0.05)
        for item in inbox.drain():
            msg = item.msg
            rid = keys.robot_id_of(item.key)
            if not isinstance(msg, LaserScan) or rid not in cmd_pubs:
                continue
            plan = msg.stamp
            if rid == "r2":
                if len(answered["r2"]) + len(ignored) & 1:
                    ignored.add(msg.stamp)
                    plan = previous  # keeps executing the plan of an older scan
                else:
                    previous = msg.stamp
            if plan is not None:
                if plan == msg.stamp:
                    answered[rid].add(plan)
                cmd_pubs[rid].put(Twist2D(stamp=msg.stamp, v=0.0, omega=0.0,
                                          plan_stamp=plan))
    assert sim.wait(30) == 0, children.log("sim")

    rows = read_outcomes(out / "scan_answers.csv")
    trials = {(r.robot_id, r.stamp): r for r in rows if r.outcome in TRIAL_OUTCOMES}
    by_robot = {rid: [r for r in trials.values() if r.robot_id == rid] for rid in answered}
    assert len(by_robot["r1"]) >= 10 and len(by_robot["r2"]) >= 10
    # no agent, no trial: every scan of r3 is there, and none counts
    r3 = [r for r in rows if r.robot_id == "r3"]
    assert len(r3) >= 20 and {r.outcome for r in r3} == {"not_live"}
    # a scan is answered only by a command on its own plan ...
    for row in trials.values():
        if row.answered_t is not None:
            assert row.stamp in answered[row.robot_id], row
            assert row.answered_t >= row.stamp
    # ... so a scan the agent never planned is a miss, although commands kept coming
    missed = [r for r in by_robot["r2"] if r.stamp in ignored]
    assert len(missed) >= 4
    assert all(r.outcome in MISS_OUTCOMES and r.answered_t is None for r in missed), missed
    # and the answered ones were counted as such (in time or not: no timing asserted)
    for rid in answered:
        mine = [r for r in by_robot[rid] if r.stamp in answered[rid]]
        assert sum(r.answered_t is not None for r in mine) >= len(mine) / 2, (rid, mine)
    # metrics.json's block says the same as the CSV
    summary = json.loads((out / "world_metrics.json").read_text())["scan_answers"]
    assert summary["trials"] == len(trials)
    assert summary["on_time"] == sum(r.outcome == "on_time" for r in trials.values())
    assert summary["not_live"] == sum(r.outcome == "not_live" for r in rows)
    assert summary["published"] == len(rows)
    assert 0.0 < summary["end_s"] <= 6.0 + 0.05
