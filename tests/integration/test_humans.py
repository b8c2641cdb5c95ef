"""People in the loop: a scripted human process joins a lockstep session mid-run, walks
through three agents, shows up in their scans, and vanishes when killed; duplicate ids are
refused without disturbing anyone. Also the sim's per-robot e-stop, the lab's second line of
defence against a robot that keeps driving toward a person."""

from __future__ import annotations

import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from schemas.bus import Bus, Inbox
from schemas.keys import KeySpace
from schemas.messages import EStop, LaserScan, SimEvent, Twist2D, WorldState
from sim_world.people.membership import LEAVE_CONFIRM_S

from .conftest import REPO

pytestmark = pytest.mark.integration

NS = "people"
# three robots drive east side by side; the person enters from the north and walks south
# straight through their line at x = 0.3, on the sim clock, so the walk is reproducible
SCENARIO = """
name = "walk_through"
seed = 5
duration_s = 60
lockstep = true
[world]
bounds = [-3.0, -3.0, 3.0, 3.0]
[[robots]]
id = "r1"
start = [-2.2, -0.5, 0.0]
goal = [2.2, -0.5]
[[robots]]
id = "r2"
start = [-2.2, 0.0, 0.0]
goal = [2.2, 0.0]
[[robots]]
id = "r3"
start = [-2.2, 0.5, 0.0]
goal = [2.2, 0.5]
"""
SCRIPT = """# t v omega: stand 1 s, then walk south at 0.5 m/s for 10 s
0.0 0.0 0.0
1.0 0.5 0.0
11.0 0.0 0.0
"""
ROBOTS = {"r1": (2.2, -0.5), "r2": (2.2, 0.0), "r3": (2.2, 0.5)}


class Watch:
    """Sim states, events and scans, collected in the test process."""

    def __init__(self, bus: Bus) -> None:
        self.inbox = Inbox()
        keys = bus.keys
        bus.subscribe(self.inbox, keys.sim_state(), WorldState, "state", keep_every=512)
        bus.subscribe(self.inbox, keys.sim_events(), SimEvent, "events", keep_every=512)
        for rid in ROBOTS:
            bus.subscribe(self.inbox, keys.robot_scan(rid), LaserScan, "scan", keep_every=64)
        self.states: list[WorldState] = []
        self.events: list[SimEvent] = []
        self.scans: dict[tuple[str, float], LaserScan] = {}

    def until(self, done, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if done():
                return True
            self.inbox.wait(0.1)
            for item in self.inbox.drain():
                if isinstance(item.msg, WorldState):
                    self.states.append(item.msg)
                elif isinstance(item.msg, SimEvent):
                    self.events.append(item.msg)
                elif isinstance(item.msg, LaserScan):
                    rid = item.key.split("/")[-2]
                    self.scans[(rid, item.msg.stamp)] = item.msg
        return done()

    def t(self) -> float:
        return self.states[-1].stamp if self.states else -1.0

    def has_event(self, kind: str, who: str) -> bool:
        return any(e.kind == kind and e.a == who for e in self.events)


def bodies(state: WorldState) -> dict[str, tuple[float, float, float, float]]:
    return {b.id: (b.x, b.y, b.yaw, b.radius) for b in state.bodies}


def beam_toward(scan: LaserScan, pose, target) -> tuple[float, float]:
    """(measured, expected) range of the beam nearest the bearing to the target's near side."""
    x, y, yaw = pose
    tx, ty, r = target
    bearing = math.atan2(ty - y, tx - x) - yaw
    angles = scan.angles()
    gap = np.abs(np.angle(np.exp(1j * (angles - bearing))))
    i = int(np.argmin(gap))
    # the beam's actual ray meets the disc a little beyond centre distance - r
    along = math.hypot(tx - x, ty - y) * math.cos(gap[i])
    off = math.hypot(tx - x, ty - y) * math.sin(gap[i])
    expected = along - math.sqrt(max(r * r - off * off, 0.0))
    return float(scan.ranges[i]), expected


def start_session(tmp_path: Path, children, endpoint: str) -> Path:
    scenario = tmp_path / "walk.toml"
    scenario.write_text(SCENARIO)
    common = ["--connect", endpoint, "--namespace", NS]
    children.start("mocap", "mocap", "--source", "sim", *common)
    for rid, (gx, gy) in ROBOTS.items():
        children.start(rid, "agent", "--id", rid, "--goal", str(gx), str(gy), *common)
    out = tmp_path / "run"
    children.start("sim", "sim", str(scenario), "--lockstep", "--out", str(out), *common)
    return out


def test_scripted_human_walks_through_agents_is_seen_and_removed_when_killed(
        tmp_path, router, children):
    endpoint, session = router
    out = start_session(tmp_path, children, endpoint)
    bus = Bus(session, KeySpace(NS))
    watch = Watch(bus)
    assert watch.until(lambda: watch.t() >= 2.0, 60), children.log("sim")
    script = tmp_path / "walk.txt"
    script.write_text(SCRIPT)
    children.start("h1", "human", "--id", "h1", "--spawn", "0.3", "2.4", str(-math.pi / 2),
                   "--script", str(script), "--connect", endpoint, "--namespace", NS)
    assert watch.until(lambda: watch.has_event("joined", "h1"), 30), children.log("h1")
    joined_at = next(e.stamp for e in watch.events if e.kind == "joined" and e.a == "h1")
    assert joined_at >= 2.0  # it joined a running session, mid-run

    def crossed() -> bool:
        return any("h1" in bodies(s) and bodies(s)["h1"][1] < -2.0 for s in watch.states)

    assert watch.until(crossed, 90), children.log("h1") + children.log("sim")
    # the sim state shows the person where the script put them: spawned at (0.3, 2.4) and
    # walking south (x stays, y falls)
    with_h1 = [s for s in watch.states if "h1" in bodies(s)]
    first = bodies(with_h1[0])["h1"]
    assert first[:2] == pytest.approx((0.3, 2.4), abs=0.05) and first[3] == 0.25
    xs = [bodies(s)["h1"][0] for s in with_h1]
    assert max(xs) - min(xs) < 0.02
    # ... and the agents' scans show the person: the beam toward h1 reads its near side
    seen = 0
    states = {s.stamp: bodies(s) for s in with_h1}
    for (rid, stamp), scan in watch.scans.items():
        b = states.get(stamp)
        if b is None or rid not in b:
            continue
        hx, hy, _, hr = b["h1"]
        rx, ry, ryaw, _ = b[rid]
        if math.hypot(hx - rx, hy - ry) > 3.0:
            continue
        measured, expected = beam_toward(scan, (rx, ry, ryaw), (hx, hy, hr))
        if measured <= expected + 0.02:
            seen += 1
    assert seen >= 10, (seen, len(watch.scans))
    # the robots yield: none drives into the person (robot-at-fault contact), and the robot
    # whose lane the person crosses slows down while they are close
    near_speeds = []
    for s in with_h1:
        b = {x.id: x for x in s.bodies}
        h = b["h1"]
        for rid in ROBOTS:
            r = b[rid]
            if math.hypot(h.x - r.x, h.y - r.y) - h.radius - r.radius < 0.3:
                near_speeds.append(abs(r.v))
    assert near_speeds and min(near_speeds) < 0.05, near_speeds

    children.kill("h1")  # SIGKILL: no goodbye, zenoh drops the token
    killed_at = watch.t()
    assert watch.until(lambda: watch.has_event("left", "h1"), 20), children.log("sim")
    left_at = next(e.stamp for e in watch.events if e.kind == "left" and e.a == "h1")
    # the leave is believed after LEAVE_CONFIRM_S of wall time (sim time runs at most as
    # fast); killed_at is the newest state this test had read, which lags the sim on a loaded
    # machine (2.6 s seen at load 9), so the bound is loose: removed, and not much later
    assert left_at - killed_at <= LEAVE_CONFIRM_S + 10.0, (killed_at, left_at)
    assert watch.until(lambda: watch.t() > left_at + 0.5, 20)
    after = [s for s in watch.states if s.stamp > left_at]  # the world agrees with the event
    assert after and all("h1" not in bodies(s) for s in after)
    assert all(set(ROBOTS) <= set(bodies(s)) for s in after)
    children.kill("sim", sig=15)
    metrics = json.loads((out / "world_metrics.json").read_text())
    assert metrics["n_robot_at_fault_collisions"] == 0
    record = metrics["humans"]["h1"]
    assert record["path_length_m"] > 4.0 and record["n_robot_at_fault_collisions"] == 0
    bus.close()


def test_duplicate_ids_are_refused_and_disturb_nothing(tmp_path, router, children):
    endpoint, session = router
    start_session(tmp_path, children, endpoint)
    bus = Bus(session, KeySpace(NS))
    watch = Watch(bus)
    assert watch.until(lambda: watch.t() >= 0.5, 60), children.log("sim")
    common = ["--connect", endpoint, "--namespace", NS]
    stand = tmp_path / "stand.txt"
    stand.write_text("0 0 0\n")
    children.start("h1", "human", "--id", "h1", "--spawn", "0.0", "2.5", "0", "--script",
                   str(stand), *common)
    assert watch.until(lambda: watch.has_event("joined", "h1"), 30), children.log("h1")
    for dup in ("h1", "r2"):  # another person's id, a robot's id
        result = subprocess.run(
            [sys.executable, "-m", "deploy.cli", "human", "--id", dup, "--script", str(stand),
             *common], cwd=REPO, capture_output=True, text=True, timeout=60)
        assert result.returncode == 1, result.stderr
        assert f"id {dup!r} is already" in result.stderr and "choose another --id" in \
            result.stderr
    t_check = watch.t()
    assert watch.until(lambda: watch.t() > t_check + 1.0, 20)
    late = [bodies(s) for s in watch.states if s.stamp > t_check]
    # the first h1 is still there, at its spawn, once; the robot r2 still a robot
    assert all(b["h1"][:2] == pytest.approx((0.0, 2.5), abs=1e-6) for b in late), late[:3]
    assert all([x.id for x in s.bodies].count("h1") <= 1 for s in watch.states)
    assert not any(e.kind == "left" and e.a in ("h1", "r2") for e in watch.events)
    assert children.procs["h1"].poll() is None
    bus.close()


TWO_ROBOTS = """
name = "estop"
duration_s = 600
[world]
bounds = [-4.0, -4.0, 4.0, 4.0]
[[robots]]
id = "r1"
start = [-3.0, -1.0, 0.0]
goal = [3.0, -1.0]
[[robots]]
id = "r2"
start = [-3.0, 1.0, 0.0]
goal = [3.0, 1.0]
"""


def test_per_robot_estop_stops_that_robot_in_the_sim_while_engaged(tmp_path, router,
                                                                    children):
    """The sim's own e-stop (second line of defence): commands keep coming for both robots,
    yet r1 stands from the moment its e-stop is engaged until it is released."""
    endpoint, session = router
    scenario = tmp_path / "estop.toml"
    scenario.write_text(TWO_ROBOTS)
    children.start("sim", "sim", str(scenario), "--connect", endpoint, "--namespace", NS)
    bus = Bus(session, KeySpace(NS))
    watch = Watch(bus)
    cmd = {rid: bus.publisher(bus.keys.robot_cmd_vel(rid), Twist2D) for rid in ("r1", "r2")}
    estop = bus.latched_publisher(bus.keys.robot_estop("r1"), EStop)

    def drive_for(seconds: float) -> list[dict[str, float]]:
        """Command both robots at 0.2 m/s at 20 Hz; the speeds seen in the sim states."""
        speeds = []
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            for pub in cmd.values():
                pub.put(Twist2D(stamp=0.0, v=0.2, omega=0.0))
            n = len(watch.states)
            watch.until(lambda: False, 0.05)
            speeds += [{b.id: b.v for b in s.bodies} for s in watch.states[n:]]
        return speeds

    assert watch.until(lambda: watch.t() > 0.0, 30), children.log("sim")
    moving = drive_for(2.0)
    assert moving[-1] == {"r1": pytest.approx(0.2), "r2": pytest.approx(0.2)}
    estop.put(EStop(stamp=0.0, engaged=True, reason="test"))
    stopped = drive_for(2.0)
    late = stopped[len(stopped) // 4:]  # after the e-stop had time to arrive
    assert late and all(s["r1"] == 0.0 and s["r2"] == pytest.approx(0.2) for s in late)
    estop.put(EStop(stamp=0.0, engaged=False))
    again = drive_for(2.0)
    assert again[-1]["r1"] == pytest.approx(0.2)
    bus.close()
