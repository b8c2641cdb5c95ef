"""Real processes over real zenoh on loopback: free ports, an in-test router, clean children."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Mapping
from pathlib import Path

import pytest
import zenoh

from deploy.run.router import router_config
from schemas.connect import ConnectOptions, free_port, zenoh_config

REPO = Path(__file__).resolve().parents[2]


class Children:
    """Processes a test started; every one is ended by its pid at teardown."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, *args: str) -> subprocess.Popen:
        log = (self.log_dir / f"{name}.log").open("wb")
        proc = subprocess.Popen([sys.executable, "-m", "deploy.cli", *args], stdout=log,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                cwd=REPO, env={**os.environ, "PYTHONUNBUFFERED": "1"})
        self.procs[name] = proc
        return proc

    def log(self, name: str) -> str:
        return (self.log_dir / f"{name}.log").read_text(errors="replace")

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        proc = self.procs[name]
        if proc.poll() is None:
            proc.send_signal(sig)
            proc.wait(10)

    def stop_all(self) -> None:
        for proc in self.procs.values():
            if proc.poll() is None:
                proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + 8
        for proc in self.procs.values():
            try:
                proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


@pytest.fixture
def children(tmp_path: Path) -> Iterator[Children]:
    group = Children(tmp_path)
    try:
        yield group
    finally:
        group.stop_all()


@pytest.fixture
def router() -> Iterator[tuple[str, zenoh.Session]]:
    """An embedded router on a free loopback port, with its admin space on."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    with zenoh.open(router_config(endpoint)) as session:
        yield endpoint, session


def client_config(endpoint: str) -> zenoh.Config:
    return zenoh_config(ConnectOptions(connect=(endpoint,)))


def read_json(path: Path) -> dict:
    return json.loads(path.read_text())


def each_reason_counted(sends: Mapping[str, Callable[[], None]], counted: Callable[[str], int],
                        poll: Callable[[float], None], timeout_s: float = 60.0) -> list[str]:
    """Send one message per reason, alone on its key, and wait until its count goes up.

    ``sends``: "name/reason" -> what puts it. Inputs are newest-only: a bad message that a
    newer one overwrites before the process reads it is never decoded, and a loaded process
    reads late. A message with nothing after it on its key is read however late, so waiting
    for its count is load-proof (it is put again every 5 s, as zenoh may drop a put when its
    queue is congested). The reasons whose count did not go up within ``timeout_s``.
    """
    missed = []
    for reason, send in sends.items():
        before = counted(reason)
        deadline = time.monotonic() + timeout_s
        while counted(reason) <= before and time.monotonic() < deadline:
            send()  # again every few seconds: zenoh may drop a put under congestion
            resend = time.monotonic() + 5.0
            while counted(reason) <= before and time.monotonic() < min(resend, deadline):
                poll(0.1)
        if counted(reason) <= before:
            missed.append(reason)
    return missed
