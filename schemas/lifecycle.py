"""How every insetnav process stops: on SIGINT/SIGTERM, and when its launcher is gone.

Separate from the connection flags (:mod:`schemas.connect`): every process of every package
(agent, sim_world, mocap_bridge, the deploy tools) shares this one rule, so it lives at the
bottom of the layering with the message contract.
"""

from __future__ import annotations

import os
import signal
import sys
import threading

__all__ = ["PARENT_PID_ENV", "STUCK_EXIT_S", "stop_on_signals"]


#: set by a launcher in its children's environment: they stop when that process is gone
PARENT_PID_ENV = "INSETNAV_PARENT_PID"


#: s a signal may wait for the main thread before the process exits without it
STUCK_EXIT_S = 2.0


def stop_on_signals(stop: threading.Event) -> None:
    """SIGINT/SIGTERM set ``stop``, so a process leaves its loop and closes its session.

    Python runs signal handlers in the main thread only, and a main thread inside
    ``zenoh.open`` waiting for a router runs no Python at all: a watcher thread sees the
    signal through the wakeup fd, and if no handler ran within :data:`STUCK_EXIT_S` the
    process exits with 128 + the signal (no session is open yet, nothing to close).

    A child of ``insetnav up`` also stops when its launcher is gone, even if the
    launcher was killed with SIGKILL: no orphans are left driving robots.
    """
    handled = threading.Event()

    def on_signal(*_: object) -> None:
        handled.set()
        stop.set()

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    read_fd, write_fd = os.pipe()
    os.set_blocking(write_fd, False)
    signal.set_wakeup_fd(write_fd, warn_on_full_buffer=False)
    threading.Thread(target=_watch_stuck, args=(read_fd, handled), daemon=True,
                     name="signal-watch").start()
    parent = os.environ.get(PARENT_PID_ENV)
    if parent and parent.isdigit():
        threading.Thread(target=_watch_parent, args=(int(parent), stop), daemon=True,
                         name="parent-watch").start()


def _watch_stuck(read_fd: int, handled: threading.Event) -> None:
    while True:
        data = os.read(read_fd, 16)
        if not data:
            return
        sigs = [s for s in data if s in (signal.SIGINT, signal.SIGTERM)]
        if sigs and not handled.wait(STUCK_EXIT_S):
            print(f"stopped by signal {sigs[0]} while waiting for the zenoh router",
                  file=sys.stderr, flush=True)
            os._exit(128 + sigs[0])


def _watch_parent(parent_pid: int, stop: threading.Event) -> None:
    while not stop.wait(0.5):
        if os.getppid() != parent_pid:
            # through the signal path, so a main thread stuck in zenoh.open still ends
            os.kill(os.getpid(), signal.SIGTERM)
            return
