"""Child processes of a local run: started with subprocess, ended by their own pid only."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from schemas.lifecycle import PARENT_PID_ENV

__all__ = ["Child", "ProcessGroup", "insetnav_argv"]


def insetnav_argv(*args: str) -> list[str]:
    """The command line of an ``insetnav`` subcommand run with this interpreter."""
    return [sys.executable, "-m", "deploy.cli", *args]


@dataclass
class Child:
    name: str
    process: subprocess.Popen
    log: IO[bytes]
    expected_exit: bool = False


class ProcessGroup:
    """Owns the children it starts; :meth:`shutdown` leaves no orphans."""

    def __init__(self, log_dir: Path) -> None:
        self.log_dir = log_dir
        self.children: dict[str, Child] = {}

    def start(self, name: str, argv: Sequence[str], env: dict[str, str] | None = None) -> Child:
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log = (self.log_dir / f"{name}.log").open("wb")
        child_env = {**os.environ, "PYTHONUNBUFFERED": "1", PARENT_PID_ENV: str(os.getpid()),
                     **(env or {})}
        # Own process group: a Ctrl-C in the terminal reaches the launcher only, which then
        # shuts the children down in order instead of all at once.
        process = subprocess.Popen(list(argv), stdout=log, stderr=subprocess.STDOUT,
                                   stdin=subprocess.DEVNULL, env=child_env,
                                   start_new_session=True)
        child = Child(name, process, log)
        self.children[name] = child
        return child

    def failed(self) -> list[tuple[str, int]]:
        """Children that exited when they were not asked to, with their exit codes."""
        return [(c.name, c.process.returncode) for c in self.children.values()
                if not c.expected_exit and c.process.poll() is not None]

    def stop(self, names: Sequence[str], timeout_s: float = 5.0) -> None:
        """SIGTERM these children, then SIGKILL whatever is left after ``timeout_s``."""
        targets = [self.children[n] for n in names if n in self.children]
        for child in targets:
            child.expected_exit = True
            if child.process.poll() is None:
                child.process.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout_s
        for child in targets:
            remaining = max(0.0, deadline - time.monotonic())
            try:
                child.process.wait(remaining)
            except subprocess.TimeoutExpired:
                child.process.kill()
                child.process.wait()

    def shutdown(self, timeout_s: float = 5.0) -> None:
        self.stop(list(self.children), timeout_s)
        for child in self.children.values():
            child.log.close()
