"""Plumbing every benchmark shares: the machine it ran on, argparse types, ``/proc`` samples.

Benchmarks import these from here rather than from each other; a benchmark imports another
only to reuse what that one measures or runs (e.g. ``bench faults`` runs its lockstep table
through ``bench suite``'s runner).
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import socket
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

__all__ = ["ProcSample", "child_argvs", "int_list", "machine_info", "positive_float",
           "positive_int", "proc_sample", "role_of", "wait_port"]

_TICK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def machine_info() -> dict[str, object]:
    """CPU model, cores, OS, Python, numpy and the 1/5/15 min load averages right now."""
    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    load = [round(x, 2) for x in os.getloadavg()] if hasattr(os, "getloadavg") else None
    return {"cpu": cpu, "cores": os.cpu_count(), "platform": platform.platform(),
            "python": platform.python_version(), "numpy": np.__version__, "loadavg": load}


def int_list(text: str) -> list[int]:
    """``"8,32,64"`` -> [8, 32, 64]; every entry >= 1 (argparse type)."""
    try:
        values = [int(x) for x in text.split(",") if x.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected integers like 8,32,64, got {text!r}") from exc
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"expected integers >= 1, got {text!r}")
    return values


def positive_int(text: str) -> int:
    """An integer >= 1 (argparse type)."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text}")
    return value


def positive_float(text: str) -> float:
    """A number > 0 (argparse type)."""
    value = float(text)
    if not value > 0.0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text}")
    return value


@dataclass(frozen=True)
class ProcSample:
    """One process at one instant: CPU seconds used so far, RSS and PSS (MB), threads."""

    t: float
    cpu_s: float
    rss_mb: float
    pss_mb: float
    threads: int


def proc_sample(pid: int) -> ProcSample | None:
    """Read /proc/PID; None when the process is gone."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
        status = Path(f"/proc/{pid}/status").read_text()
        try:
            rollup = Path(f"/proc/{pid}/smaps_rollup").read_text()
        except OSError:
            rollup = ""
    except OSError:
        return None
    fields = stat[stat.rindex(")") + 2:].split()  # after "pid (comm) "
    cpu = (int(fields[11]) + int(fields[12])) / _TICK  # utime, stime
    rss = _kb(status, "VmRSS") / 1024.0
    pss = _kb(rollup, "Pss") / 1024.0 if rollup else float("nan")
    return ProcSample(time.monotonic(), cpu, rss, pss, int(_kb(status, "Threads")))


def _kb(text: str, name: str) -> float:
    m = re.search(rf"^{name}:\s+(\d+)", text, re.MULTILINE)
    return float(m.group(1)) if m else 0.0


def role_of(cmdline: list[str]) -> str | None:
    """agent | sim_world | mocap_bridge for an ``insetnav`` child's argv; None otherwise."""
    if "deploy.cli" not in cmdline:
        return None
    sub = cmdline[cmdline.index("deploy.cli") + 1:][:1]
    return {"agent": "agent", "sim": "sim_world", "mocap": "mocap_bridge"}.get(
        sub[0] if sub else "")


def child_argvs(parent: int) -> dict[int, list[str]]:
    """Direct children of ``parent`` with their command lines (read from /proc)."""
    out = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            ppid = int(stat[stat.rindex(")") + 2:].split()[1])
            if ppid != parent:
                continue
            argv = (entry / "cmdline").read_bytes().decode().split("\0")
        except (OSError, ValueError):
            continue
        out[int(entry.name)] = argv
    return out


def wait_port(port: int, timeout_s: float) -> bool:
    """True once something listens on 127.0.0.1:``port`` (False after ``timeout_s``)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        with socket.socket() as sock:
            if sock.connect_ex(("127.0.0.1", port)) == 0:
                return True
        time.sleep(0.2)
    return False
