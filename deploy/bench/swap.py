"""``insetnav bench swap --n 4,8,16,24,32``: circle swaps of growing size.

Per N (and policy): success, makespan, deadlocks (robots still short of their goal
when the scenario's time ran out, without having touched anything) and how often the
stall fallback of the invariant-set planner fired (plans with status ``stalled``, in
robot-seconds of fallback driving at the scan rate, and in how many runs). Runs are
in-process through :func:`deploy.run.offline.run_offline`, as for ``bench suite``. Writes
``swap.md`` and ``swap.json``.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Sequence
from pathlib import Path

from deploy.bench.common import machine_info, positive_float, positive_int
from deploy.bench.suite import POLICIES, Case, execute, seed_variant
from schemas.errors import UsageError
from schemas.scenario import ScenarioError, circle_swap_scenario

__all__ = ["add_arguments", "parse_sizes", "run", "swap_rows"]

def parse_sizes(text: str) -> list[int]:
    """``"4,8,16"`` -> [4, 8, 16]; argparse error on anything but positive integers."""
    try:
        sizes = [int(part) for part in text.split(",") if part.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated integers, got {text!r}") from None
    if not sizes or any(n < 1 for n in sizes):
        raise argparse.ArgumentTypeError(f"expected positive robot counts, got {text!r}")
    return sizes


def swap_rows(runs: Sequence[dict], scan_rate_hz: float) -> list[dict]:
    """One row per (N, policy) over its seeds."""
    groups: dict[tuple[int, str], list[dict]] = {}
    for r in runs:
        groups.setdefault((r["n_robots"], r["policy"]), []).append(r)
    rows = []
    for (n, policy), rs in sorted(groups.items(), key=lambda kv: (kv[0][0],
                                                                  POLICIES.index(kv[0][1]))):
        stalled = [r["statuses"].get("stalled", 0) for r in rs]
        makespans = [r["makespan_s"] for r in rs if r["makespan_s"] is not None]
        rows.append({
            "n": n, "policy": policy, "runs": len(rs),
            "success_rate": sum(r["success"] for r in rs) / len(rs),
            "makespan_s": sum(makespans) / len(makespans) if makespans else None,
            "collisions": sum(r["n_collisions"] for r in rs),
            "deadlocked_robots": sum(r["n_robots"] - r["n_reached"] for r in rs
                                     if r["n_collisions"] == 0),
            "runs_with_deadlock": sum(1 for r in rs
                                      if r["n_reached"] < r["n_robots"] and r["n_collisions"] == 0),
            "stalled_plans": sum(stalled),
            "fallback_robot_s": sum(stalled) / scan_rate_hz,
            "runs_with_fallback": sum(1 for s in stalled if s > 0),
            "runs_with_fallback_all_arrived": sum(
                1 for s, r in zip(stalled, rs, strict=True) if s > 0 and r["success"]),
            "plans": sum(sum(r["statuses"].values()) for r in rs),
            "wall_s": sum(r["wall_s"] for r in rs),
        })
    return rows


def _f(x: float | None, fmt: str) -> str:
    return "–" if x is None else format(x, fmt)


def render_markdown(rows: Sequence[dict], config: dict) -> str:
    lines = [
        "# Circle swaps", "",
        f"`{config['command']}`; {config['seeds']} seed(s) per N; "
        f"{config['machine']['cpu']} ({config['machine']['cores']} cores), "
        f"{config['wall_s']:.0f} s wall; in-process lockstep (`deploy/run/offline.py`).", "",
        "Deadlocked: robots short of their goal at the time limit in runs without contact. "
        "Fallback: plans with status `stalled` (the stall detector's side-step rule), as "
        "robot-seconds at the scan rate; 'fired / all arrived' counts the runs in which it "
        "fired and, of those, the runs in which every robot arrived.", "",
        "| N | policy | runs | success | makespan s | contacts | deadlocked | fallback plans "
        "| fallback robot-s | fired / all arrived |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['n']} | {r['policy']} | {r['runs']} | {r['success_rate']:.0%} "
            f"| {_f(r['makespan_s'], '.1f')} | {r['collisions']} | {r['deadlocked_robots']} "
            f"| {r['stalled_plans']} ({r['stalled_plans'] / max(r['plans'], 1):.1%}) "
            f"| {r['fallback_robot_s']:.1f} "
            f"| {r['runs_with_fallback']} / {r['runs_with_fallback_all_arrived']} |")
    lines.append("")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    try:
        cases = []
        for n in args.n:
            for k in range(args.seeds):
                scenario = seed_variant(circle_swap_scenario(n), k)
                if args.duration is not None:
                    scenario = scenario.model_copy(update={"duration_s": args.duration})
                cases += [Case(scenario, policy, k) for policy in args.policies]
    except ScenarioError as err:
        raise UsageError(str(err)) from err
    started = time.perf_counter()
    runs = execute(cases, args.jobs, args.out / "runs.jsonl")
    rate = cases[0].scenario.sensor.rate_hz
    command = (f"insetnav bench swap --n {','.join(map(str, args.n))} --seeds {args.seeds} "
               f"--policies {' '.join(args.policies)}"
               + (f" --duration {args.duration:g}" if args.duration is not None else ""))
    config = {"command": command, "seeds": args.seeds, "machine": machine_info(),
              "wall_s": time.perf_counter() - started}
    rows = swap_rows(runs, rate)
    args.out.mkdir(parents=True, exist_ok=True)
    slim = [{k: v for k, v in r.items() if k != "compute_ms"} for r in runs]
    (args.out / "swap.json").write_text(json.dumps(
        {"config": config, "rows": rows, "runs": slim}, indent=1))
    (args.out / "swap.md").write_text(render_markdown(rows, config))
    print(render_markdown(rows, config))
    return 0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--n", type=parse_sizes, default=[4, 8, 16, 24, 32],
                        help="robot counts, comma-separated (default 4,8,16,24,32)")
    parser.add_argument("--seeds", type=positive_int, default=1,
                        help="seeds per N; seed k > 0 jitters the starts (default 1)")
    parser.add_argument("--policies", nargs="+", choices=POLICIES, default=["invariant_set"],
                        help="policies to run (default invariant_set)")
    parser.add_argument("--duration", type=positive_float, metavar="S",
                        help="sim seconds per swap (default: the generator's, "
                        "3x the straight-line time + 30 s)")
    parser.add_argument("--out", type=Path, default=Path("runs/bench-swap"),
                        help="folder for swap.md and swap.json (default runs/bench-swap)")
    parser.add_argument("--jobs", type=positive_int, default=1,
                        help="worker processes (default 1)")

