"""``insetnav bench soak``: a long lockstep patrol run; does any process of the run grow?

One ``insetnav up --headless --no-record`` of a small scenario, forced to lockstep with
``[sim] patrol = true`` (every robot that arrives is sent back to the other end of its route,
so the robots keep driving) and a sim duration far beyond the soak, stopped by the bench
(SIGTERM to the launcher) after ``--minutes`` of wall time counted from the sim's first clock
tick. No recorder: its file and buffers grow by design and would hide the rest.
The default scenario is ``paper4`` (random starts and goals): its robots keep patrolling,
whereas ``reshuffle5``'s way back (every path through the centre) jams within a few minutes.

Every ``--sample-s`` seconds the bench reads /proc (:func:`deploy.bench.common.proc_sample`)
for every process of the run: the launcher (with the embedded router), sim_world,
mocap_bridge and each agent; and it notes the sim time of the newest ``NS/sim/clock``.
Per process it reports, over a *start window* (``--window-s`` seconds right after a
``--warmup-s`` warm-up) and an *end window* (the last ``--window-s`` seconds):

* RSS at start and end (median of the window's samples, MB) and the growth in %;
* CPU % (of one core) over each window, and the CPU seconds used over the whole soak;

and for the run: the sim-time real-time factor (whole soak and both windows), legs and laps
per robot (the launcher's ``patrol`` block of metrics.json), collisions. The soak passes
when every process was alive at the end and no RSS grew by ``--max-growth`` % or more.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import zenoh

from deploy.bench.common import (
    ProcSample,
    child_argvs,
    machine_info,
    proc_sample,
    role_of,
    wait_port,
)
from deploy.run.launcher import scenario_path, write_scenario
from deploy.run.processes import insetnav_argv
from schemas.codec import decode
from schemas.connect import ConnectOptions, free_port, zenoh_config
from schemas.errors import DecodeError, ScenarioError, UsageError
from schemas.keys import DEFAULT_NAMESPACE, KeySpace
from schemas.messages import Clock
from schemas.scenario import Scenario, load_scenario, scenario_from_mapping

__all__ = ["Window", "add_arguments", "growth_pct", "run", "soak_scenario", "window_stats"]

#: sim duration of a soak (s): far beyond any soak, so only the bench ends the run
SOAK_DURATION_S = 1.0e6
_START_TIMEOUT_S = 120.0  # wall time for the run to come up (first sim clock tick)


@dataclass(frozen=True)
class Window:
    """One process over one window: median RSS (MB), CPU % of one core, sample count."""

    rss_mb: float
    cpu_pct: float
    samples: int


def window_stats(samples: Sequence[ProcSample], t0: float, t1: float) -> Window | None:
    """The samples with ``t0 <= t <= t1``; None with fewer than two (no CPU rate then)."""
    inside = [s for s in samples if t0 <= s.t <= t1]
    if len(inside) < 2:
        return None
    dt = inside[-1].t - inside[0].t
    cpu = 100.0 * (inside[-1].cpu_s - inside[0].cpu_s) / dt if dt > 0 else math.nan
    return Window(float(np.median([s.rss_mb for s in inside])), cpu, len(inside))


def growth_pct(start: float, end: float) -> float:
    """``100 * (end - start) / start``; NaN when ``start`` is not a positive number."""
    if not (math.isfinite(start) and start > 0.0 and math.isfinite(end)):
        return math.nan
    return 100.0 * (end - start) / start


def soak_scenario(scenario: Scenario) -> Scenario:
    """``scenario`` in lockstep, patrolling, for :data:`SOAK_DURATION_S` (validated again:
    patrol needs every start and goal apart)."""
    data = scenario.model_dump(mode="json", exclude_none=True)
    data.pop("generate", None)  # robots are already expanded
    data.update(lockstep=True, duration_s=SOAK_DURATION_S)
    data["sim"] = {**data.get("sim", {}), "patrol": True}
    return scenario_from_mapping(data, source=f"soak of {scenario.name}")


def _name(pid: int, argv: list[str], launcher: int) -> str | None:
    """The report name of a run process: launcher, sim_world, mocap_bridge, agent_ID."""
    if pid == launcher:
        return "launcher"
    role = role_of(argv)
    if role == "agent" and "--id" in argv[:-1]:
        return f"agent_{argv[argv.index('--id') + 1]}"
    return role


@dataclass
class _Soak:
    """What the bench saw: samples per process name, sim time per sampling tick."""

    pids: dict[str, int] = field(default_factory=dict)
    samples: dict[str, list[ProcSample]] = field(default_factory=dict)
    ticks: list[tuple[float, float]] = field(default_factory=list)  # (wall, sim time)
    clock: tuple[float, float] | None = None  # newest (wall, sim time)
    last_round: set[str] = field(default_factory=set)  # names sampled in the newest round
    ended_early: bool = False  # the run ended before the bench stopped it

    def on_clock(self, sample: zenoh.Sample) -> None:
        try:
            msg = decode(sample.payload.to_bytes(), Clock)
        except DecodeError:
            return
        self.clock = (time.monotonic(), msg.stamp)

    def sample(self, launcher: int) -> None:
        argvs = {launcher: [], **child_argvs(launcher)}
        self.last_round = set()
        for pid, argv in argvs.items():
            name = _name(pid, argv, launcher)
            if name is None or self.pids.setdefault(name, pid) != pid:
                continue  # not a run process, or a restarted one (its old pid is reported)
            s = proc_sample(pid)
            if s is not None:
                self.samples.setdefault(name, []).append(s)
                self.last_round.add(name)
        if self.clock is not None:
            self.ticks.append((time.monotonic(), self.clock[1]))


def _run_soak(scenario_file: Path, run_dir: Path, args: argparse.Namespace) -> tuple[_Soak, float,
                                                                                      float, int]:
    """Start the run, sample it for ``args.minutes``, stop it; (soak, t0, t_end, exit code)."""
    port = free_port()
    argv = insetnav_argv("up", str(scenario_file), "--headless", "--no-record",
                         "--out", str(run_dir), "--port", str(port))
    soak = _Soak()
    keys = KeySpace(DEFAULT_NAMESPACE)
    t0 = t_end = math.nan
    with (run_dir.parent / "up.log").open("wb") as log:
        launcher = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL)
        session = None
        try:
            if wait_port(port, _START_TIMEOUT_S):
                config = zenoh_config(ConnectOptions(connect=(f"tcp/127.0.0.1:{port}",)))
                session = zenoh.open(config)
                session.declare_subscriber(keys.sim_clock(), soak.on_clock)
            deadline = time.monotonic() + _START_TIMEOUT_S
            while soak.clock is None and launcher.poll() is None and time.monotonic() < deadline:
                time.sleep(0.1)
            if soak.clock is not None:
                t0 = time.monotonic()
                stop_at = t0 + 60.0 * args.minutes
                tick = t0
                while launcher.poll() is None:
                    soak.sample(launcher.pid)
                    t_end = time.monotonic()
                    if tick >= stop_at:
                        break
                    tick = min(tick + args.sample_s, stop_at)
                    time.sleep(max(0.0, tick - time.monotonic()))
                soak.ended_early = launcher.poll() is not None
        finally:
            if launcher.poll() is None:
                launcher.terminate()
                try:
                    launcher.wait(120)
                except subprocess.TimeoutExpired:
                    launcher.kill()
                    launcher.wait()
            if session is not None:
                session.close()
    return soak, t0, t_end, int(launcher.returncode)


def _rtf(ticks: list[tuple[float, float]], t0: float, t1: float) -> float:
    inside = [(w, s) for w, s in ticks if t0 <= w <= t1]
    if len(inside) < 2 or inside[-1][0] <= inside[0][0]:
        return math.nan
    return (inside[-1][1] - inside[0][1]) / (inside[-1][0] - inside[0][0])


def _report(soak: _Soak, t0: float, t_end: float, code: int, run_dir: Path,
            args: argparse.Namespace, expected: list[str]) -> dict[str, object]:
    start = (t0 + args.warmup_s, t0 + args.warmup_s + args.window_s)
    end = (t_end - args.window_s, t_end)
    processes: dict[str, dict[str, object]] = {}
    for name in expected + sorted(set(soak.samples) - set(expected)):
        samples = soak.samples.get(name, [])
        first, last = window_stats(samples, *start), window_stats(samples, *end)
        alive = name in soak.last_round and not soak.ended_early
        rss0 = first.rss_mb if first else math.nan
        rss1 = last.rss_mb if last else math.nan
        growth = growth_pct(rss0, rss1)
        processes[name] = {
            "pid": soak.pids.get(name), "samples": len(samples), "alive_at_end": alive,
            "rss_mb_start": rss0, "rss_mb_end": rss1, "rss_growth_pct": growth,
            "cpu_pct_start": first.cpu_pct if first else math.nan,
            "cpu_pct_end": last.cpu_pct if last else math.nan,
            "cpu_s_soak": samples[-1].cpu_s - samples[0].cpu_s if samples else math.nan,
            "pass": alive and growth < args.max_growth,
            "timeline": [[round(s.t - t0, 3), round(s.rss_mb, 3), round(s.cpu_s, 3)]
                         for s in samples],
        }
    metrics_file = run_dir / "metrics.json"
    metrics = json.loads(metrics_file.read_text()) if metrics_file.exists() else {}
    patrol = metrics.get("patrol", {})
    return {
        "scenario": args.scenario, "minutes": args.minutes, "sample_s": args.sample_s,
        "warmup_s": args.warmup_s, "window_s": args.window_s, "max_growth_pct": args.max_growth,
        "start_window_s": [args.warmup_s, args.warmup_s + args.window_s],
        "end_window_s": [end[0] - t0, end[1] - t0], "soak_wall_s": t_end - t0,
        "sim_time_s": soak.ticks[-1][1] - soak.ticks[0][1] if soak.ticks else math.nan,
        "real_time_factor": _rtf(soak.ticks, t0, t_end),
        "real_time_factor_start": _rtf(soak.ticks, *start),
        "real_time_factor_end": _rtf(soak.ticks, *end),
        "legs": patrol.get("legs", {}), "laps": patrol.get("laps", {}),
        "collisions": int(metrics.get("n_collisions", -1)), "exit_code": code,
        "ended_early": soak.ended_early, "processes": processes, "run": str(run_dir),
        "pass": not soak.ended_early and set(expected) <= set(processes)
        and all(p["pass"] for p in processes.values()),
    }


def _markdown(report: dict[str, object]) -> str:
    m = report["machine"]
    lines = [f"# soak: {report['scenario']}, {report['minutes']} min",
             "", f"machine: {_machine_line(m, report['loadavg_after'])}", "",
             f"RSS and CPU start window: {report['start_window_s'][0]:.0f}-"
             f"{report['start_window_s'][1]:.0f} s after the first sim tick (warm-up before "
             f"it); end window: the last {report['window_s']:.0f} s.", "",
             "| process | RSS start MB | RSS end MB | growth % | CPU % start | CPU % end "
             "| CPU s | pass |", "|---|---|---|---|---|---|---|---|"]
    for name, p in report["processes"].items():
        lines.append(f"| {name} | {p['rss_mb_start']:.1f} | {p['rss_mb_end']:.1f} | "
                     f"{p['rss_growth_pct']:+.2f} | {p['cpu_pct_start']:.1f} | "
                     f"{p['cpu_pct_end']:.1f} | {p['cpu_s_soak']:.1f} | "
                     f"{'yes' if p['pass'] else 'NO'} |")
    lines += ["", _summary(report), ""]
    return "\n".join(lines)


def _machine_line(m: dict[str, object], load_after: object) -> str:
    return (f"{m['cpu']}, {m['cores']} cores, {m['platform']}, Python {m['python']}, "
            f"load {m['loadavg']} -> {load_after}")


def _summary(report: dict[str, object]) -> str:
    laps = ", ".join(f"{rid} {n}" for rid, n in report["laps"].items())
    return (f"{report['soak_wall_s']:.0f} s wall, {report['sim_time_s']:.0f} s sim time, "
            f"real-time factor {report['real_time_factor']:.2f} (start "
            f"{report['real_time_factor_start']:.2f}, end {report['real_time_factor_end']:.2f}); "
            f"laps {laps or '-'}; collisions {report['collisions']}; "
            f"{'PASS' if report['pass'] else 'FAIL'} (RSS growth < "
            f"{report['max_growth_pct']:g} % for every process)")


def _print_table(report: dict[str, object]) -> None:
    from rich import box
    from rich.console import Console
    from rich.table import Table

    table = Table(title=f"soak {report['scenario']}: RSS (MB) and CPU per process",
                  box=box.SIMPLE_HEAD)
    for col in ("process", "pid", "RSS start", "RSS end", "growth %", "CPU% start",
                "CPU% end", "CPU s", "pass"):
        table.add_column(col, justify="left" if col == "process" else "right", no_wrap=True)
    for name, p in report["processes"].items():
        table.add_row(name, str(p["pid"]), f"{p['rss_mb_start']:.1f}", f"{p['rss_mb_end']:.1f}",
                      f"{p['rss_growth_pct']:+.2f}", f"{p['cpu_pct_start']:.1f}",
                      f"{p['cpu_pct_end']:.1f}", f"{p['cpu_s_soak']:.1f}",
                      "yes" if p["pass"] else "[red]NO[/red]")
    console = Console()
    console.print(f"machine: {_machine_line(report['machine'], report['loadavg_after'])}")
    console.print(table)
    console.print(_summary(report), markup=False)


def _clean(value: object) -> object:
    """NaN as None, all the way down (plain JSON)."""
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_clean(v) for v in value]
    return None if isinstance(value, float) and math.isnan(value) else value


def _check(args: argparse.Namespace) -> str | None:
    total = 60.0 * args.minutes
    if not (args.minutes > 0 and args.sample_s > 0 and args.window_s > 0
            and args.warmup_s >= 0 and args.max_growth > 0):
        return "--minutes, --sample-s, --window-s and --max-growth must be > 0, --warmup-s >= 0"
    if args.warmup_s + args.window_s > total:
        return f"--warmup-s + --window-s ({args.warmup_s + args.window_s:g} s) exceed the soak"
    if args.window_s < 2 * args.sample_s:
        return "--window-s must hold at least two samples (>= 2 * --sample-s)"
    return None


def run(args: argparse.Namespace) -> int:
    problem = _check(args)
    try:
        scenario = soak_scenario(load_scenario(scenario_path(args.scenario)))
    except ScenarioError as err:
        problem = problem or str(err)
    if problem:
        raise UsageError(problem)
    before = machine_info()
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.out) if args.out else Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        scenario_file = write_scenario(scenario, root / "soak_scenario.toml")
        expected = (["launcher", "sim_world", "mocap_bridge"]
                    + [f"agent_{r.id}" for r in scenario.robots])
        soak, t0, t_end, code = _run_soak(scenario_file, root / "run", args)
        if math.isnan(t0):
            print(f"insetnav bench soak: the run did not come up; see {root / 'up.log'}",
                  file=sys.stderr)
            return 1
        report = {"machine": before, "loadavg_after": machine_info()["loadavg"],
                  **_report(soak, t0, t_end, code, root / "run", args, expected)}
        clean = _clean(report)
        if args.out:
            (root / "soak.json").write_text(json.dumps(clean, indent=1))
            (root / "soak.md").write_text(_markdown(report))
    if args.json:
        print(json.dumps(clean))
    else:
        _print_table(report)
    return 0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--minutes", type=float, default=30.0,
                        help="wall minutes of soak after the sim's first tick (default 30)")
    parser.add_argument("--scenario", default="paper4",
                        help="ready scenario name or file; run in lockstep with patrol "
                        "(default paper4)")
    parser.add_argument("--sample-s", type=float, default=5.0,
                        help="seconds between /proc samples (default 5)")
    parser.add_argument("--warmup-s", type=float, default=60.0,
                        help="seconds after the first sim tick before the start window "
                        "(default 60)")
    parser.add_argument("--window-s", type=float, default=60.0,
                        help="length of the start and end windows, s (default 60)")
    parser.add_argument("--max-growth", type=float, default=5.0,
                        help="RSS growth (%%) at or above which a process fails (default 5)")
    parser.add_argument("--out", help="keep the run, soak.json and soak.md here "
                        "(default: a temporary folder, nothing kept)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
