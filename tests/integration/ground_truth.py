"""What really happened in a running session, seen from the test process.

:class:`Truth` records, with the wall time each arrived, the sim's ground truth
(``NS/sim/state``, ``NS/sim/events``) and what the agents said (``cmd_vel``,
``status``), so a test judges a fault by the world and not by what a process claims.
"""

from __future__ import annotations

import os
import threading
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import zenoh

from schemas.bus import Bus, Inbox
from schemas.codec import decode
from schemas.errors import DecodeError
from schemas.messages import AgentStatus, LaserScan, Pose2D, SimEvent, Twist2D, WorldState

__all__ = ["Seen", "Tally", "Truth", "cpu_seconds"]


@dataclass(frozen=True)
class Seen:
    """One message and the test's monotonic clock when it was taken from the inbox."""

    wall: float
    key: str
    msg: object


class Truth:
    """Ground truth and agent output of a session, collected by :meth:`until`."""

    def __init__(self, bus: Bus, robots: Sequence[str], *, commands: bool = True) -> None:
        self.inbox = Inbox()
        keys = bus.keys
        self.robots = list(robots)
        bus.subscribe(self.inbox, keys.sim_state(), WorldState, "state", keep_every=1024)
        bus.subscribe(self.inbox, keys.sim_events(), SimEvent, "events", keep_every=1024)
        for rid in robots:
            bus.subscribe(self.inbox, keys.robot_status(rid), AgentStatus, "status",
                          keep_every=64)
            if commands:
                bus.subscribe(self.inbox, keys.robot_cmd_vel(rid), Twist2D, "cmd",
                              keep_every=4096)
        self.states: list[Seen] = []
        self.events: list[Seen] = []
        self.statuses: list[Seen] = []
        self.commands: list[Seen] = []

    def poll(self, timeout_s: float) -> None:
        self.inbox.wait(timeout_s)
        now = time.monotonic()
        for item in self.inbox.drain():
            if item.msg is None:
                continue
            seen = Seen(now, item.key, item.msg)
            {"state": self.states, "events": self.events, "status": self.statuses,
             "cmd": self.commands}[item.name].append(seen)

    def until(self, done: Callable[[], bool], timeout_s: float) -> bool:
        """Collect until ``done()`` or the timeout; return ``done()``."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if done():
                return True
            self.poll(0.05)
        return done()

    def during(self, seconds: float) -> None:
        self.until(lambda: False, seconds)

    # -- views ------------------------------------------------------------------------
    def bodies(self, seen: Seen) -> dict[str, tuple[float, float, float]]:
        """id -> (x, y, v) of one WorldState."""
        state = seen.msg
        assert isinstance(state, WorldState)
        return {b.id: (b.x, b.y, b.v) for b in state.bodies}

    def last_state(self) -> Seen | None:
        return self.states[-1] if self.states else None

    def sim_t(self) -> float:
        last = self.last_state()
        return last.msg.stamp if last is not None else -1.0  # type: ignore[attr-defined]

    def moving(self, rid: str, after_wall: float = 0.0, speed: float = 0.05) -> bool:
        return any(s.wall > after_wall and self.bodies(s).get(rid, (0, 0, 0))[2] > speed
                   for s in self.states)

    def event(self, kind: str, who: str) -> SimEvent | None:
        for seen in self.events:
            msg = seen.msg
            if isinstance(msg, SimEvent) and msg.kind == kind and msg.a == who:
                return msg
        return None

    def statuses_of(self, rid: str, after_wall: float = 0.0) -> list[AgentStatus]:
        return [s.msg for s in self.statuses  # type: ignore[misc]
                if s.wall > after_wall and s.key.endswith(f"/robot/{rid}/status")]

    def commands_of(self, rid: str, after_wall: float = 0.0) -> list[Seen]:
        return [s for s in self.commands
                if s.wall > after_wall and s.key.endswith(f"/robot/{rid}/cmd_vel")]


class Tally:
    """Samples of one key by kind (garbage, stale, valid), counted in zenoh's callback;
    stale means stamped ``stale_stamp`` (what the flooder sends)."""

    def __init__(self, model: type[Pose2D] | type[LaserScan], stale_stamp: float) -> None:
        self.model = model
        self.stale_stamp = stale_stamp
        self.counts: Counter[str] = Counter()
        self._lock = threading.Lock()

    def __call__(self, sample: zenoh.Sample) -> None:
        try:
            msg = decode(sample.payload.to_bytes(), self.model)
            kind = "stale" if msg.stamp == self.stale_stamp else "valid"
        except DecodeError:
            kind = "garbage"
        with self._lock:
            self.counts[kind] += 1

    def snapshot(self) -> Counter[str]:
        with self._lock:
            return Counter(self.counts)


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (s), from /proc."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
