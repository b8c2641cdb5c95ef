"""``insetnav bench crowd``: real-time ``insetnav up`` circle swaps, what each process costs.

Per N: ``insetnav up --agents N --headless`` (one process per agent, sim_world, mocap_bridge,
the launcher with its embedded router), in real time. While it runs the bench samples every
process of the run from ``/proc`` (Linux): CPU time (utime + stime) and RSS/PSS and
threads, and listens to the agents' AgentStatus on the run's router. Reported:

* end to end, from sim_world's side (its ``scan_answers.csv``,
  :mod:`sim_world.monitor.scan_answers`):
  every scan sim_world published for a robot whose agent was alive and which had not
  arrived, stamped at or after ``--warmup`` s of sim time and early enough that its whole
  period (1 / scan rate) lies before the run's end, is one trial (``scans_published``). It is
  answered in time (``scans_answered_in_time``) when a command made on the plan of that scan
  (``Twist2D.plan_stamp`` equal to its stamp) was taken by sim_world within one scan period
  of the stamp, in sim time. Every other trial is a miss: answered late
  (``scans_answered_late``), or never (``scans_unanswered``: overwritten in the agent's
  newest-only inbox, answered holding, refused, its command lost or overtaken; of those,
  ``scans_superseded`` were followed by a command on a newer scan's plan first).
  ``end_to_end_miss_rate`` = 1 - in time / published; ``end_to_end_latency_ms_median`` /
  ``_p99``: sim time at which sim_world took the first answering command minus the scan's
  stamp, over the answered trials (late ones included), so queueing anywhere shows.
  ``scans_excluded``: scans in the window of robots whose agent was not alive or that had
  arrived (not trials);
* ``deadline_miss_rate``: as the agents count it (their AgentStatus): plans that finished
  more than one scan period after the agent took the scan from its inbox, over the plans
  made; a scan overwritten in the inbox, answered holding or never planned counts in
  neither, and time in the inbox before it was taken is not in it;
* ``latency_ms_median`` / ``latency_ms_p99``: from the agent taking the scan from its inbox
  to its first command on the new plan, as each agent measures it; the median of the agents'
  medians and the largest p99 (whole run, no warm-up);
* ``cpu_per_agent`` (fraction of one core, mean over agents), ``rss_mb_per_agent`` (median),
  the same for sim_world, mocap_bridge and the launcher, over each process's life after the
  first ``--warmup`` s of it;
* ``collisions`` and ``finished`` (every robot arrived) from the run's metrics.json, and
  sim_world's own real-time factor from its log.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import subprocess
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import zenoh

from deploy.bench.common import (
    ProcSample,
    child_argvs,
    int_list,
    machine_info,
    proc_sample,
    role_of,
    wait_port,
)
from deploy.run.processes import insetnav_argv
from schemas.codec import decode
from schemas.connect import ConnectOptions, free_port, zenoh_config
from schemas.errors import DecodeError
from schemas.keys import DEFAULT_NAMESPACE, KeySpace
from schemas.messages import AgentStatus
from sim_world.monitor.scan_answers import read_outcomes, summarize

__all__ = ["add_arguments", "positive_seconds", "run", "seconds"]

_RT = re.compile(r"stepped ([\d.]+) s sim time in ([\d.]+) s wall: ([\d.]+)x real time")


def _children(parent: int) -> dict[int, str]:
    """Direct children of ``parent`` that are ``insetnav`` processes, with their roles."""
    roles = {pid: role_of(argv) for pid, argv in child_argvs(parent).items()}
    return {pid: role for pid, role in roles.items() if role is not None}


@dataclass
class _Watch:
    """Samples of every process of one run, keyed by pid."""

    roles: dict[int, str] = field(default_factory=dict)
    samples: dict[int, list[ProcSample]] = field(default_factory=dict)
    statuses: dict[str, AgentStatus] = field(default_factory=dict)

    def sample(self, launcher: int) -> None:
        self.roles.update(_children(launcher))
        self.roles.setdefault(launcher, "launcher")
        for pid in self.roles:
            s = proc_sample(pid)
            if s is not None:
                self.samples.setdefault(pid, []).append(s)

    def on_status(self, sample: zenoh.Sample) -> None:
        try:
            st = decode(sample.payload.to_bytes(), AgentStatus)
        except DecodeError:
            return
        self.statuses[st.robot_id] = st


def _usage(watch: _Watch, role: str, warmup_s: float) -> tuple[float, float, float, int]:
    """Per process of ``role``: mean CPU (cores) after warm-up, median RSS/PSS MB, threads."""
    cpu, rss, pss, threads = [], [], [], []
    for pid, samples in watch.samples.items():
        if watch.roles.get(pid) != role or len(samples) < 2:
            continue
        t_first = samples[0].t + warmup_s
        window = [s for s in samples if s.t >= t_first] or samples[-2:]
        if len(window) < 2:
            window = samples[-2:]
        dt = window[-1].t - window[0].t
        if dt > 0:
            cpu.append((window[-1].cpu_s - window[0].cpu_s) / dt)
        rss.append(float(np.median([s.rss_mb for s in window])))
        known = [s.pss_mb for s in window if not math.isnan(s.pss_mb)]
        pss.append(float(np.median(known)) if known else float("nan"))
        threads.append(max(s.threads for s in window))
    if not cpu:
        return float("nan"), float("nan"), float("nan"), 0
    known = [x for x in pss if not math.isnan(x)]
    pss_mb = float(np.median(known)) if known else float("nan")
    return float(np.mean(cpu)), float(np.median(rss)), pss_mb, max(threads)


def _run_case(n: int, duration: float | None, warmup_s: float, out: Path) -> dict[str, object]:
    port = free_port()
    argv = insetnav_argv("up", "--agents", str(n), "--headless", "--out", str(out),
                         "--port", str(port))
    if duration is not None:
        argv += ["--timeout", str(duration)]
    watch = _Watch()
    keys = KeySpace(DEFAULT_NAMESPACE)
    started = time.monotonic()
    with (out.parent / f"up_{n}.log").open("wb") as log:
        launcher = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL)
        try:
            session = None
            if wait_port(port, 30.0):
                config = zenoh_config(ConnectOptions(connect=(f"tcp/127.0.0.1:{port}",)))
                session = zenoh.open(config)
                session.declare_subscriber(keys.robot_status("*"), watch.on_status)
            while launcher.poll() is None:
                watch.sample(launcher.pid)
                time.sleep(1.0)
        finally:
            if launcher.poll() is None:
                launcher.terminate()
                launcher.wait(30)
            if session is not None:
                session.close()
    wall = time.monotonic() - started
    return _row(n, watch, warmup_s, out, wall, launcher.returncode)


def _row(n: int, watch: _Watch, warmup_s: float, out: Path, wall: float,
         code: int) -> dict[str, object]:
    metrics_file = out / "metrics.json"
    metrics = json.loads(metrics_file.read_text()) if metrics_file.exists() else {}
    st = list(watch.statuses.values())
    plans = sum(s.plans for s in st)
    misses = sum(s.deadline_misses for s in st)
    lat = [s.latency_ms_median for s in st if s.plans]
    lat99 = [s.latency_ms_p99 for s in st if s.plans]
    row: dict[str, object] = {
        "agents": n,
        "deadline_miss_rate": misses / plans if plans else float("nan"),
        "deadline_misses": misses, "plans": plans, "agents_reporting": len(st),
        "latency_ms_median": float(np.median(lat)) if lat else float("nan"),
        "latency_ms_p99": float(max(lat99)) if lat99 else float("nan"),
        "compute_ms_median": float(np.median([s.compute_ms_median for s in st if s.plans]))
        if lat else float("nan"),
    }
    for role, prefix in (("agent", "agent"), ("sim_world", "sim_world"),
                         ("mocap_bridge", "mocap_bridge"), ("launcher", "launcher")):
        cpu, rss, pss, threads = _usage(watch, role, warmup_s)
        row[f"cpu_per_{prefix}"] = cpu
        row[f"rss_mb_per_{prefix}"] = rss
        row[f"pss_mb_per_{prefix}"] = pss
        row[f"threads_per_{prefix}"] = threads
    log = out / "logs" / "sim_world.log"
    m = _RT.search(log.read_text()) if log.exists() else None
    row["sim_real_time_factor"] = float(m.group(3)) if m else float("nan")
    row["sim_time_s"] = float(m.group(1)) if m else float("nan")
    row["wall_s"] = wall
    row["collisions"] = int(metrics.get("n_collisions", -1))
    row["finished"] = bool(metrics.get("success", False)) or (
        all(r.get("reached") for r in metrics.get("robots", {}).values())
        and bool(metrics.get("robots")))
    row["exit_code"] = code
    row["out"] = str(out)
    return {"agents": n, **_end_to_end(out, metrics, warmup_s), **row}  # e2e first


def _end_to_end(out: Path, metrics: dict, warmup_s: float) -> dict[str, object]:
    """The scan trials of the run folder ``out`` from ``warmup_s`` s of sim time to the end
    of the run (module docstring); NaN rates and zero counts without scan_answers.csv."""
    path = out / "scan_answers.csv"
    end_s = (metrics.get("scan_answers") or {}).get("end_s")
    rows = read_outcomes(path) if path.exists() else []
    s = summarize(rows, warmup_s, math.inf if end_s is None else float(end_s))
    return {
        "scans_published": s["trials"], "scans_answered_in_time": s["on_time"],
        "end_to_end_miss_rate": s["miss_rate"],
        "end_to_end_latency_ms_median": s["latency_ms_median"],
        "end_to_end_latency_ms_p99": s["latency_ms_p99"],
        "scans_answered_late": s["late"],
        "scans_unanswered": s["superseded"] + s["unanswered"],
        "scans_superseded": s["superseded"],
        "scans_excluded": s["published"] - s["trials"],
    }


def run(args: argparse.Namespace) -> int:
    before = machine_info()
    cases = []
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.out) if args.out else Path(tmp)
        for n in args.agents:
            case_dir = root / f"crowd{n}"
            case_dir.parent.mkdir(parents=True, exist_ok=True)
            cases.append(_run_case(n, args.duration, args.warmup, case_dir))
    report = {"machine": before, "loadavg_after": machine_info()["loadavg"], "cases": cases}
    if args.json:  # NaN (nothing measured) as null: plain JSON
        print(json.dumps({**report, "cases": [_nulls(c) for c in cases]}))
        return 0
    m = report["machine"]
    print(f"machine: {m['cpu']}, {m['cores']} cores, load {m['loadavg']} -> "
          f"{report['loadavg_after']}")
    print(f"end to end (sim_world's side, sim time >= {args.warmup:g} s): a scan is on time "
          "when a command on its plan reached sim_world within one scan period")
    print(f"{'N':>3} {'scans':>6} {'in time':>7} {'late':>5} {'never':>6} {'miss%':>6} "
          f"{'e2e med':>7} {'p99':>6} | agents' own: {'miss%':>6} {'plans':>6} "
          f"{'lat med':>7} {'p99':>6} | {'cpu/ag':>6} {'rss/ag':>6} {'pss/ag':>6} "
          f"{'cpu sim':>7} {'rss sim':>7} {'rt x':>5} {'coll':>4} {'done':>4}")
    for c in cases:
        print(f"{c['agents']:>3} {c['scans_published']:>6} {c['scans_answered_in_time']:>7} "
              f"{c['scans_answered_late']:>5} {c['scans_unanswered']:>6} "
              f"{100 * c['end_to_end_miss_rate']:6.2f} "
              f"{c['end_to_end_latency_ms_median']:7.1f} {c['end_to_end_latency_ms_p99']:6.1f} "
              f"| {'':>12} {100 * c['deadline_miss_rate']:6.2f} {c['plans']:>6} "
              f"{c['latency_ms_median']:7.2f} {c['latency_ms_p99']:6.1f} | "
              f"{c['cpu_per_agent']:6.3f} {c['rss_mb_per_agent']:6.1f} "
              f"{c['pss_mb_per_agent']:6.1f} {c['cpu_per_sim_world']:7.3f} "
              f"{c['rss_mb_per_sim_world']:7.1f} {c['sim_real_time_factor']:5.2f} "
              f"{c['collisions']:>4} {'yes' if c['finished'] else 'no':>4}")
    return 0


def _nulls(row: dict[str, object]) -> dict[str, object]:
    return {k: None if isinstance(v, float) and math.isnan(v) else v for k, v in row.items()}


def seconds(text: str) -> float:
    """A finite number of seconds >= 0 (argparse type: a bad one is refused before any run)."""
    value = float(text)
    if not 0.0 <= value < math.inf:
        raise argparse.ArgumentTypeError(f"expected a finite number of seconds >= 0, got {text}")
    return value


def positive_seconds(text: str) -> float:
    """A finite number of seconds > 0 (argparse type)."""
    value = seconds(text)
    if value == 0.0:
        raise argparse.ArgumentTypeError(f"expected a number of seconds > 0, got {text}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--agents", type=int_list, default=[16, 32, 64],
                        help="crowd sizes, comma-separated (default 16,32,64)")
    parser.add_argument("--duration", type=positive_seconds,
                        help="sim seconds per run (default: the circle swap's own limit)")
    parser.add_argument("--warmup", type=seconds, default=5.0,
                        help="seconds left out of the figures: of each process's life for CPU, "
                             "of sim time for the end-to-end scan counts (default 5)")
    parser.add_argument("--out", help="keep the run folders here (default: a temporary folder)")

