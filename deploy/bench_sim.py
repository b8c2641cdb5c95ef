"""``insetnav bench sim``: one full LiDAR scan round and one physics step, per crowd size.

The world is the circle swap of :func:`schemas.scenario.circle_swap_scenario` (N robots,
walls on the bounds). Between measurements every robot drives a slow random arc, so scans
are taken of a crowd in motion, not only of the start ring. Per case:

* a scan round: ``World.scans`` for every robot (what sim_world does each LiDAR instant);
* ``cast_scans`` alone on the same poses, and the brute-force ``cast_scans_dense``
  (robots x beams x primitives) beside it in the same run, for the speed-up;
* a physics step: ``World.step`` (integration, walkers, metrics and contacts).

Wall time (``perf_counter_ns``) and process CPU time are both reported: on a shared machine
wall time includes time other processes held the core, CPU time does not.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from collections.abc import Callable

import numpy as np

from schemas.scenario import Scenario, circle_swap_scenario
from sim_world.build import world_from_scenario
from sim_world.lidar import cast_scans, cast_scans_dense
from sim_world.world import World

__all__ = ["add_arguments", "bench_case", "int_list", "machine_info", "run", "spread"]

_STEPS_PER_ROUND = 20  # physics steps between scan rounds (0.2 s at 100 Hz)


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


def spread(samples_ms: np.ndarray, prefix: str) -> dict[str, float]:
    """``prefix_median``, ``_p10``, ``_p90`` and ``_min`` of samples (ms)."""
    s = np.asarray(samples_ms, dtype=np.float64)
    return {f"{prefix}_median": float(np.median(s)), f"{prefix}_p10": float(np.percentile(s, 10)),
            f"{prefix}_p90": float(np.percentile(s, 90)), f"{prefix}_min": float(s.min())}


def _timed(fn: Callable[[], object]) -> tuple[float, float]:
    """(wall ms, process CPU ms) of one call."""
    w0, c0 = time.perf_counter_ns(), time.process_time_ns()
    fn()
    return (time.perf_counter_ns() - w0) / 1e6, (time.process_time_ns() - c0) / 1e6


def _scenario(robots: int, beams: int) -> Scenario:
    base = circle_swap_scenario(robots, seed=0)
    sensor = base.sensor.model_copy(update={"beams": beams})
    return base.model_copy(update={"sensor": sensor})


def _drive(world: World, rng: np.random.Generator) -> None:
    """Give every robot a slow random arc (0.1 m/s, |omega| <= 0.5 rad/s)."""
    for rid in world.ids:
        world.set_command(rid, 0.1, float(rng.uniform(-0.5, 0.5)))


def bench_case(robots: int, beams: int, rounds: int, reference_every: int) -> dict[str, object]:
    """Measure one crowd size; returns the JSON row (times in ms)."""
    world = world_from_scenario(_scenario(robots, beams), np.random.default_rng(0))
    rng = np.random.default_rng(1)
    ids = world.ids
    lidar = world.lidar
    scan_w, scan_c, cast_w, dense_w, cast_pair, step_w, step_c = [], [], [], [], [], [], []
    _drive(world, rng)
    world.scans(ids)  # warm-up (first calls allocate)
    world.step()
    for k in range(rounds):
        _drive(world, rng)
        for _ in range(_STEPS_PER_ROUND):
            w, c = _timed(world.step)
            step_w.append(w)
            step_c.append(c)
        w, c = _timed(lambda: world.scans(ids))
        scan_w.append(w)
        scan_c.append(c)
        snap = world.snapshot()
        idx = np.arange(len(ids))
        discs = np.column_stack([snap.poses[:, :2], snap.radii])
        args = (snap.poses, lidar, discs, idx, world.smap, None)
        w, _ = _timed(lambda a=args: cast_scans(*a))
        cast_w.append(w)
        if k % reference_every == 0:
            d, _ = _timed(lambda a=args: cast_scans_dense(*a))
            dense_w.append(d)
            cast_pair.append(w)
    row: dict[str, object] = {"robots": robots, "beams": beams, "rounds": rounds,
                              "steps": len(step_w)}
    row.update(spread(np.array(scan_w), "scan_round_ms"))
    row["scan_round_cpu_ms_median"] = float(np.median(scan_c))
    row.update(spread(np.array(cast_w), "cast_ms"))
    row["dense_cast_ms_median"] = float(np.median(dense_w))
    # ratio of medians over the rounds where both ran, back to back on the same poses
    row["speedup_vs_dense"] = float(np.median(dense_w) / np.median(cast_pair))
    row.update(spread(np.array(step_w), "physics_step_ms"))
    row["physics_step_cpu_ms_median"] = float(np.median(step_c))
    row["collisions"] = len(world.metrics.collisions)
    return row


def run(args: argparse.Namespace) -> int:
    before = machine_info()
    cases = [bench_case(n, b, args.rounds, args.reference_every)
             for n in args.robots for b in args.beams]
    report = {"machine": before, "loadavg_after": machine_info()["loadavg"], "cases": cases}
    if args.json:
        print(json.dumps(report))
        return 0
    m = report["machine"]
    print(f"machine: {m['cpu']}, {m['cores']} cores, {m['platform']}, numpy {m['numpy']}, "
          f"load {m['loadavg']} -> {report['loadavg_after']}")
    print(f"{'robots':>6} {'beams':>5} | {'scan round ms':>22} | {'cast':>6} {'dense':>7} "
          f"{'x':>5} | {'physics step ms':>22}")
    print(f"{'':>6} {'':>5} | {'median':>7} {'p10':>6} {'p90':>7} | {'median':>6} "
          f"{'median':>7} {'':>5} | {'median':>7} {'p10':>6} {'p90':>7}")
    for c in cases:
        print(f"{c['robots']:>6} {c['beams']:>5} | {c['scan_round_ms_median']:7.3f} "
              f"{c['scan_round_ms_p10']:6.3f} {c['scan_round_ms_p90']:7.3f} | "
              f"{c['cast_ms_median']:6.3f} {c['dense_cast_ms_median']:7.2f} "
              f"{c['speedup_vs_dense']:5.1f} | {c['physics_step_ms_median']:7.3f} "
              f"{c['physics_step_ms_p10']:6.3f} {c['physics_step_ms_p90']:7.3f}")
    return 0


def int_list(text: str) -> list[int]:
    """``"8,32,64"`` -> [8, 32, 64]; every entry >= 1 (argparse type)."""
    try:
        values = [int(x) for x in text.split(",") if x.strip()]
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"expected integers like 8,32,64, got {text!r}") from exc
    if not values or min(values) < 1:
        raise argparse.ArgumentTypeError(f"expected integers >= 1, got {text!r}")
    return values


def _positive(text: str) -> int:
    value = int(text)  # argparse turns a ValueError into "invalid value"
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text}")
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--robots", type=int_list, default=[8, 32, 64],
                        help="crowd sizes, comma-separated (default 8,32,64)")
    parser.add_argument("--beams", type=int_list, default=[360],
                        help="beams per scan, comma-separated (default 360)")
    parser.add_argument("--rounds", type=_positive, default=50,
                        help=f"scan rounds per case, {_STEPS_PER_ROUND} physics steps each "
                             "(default 50)")
    parser.add_argument("--reference-every", type=_positive, default=5,
                        help="time the brute-force cast every this many rounds (default 5)")
