"""Keyboard teleop through a pseudo-terminal: keys move the person in the sim, q quits,
and the terminal comes back exactly as it was (also after SIGTERM)."""

from __future__ import annotations

import os
import pty
import signal
import subprocess
import sys
import termios
import time
from pathlib import Path

import pytest

from schemas.bus import Bus, Inbox
from schemas.keys import KeySpace
from schemas.messages import SimEvent, WorldState

from .conftest import REPO

pytestmark = pytest.mark.integration

NS = "teleop"
EMPTY_ROOM = """
name = "room"
duration_s = 600
[world]
bounds = [-4.0, -4.0, 4.0, 4.0]
"""


class Terminal:
    """A child ``insetnav human --keyboard`` on a pseudo-terminal."""

    def __init__(self, endpoint: str, human_id: str) -> None:
        self.master, self.slave = pty.openpty()
        self.before = termios.tcgetattr(self.slave)
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "deploy.cli", "human", "--id", human_id, "--keyboard",
             "--spawn", "0", "0", "0", "--connect", endpoint, "--namespace", NS],
            stdin=self.slave, stdout=self.slave, stderr=self.slave, cwd=REPO,
            env={**os.environ, "PYTHONUNBUFFERED": "1"}, start_new_session=True)
        self.output = b""

    def read(self) -> str:
        import select
        while select.select([self.master], [], [], 0.05)[0]:
            try:
                self.output += os.read(self.master, 4096)
            except OSError:
                break
        return self.output.decode(errors="replace")

    def send(self, keys: str) -> None:
        os.write(self.master, keys.encode())

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        os.close(self.master)
        os.close(self.slave)


def pose_of(inbox: Inbox, human_id: str, settle_s: float) -> tuple[float, float, float] | None:
    """The person's newest pose in the sim state after ``settle_s`` of states."""
    deadline = time.monotonic() + settle_s
    pose = None
    while time.monotonic() < deadline:
        inbox.wait(0.1)
        for item in inbox.drain():
            if isinstance(item.msg, WorldState):
                found = [b for b in item.msg.bodies if b.id == human_id]
                pose = (found[0].x, found[0].y, found[0].yaw) if found else None
    return pose


@pytest.fixture
def room(tmp_path: Path, router, children):
    endpoint, session = router
    scenario = tmp_path / "room.toml"
    scenario.write_text(EMPTY_ROOM)
    children.start("sim", "sim", str(scenario), "--connect", endpoint, "--namespace", NS)
    bus = Bus(session, KeySpace(NS))
    inbox = Inbox()
    bus.subscribe(inbox, bus.keys.sim_state(), WorldState, "state")
    bus.subscribe(inbox, bus.keys.sim_events(), SimEvent, "events", keep_every=64)
    yield endpoint, inbox
    bus.close()


def wait_for(pred, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.1)
    return pred()


def test_keys_drive_the_person_and_q_restores_the_terminal(room):
    endpoint, inbox = room
    term = Terminal(endpoint, "h7")
    try:
        assert wait_for(lambda: "h7: v +0.00" in term.read(), 30), term.read()
        # cbreak, no echo while driving: the check below could fail
        assert not termios.tcgetattr(term.slave)[3] & termios.ECHO
        start = pose_of(inbox, "h7", 0.5)
        assert start == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)
        term.send("w")  # forward at the initial 0.5 m/s
        assert wait_for(lambda: "v +0.50 m/s" in term.read(), 5), term.read()
        ahead = pose_of(inbox, "h7", 1.5)
        assert ahead is not None and ahead[0] > 0.3 and abs(ahead[1]) < 1e-6
        term.send(" ")  # stop
        assert wait_for(lambda: term.read().endswith("v +0.00 m/s  omega +0.00 rad/s  "
                                                     "(speed 0.50 m/s, turn 1.00 rad/s)"), 5)
        stopped = pose_of(inbox, "h7", 1.0)
        assert pose_of(inbox, "h7", 1.0) == pytest.approx(stopped, abs=1e-9)
        term.send("+\x1b[D")  # faster, then the left arrow: turn on the spot
        assert wait_for(lambda: "omega +1.00 rad/s  (speed 0.55 m/s" in term.read(), 5)
        turned = pose_of(inbox, "h7", 1.0)
        assert turned[2] > stopped[2] + 0.3 and turned[:2] == pytest.approx(stopped[:2])
        term.send("q")
        assert term.proc.wait(20) == 0
        assert termios.tcgetattr(term.slave) == term.before
        assert pose_of(inbox, "h7", 1.5) is None  # quitting took the body away
    finally:
        term.close()


def test_sigterm_restores_the_terminal_and_removes_the_person(room):
    endpoint, inbox = room
    term = Terminal(endpoint, "h8")
    try:
        assert wait_for(lambda: "h8: v +0.00" in term.read(), 30), term.read()
        assert pose_of(inbox, "h8", 0.5) is not None
        assert termios.tcgetattr(term.slave) != term.before
        term.proc.send_signal(signal.SIGTERM)
        assert term.proc.wait(20) == 0
        assert termios.tcgetattr(term.slave) == term.before
        assert pose_of(inbox, "h8", 1.5) is None
    finally:
        term.close()
