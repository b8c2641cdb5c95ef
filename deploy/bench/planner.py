"""``insetnav bench planner``: planner-only time per plan, and the agent's whole per-scan work.

Two figures, labelled as they are measured:

* **planner-only** (``cases[].median_ms``, ``p90_ms``, ``p99_ms``): one
  ``Navigator.on_scan`` + ``Navigator.on_pose`` (scan preprocessing, D for every
  direction, the waypoint, its adoption in the world frame, one control command) on a
  synthetic room (:func:`make_scene`) whose moving beams come with *perfect* per-beam
  velocities: no perception, no message handling. ``ratio`` compares it with the baseline
  anyone can check, ``baseline_ms``: one vectorised float64 numpy evaluation of the static
  rule at 360 beams, ``a = rho cos(theta_m - theta_n) + r``, the masked ratio ``b / (2a)``
  and its min over the measurements, for 361 directions x 360 points.
* **whole per-scan: perception + planning** (``per_scan_ms_median``, ``per_scan_ms_p99``):
  ``AgentRuntime.on_scan``, the call an agent process makes when a LaserScan arrives (scan
  checks, the perception update that tracks moving neighbours, planning, the PlanInfo), on
  real scans of a crowded run: :data:`deploy.bench.scan_sequence.CROWDED` (swap16, seed 1,
  robots r1-r4, scans stamped in [7, 10) s, 60 scans), each timed scan replayed on the
  runtime state the run had and checked to give the run's plan. ``per_scan`` says what ran.
* **whole per-scan among people** (``per_scan_people_ms_median``, ``_p99``,
  ``per_scan_people``): the same on :data:`deploy.bench.scan_sequence.PEOPLE`
  (hall_straight, seed 0, robots r1 r2 r4 r5, scans stamped in [10, 20) s, 200 scans), where
  the look-ahead and the people rule run.

* **whole per-scan by policy** (``per_scan_by_policy``): the same figure for each policy
  (invariant_set, decoupled, orca, dwa) on the same scans and poses; the run's own policy is
  checked against the run, the others are fed its inputs open loop and do their own work.

On the crowded scans the whole per-scan time is several times the planner-only figure:
the perception update is a little over half of it on the 2-core development machine.
"""

from __future__ import annotations

import argparse
import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from agent.navigator import Navigator
from agent.params import NavigatorParams, VelocityMode
from agent.scan import ScanInput
from deploy.bench.common import machine_info
from deploy.bench.scan_sequence import CROWDED, PEOPLE, ScanSequence, build_sequence, time_per_scan
from deploy.bench.suite_tables import POLICIES

__all__ = ["BenchScene", "PerScan", "add_arguments", "baseline_static", "make_scene", "measure",
           "per_scan_by_policy", "per_scan_report", "render_text", "run", "time_calls"]

_BEAMS = (64, 360, 720, 1440)
_FRACTIONS = (0.0, 0.2)
_MODES: tuple[VelocityMode, ...] = ("speed_only", "direction_only", "worst_case")


@dataclass(frozen=True)
class BenchScene:
    scan: ScanInput
    pose: np.ndarray  # (3,) world
    goal: np.ndarray  # (2,) world


def _ray_circle(theta: np.ndarray, cx: float, cy: float, rad: float) -> np.ndarray:
    """Range (B,) along rays from the origin to a circle; inf where missed."""
    ux, uy = np.cos(theta), np.sin(theta)
    proj = ux * cx + uy * cy
    disc = proj * proj - (cx * cx + cy * cy - rad * rad)
    hit = (disc >= 0.0) & (proj > 0.0)
    t = proj - np.sqrt(np.where(hit, disc, 0.0))
    return np.where(hit & (t > 0.0), t, np.inf)


def make_scene(beams: int, moving_fraction: float, rng: np.random.Generator) -> BenchScene:
    """A room 8 m x 6 m with pillars; ``round(f*B)`` beams hit moving bodies (~10 deg each)."""
    theta = -np.pi + (2.0 * np.pi / beams) * np.arange(beams)
    ux, uy = np.cos(theta), np.sin(theta)
    # walls of a box [-3, 5] x [-2, 4] seen from the origin
    with np.errstate(divide="ignore"):
        tx = np.where(ux > 0, 5.0 / ux, np.where(ux < 0, -3.0 / ux, np.inf))
        ty = np.where(uy > 0, 4.0 / uy, np.where(uy < 0, -2.0 / uy, np.inf))
    ranges = np.minimum(tx, ty)
    for cx, cy, rad in ((1.5, 1.0, 0.2), (-1.0, -1.2, 0.3), (2.5, -1.0, 0.15)):
        ranges = np.minimum(ranges, _ray_circle(theta, cx, cy, rad))
    ranges = np.where(ranges > 8.0, np.inf, ranges)
    velocities = np.zeros((beams, 2))
    n_moving = round(moving_fraction * beams)
    width = max(1, round(beams / 36))
    start = 0
    while n_moving > 0:
        k = min(width, n_moving)
        idx = (start + np.arange(k)) % beams
        dist = rng.uniform(1.2, 3.0)
        half = (k / 2 + 0.5) * 2 * np.pi / beams
        rad = dist * np.sin(half) + 0.01
        bearing = theta[idx].mean() if k > 1 else theta[idx[0]]
        r_hit = _ray_circle(theta[idx], dist * np.cos(bearing), dist * np.sin(bearing), rad)
        ranges[idx] = np.where(np.isfinite(r_hit), r_hit, dist)
        velocities[idx] = rng.uniform(-0.8, 0.8, size=2)
        n_moving -= k
        start += int(beams / max(1, round(moving_fraction * 36))) if moving_fraction else width
    scan = ScanInput(ranges=ranges, angle_min=-np.pi, angle_increment=2.0 * np.pi / beams,
                     velocities=velocities)
    return BenchScene(scan=scan, pose=np.array([0.0, 0.0, 0.3]), goal=np.array([4.0, 3.0]))


def baseline_static(rho: np.ndarray, theta: np.ndarray, directions: np.ndarray,
                    r: float) -> np.ndarray:
    """The reference: naive float64 broadcast of the static rule, min over measurements."""
    a = rho * np.cos(theta - directions[:, None]) + r
    b = rho * rho - r * r
    ratio = np.full(a.shape, np.inf)
    np.divide(b, 2.0 * a, out=ratio, where=a > 0.0)
    return ratio.min(axis=1)


def time_calls(fn: Callable[[], object], n: int, warmup: int) -> np.ndarray:
    """Wall time (ms) of n calls after warm-up, measured with perf_counter_ns."""
    for _ in range(warmup):
        fn()
    out = np.empty(n)
    for i in range(n):
        t0 = time.perf_counter_ns()
        fn()
        out[i] = (time.perf_counter_ns() - t0) / 1e6
    return out


def _plan_case(beams: int, fraction: float, mode: VelocityMode, plans: int,
               warmup: int) -> np.ndarray:
    scene = make_scene(beams, fraction, np.random.default_rng(beams + int(fraction * 100)))
    nav = Navigator(NavigatorParams(velocity_mode=mode))
    nav.set_goal(scene.goal)

    def once() -> None:
        # one stamp for every repeat: the same scene replayed is no-progress, and the
        # stall fallback would otherwise take over after stall_time_s
        nav.on_scan(scene.scan, scene.pose, 0.0)
        nav.on_pose(scene.pose, 0.0)  # with its stamp: the people rule is part of it

    return time_calls(once, plans, warmup)


@dataclass(frozen=True)
class PerScan:
    """Whole per-scan work over a sequence: median and p99 (ms), and what ran (JSON-ready)."""

    median_ms: float
    p99_ms: float
    samples: int
    info: dict[str, object]


def per_scan_report(sequence: ScanSequence, samples: int) -> PerScan:
    """Time at least ``samples`` scans of ``sequence``, in whole passes over its window."""
    passes = max(1, math.ceil(samples / sequence.window_scans()))
    t = time_per_scan(sequence, passes)
    spec = sequence.spec
    moving = [e.plan.n_moving for s in sequence.streams for e in s.window_scans()
              if e.plan is not None]
    info: dict[str, object] = {
        "timed": "AgentRuntime.on_scan (scan checks, perception update, planning, PlanInfo)",
        "scenario": spec.scenario, "seed": spec.seed, "robots": list(spec.robots),
        "window_s": list(spec.window_s), "scans": sequence.window_scans(), "passes": passes,
        "samples": int(t.size), "p90_ms": float(np.percentile(t, 90)),
        "moving_beams_median": float(np.median(moving)) if moving else 0.0,
        "sequence_sha256": sequence.sha256(),
    }
    return PerScan(float(np.median(t)), float(np.percentile(t, 99)), int(t.size), info)


def run(args: argparse.Namespace) -> int:
    report = measure(args.plans, tuple(args.beams) if args.beams else _BEAMS)
    print(json.dumps(report) if args.json else render_text(report))
    return 0


def measure(plans: int, beams_list: tuple[int, ...]) -> dict[str, Any]:
    """Every figure of the bench, as the ``--json`` object: ``plans`` timed calls per
    planner-only case (and at least that many scans per whole per-scan figure) at each of
    ``beams_list`` beams."""
    warmup = max(10, plans // 10)
    params = NavigatorParams()
    rng = np.random.default_rng(0)
    base = make_scene(360, 0.0, rng).scan
    rho = np.clip(np.nan_to_num(base.ranges, posinf=params.range_max), params.range_min,
                  params.range_max)
    theta = base.angles()
    dirs = np.append(theta, 0.5)
    base_ms = float(np.median(time_calls(
        lambda: baseline_static(rho, theta, dirs, params.r_inflated), plans, warmup)))

    cases = [(b, f, "exact") for b in beams_list for f in _FRACTIONS]
    cases += [(360, 0.2, m) for m in _MODES]
    rows = []
    for beams, fraction, mode in cases:
        t = _plan_case(beams, fraction, mode, plans, warmup)
        med = float(np.median(t))
        rows.append({"beams": beams, "moving_fraction": fraction, "mode": mode,
                     "median_ms": med, "p90_ms": float(np.percentile(t, 90)),
                     "p99_ms": float(np.percentile(t, 99)), "ratio": med / base_ms})
    built = time.perf_counter()
    sequence = build_sequence(CROWDED)
    build_s = time.perf_counter() - built
    per_scan = per_scan_report(sequence, plans)
    by_policy = per_scan_by_policy(sequence, plans)
    people = per_scan_report(build_sequence(PEOPLE), plans)
    return {"machine": machine_info(), "baseline_ms": base_ms, "plans": plans, "cases": rows,
            "per_scan_ms_median": per_scan.median_ms, "per_scan_ms_p99": per_scan.p99_ms,
            "per_scan": {**per_scan.info, "build_s": build_s},
            "per_scan_by_policy": by_policy,
            "per_scan_people_ms_median": people.median_ms,
            "per_scan_people_ms_p99": people.p99_ms, "per_scan_people": people.info}


def render_text(report: dict[str, Any]) -> str:
    """The human form of :func:`measure`'s object, every line labelled with what it timed."""
    m, plans = report["machine"], report["plans"]
    per_scan = PerScan(report["per_scan_ms_median"], report["per_scan_ms_p99"],
                       report["per_scan"]["samples"], report["per_scan"])
    people = PerScan(report["per_scan_people_ms_median"], report["per_scan_people_ms_p99"],
                     report["per_scan_people"]["samples"], report["per_scan_people"])
    lines = [
        f"machine: {m['cpu']}, {m['cores']} cores, {m['platform']}, numpy {m['numpy']}, "
        f"load {m.get('loadavg')}",
        f"baseline (static rule, 360 x 361, float64 broadcast): "
        f"{report['baseline_ms']:.3f} ms median",
        "planner-only (Navigator.on_scan + on_pose on a synthetic room, perfect per-beam "
        "velocities, no perception):",
        f"{'beams':>6} {'moving':>6} {'mode':>15} {'median':>8} {'p90':>8} {'p99':>8} "
        f"{'ratio':>6}   (ms, {plans} plans)",
    ]
    lines += [f"{r['beams']:>6} {r['moving_fraction']:>6.1f} {r['mode']:>15} "
              f"{r['median_ms']:8.3f} {r['p90_ms']:8.3f} {r['p99_ms']:8.3f} {r['ratio']:6.2f}"
              for r in report["cases"]]
    lines += [
        f"whole per-scan: perception + planning ({_timed_on(per_scan)}; "
        f"built in {report['per_scan']['build_s']:.1f} s): {_figure(per_scan)}",
        f"whole per-scan among people: perception + planning ({_timed_on(people)}): "
        f"{_figure(people)}",
        "whole per-scan by policy (the same scans and poses, each policy's own work):",
    ]
    lines += [f"{policy:>15} {row['median_ms']:8.3f} ms median {row['p99_ms']:8.3f} ms p99 "
              f"({row['samples']} scans)" for policy, row in report["per_scan_by_policy"].items()]
    return "\n".join(lines)


def _timed_on(report: PerScan) -> str:
    """What a per-scan figure timed, from its ``info``."""
    i = report.info
    window = i["window_s"]
    return (f"AgentRuntime.on_scan on {i['scans']} real scans of {i['scenario']} seed "
            f"{i['seed']}, robots {','.join(i['robots'])}, stamps [{window[0]:g}, "
            f"{window[1]:g}) s")


def _figure(report: PerScan) -> str:
    return (f"{report.median_ms:.3f} ms median, {report.p99_ms:.3f} ms p99 over "
            f"{report.samples} scans")


def per_scan_by_policy(sequence: ScanSequence, samples: int) -> dict[str, dict[str, float]]:
    """:func:`per_scan_report`'s figure for every policy on the same crowded scans (the run's
    own policy checked against the run, the others fed its inputs open loop)."""
    passes = max(1, math.ceil(samples / sequence.window_scans()))
    out: dict[str, dict[str, float]] = {}
    for policy in POLICIES:
        t = time_per_scan(sequence, passes, policy=None if policy == "invariant_set"
                          else policy)
        out[policy] = {"median_ms": float(np.median(t)), "p99_ms": float(np.percentile(t, 99)),
                       "samples": int(t.size)}
    return out


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--plans", type=_positive_int, default=1000,
                        help="timed plans per planner-only case (default 1000, after "
                             "warm-up); the whole per-scan figure times at least as many "
                             "scans, in whole passes over the crowded sequence")
    parser.add_argument("--beams", type=_positive_int, nargs="+",
                        help="beam counts to run (default 64 360 720 1440)")


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text}")
    return value
