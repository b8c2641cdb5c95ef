"""``insetnav bench faults``: every fault kind at three levels, against the same runs without.

Each (kind, level) is a ``[faults]`` table (:data:`LEVELS`) put on the scenario and run in
lockstep in-process (:func:`deploy.offline.run_offline`: the same agents, the same fault
layer and the same answer rules as ``insetnav up --lockstep --faults``, which it reproduces
to the last digit, see tests/integration/test_faults_lockstep.py). Per row: runs, success,
collisions (and robot-at-fault), contract violations of the invariant-set monitor, median
makespan, min clearance, and what the agents rejected. Writes ``faults.md`` and
``faults.json``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from schemas.faults import faults_from_mapping
from schemas.scenario import ScenarioError, load_scenario

from .bench_bad_input import render_bad_input, run_bad_input
from .bench_sim import machine_info
from .bench_suite import Case, execute, positive_int, seed_variant
from .launcher import scenario_path

__all__ = ["LEVELS", "add_arguments", "fault_cases", "fault_rows", "run"]

EXIT_USAGE = 2

#: kind -> three levels (label, [faults] table); the issue's levels where it names them
LEVELS: dict[str, list[tuple[str, dict[str, Any]]]] = {
    "scan_loss": [(f"{p:.0%}", {"scan": {"loss": p}}) for p in (0.1, 0.3, 0.5)],
    "scan_burst": [(f"{s:g} s bursts", {"scan": {"burst_hz": 0.1, "burst_s": s}})
                   for s in (0.5, 1.0, 2.0)],
    "scan_delay": [(f"{d * 1e3:.0f}+{d * 500:.0f} ms",
                    {"scan": {"delay_s": d, "jitter_s": d / 2}}) for d in (0.05, 0.1, 0.2)],
    "scan_dup_reorder": [(f"{p:.0%}", {"scan": {"duplicate": p, "reorder": p}})
                         for p in (0.05, 0.1, 0.2)],
    "lidar_noise": [(f"{s * 100:g} cm", {"scan": {"noise_std": s}}) for s in (0.01, 0.02, 0.05)],
    "spurious": [(f"{p:.1%}", {"scan": {"spurious": p}}) for p in (0.001, 0.005, 0.02)],
    "pose_delay": [(f"{d * 1e3:.0f}+{d * 500:.0f} ms",
                    {"pose": {"delay_s": d, "jitter_s": d / 2}}) for d in (0.05, 0.1, 0.2)],
    "pose_dup_reorder": [(f"{p:.0%}", {"pose": {"duplicate": p, "reorder": p}})
                         for p in (0.05, 0.1, 0.2)],
    "pose_dropout": [(f"{s:g} s", {"pose": {"dropout_hz": 0.1, "dropout_s": s}})
                     for s in (0.5, 1.0, 2.0)],
    "pose_glitch": [(f"{p:.1%}", {"pose": {"swap": p, "teleport": p}})
                    for p in (0.001, 0.005, 0.02)],
    "clock_skew": [(f"{s * 1e3:+.0f} ms", {"pose": {"clock_skew_s": s}})
                   for s in (0.02, 0.05, -0.1)],
}


def fault_cases(scenarios: Sequence[str], kinds: Sequence[str], seeds: int
                ) -> list[tuple[str, str, Case]]:
    """(kind, level, case) for the baseline ("none") and every kind's levels."""
    out: list[tuple[str, str, Case]] = []
    for name in scenarios:
        base = load_scenario(scenario_path(name)).model_copy(update={"lockstep": True})
        variants = [("none", "-", {})] + [(k, label, table) for k in kinds
                                          for label, table in LEVELS[k]]
        for kind, label, table in variants:
            faults = faults_from_mapping(table, source=f"{kind} {label}")
            for k in range(seeds):
                scenario = seed_variant(base, k).model_copy(update={"faults": faults})
                out.append((kind, label, Case(scenario, "invariant_set", k)))
    return out


def fault_rows(tagged: Sequence[tuple[str, str, Mapping[str, Any]]]) -> list[dict]:
    """One row per (scenario, kind, level) from tagged run results, in order."""
    groups: dict[tuple[str, str, str], list[Mapping[str, Any]]] = {}
    for kind, label, r in tagged:
        groups.setdefault((r["scenario"], kind, label), []).append(r)
    rows = []
    for (scenario, kind, label), runs in groups.items():
        makespans = [r["makespan_s"] for r in runs if r["makespan_s"] is not None]
        rejected: dict[str, int] = {}
        for r in runs:
            for reason, n in r.get("rejected", {}).items():
                rejected[reason] = rejected.get(reason, 0) + n
        rows.append({
            "scenario": scenario, "fault": kind, "level": label, "runs": len(runs),
            "success": sum(r["success"] for r in runs),
            "collisions": sum(r["n_collisions"] for r in runs),
            "at_fault": sum(r["n_at_fault"] for r in runs),
            "contract_violations": sum(r.get("contract_violations", 0) for r in runs),
            "makespan_s_median": float(np.median(makespans)) if makespans else None,
            "min_clearance_m": min(r["min_clearance_m"] for r in runs),
            "rejected": rejected,
        })
    return rows


def render_markdown(rows: Sequence[dict], config: dict) -> str:
    lines = [f"# Faults at the edges: `{config['command']}`", "",
             f"Machine: {config['machine']}. {config['runs']} runs in {config['wall_s']:.0f} s.",
             "", "| scenario | fault | level | runs | success | collisions (at fault) "
             "| contract violations | makespan median (s) | min clearance (m) "
             "| rejected by the agents |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        makespan = "-" if r["makespan_s_median"] is None else f"{r['makespan_s_median']:.1f}"
        rejected = ", ".join(f"{k} {v}" for k, v in sorted(r["rejected"].items())) or "-"
        lines.append(
            f"| {r['scenario']} | {r['fault']} | {r['level']} | {r['runs']} "
            f"| {r['success']}/{r['runs']} | {r['collisions']} ({r['at_fault']}) "
            f"| {r['contract_violations']} | {makespan} | {r['min_clearance_m']:.3f} "
            f"| {rejected} |")
    lines.append("")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    kinds = args.kinds or list(LEVELS)
    unknown = sorted(set(kinds) - set(LEVELS))
    if unknown:
        print(f"insetnav bench faults: --kinds: unknown {', '.join(unknown)} "
              f"(known: {', '.join(LEVELS)})", file=sys.stderr)
        return EXIT_USAGE
    try:
        tagged_cases = fault_cases(args.scenarios, kinds, args.seeds)
    except ScenarioError as err:
        print(f"insetnav bench faults: {err}", file=sys.stderr)
        return EXIT_USAGE
    started = time.perf_counter()
    if "table" not in args.parts:
        tagged_cases = []
    results = execute([c for _, _, c in tagged_cases], args.jobs, args.out / "runs.jsonl")
    tagged = [(kind, label, r) for (kind, label, _), r in zip(tagged_cases, results,
                                                               strict=True)]
    command = (f"insetnav bench faults --scenarios {' '.join(args.scenarios)} "
               f"--seeds {args.seeds}" + (f" --kinds {' '.join(kinds)}" if args.kinds else "")
               + f" --parts {' '.join(args.parts)}")
    config = {"command": command, "machine": machine_info(), "runs": len(results),
              "wall_s": time.perf_counter() - started}
    rows = fault_rows(tagged)
    bad_input = None
    if "bad-input" in args.parts:
        bad_input = run_bad_input(args.bad_input_scenario, args.repeats)
    config["wall_s"] = time.perf_counter() - started
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "faults.json").write_text(json.dumps(
        {"config": config, "levels": LEVELS, "rows": rows, "bad_input": bad_input}, indent=1))
    text = render_markdown(rows, config) if rows else f"# `{command}`\n"
    if bad_input is not None:
        text += "\n" + render_bad_input(bad_input, command)
    (args.out / "faults.md").write_text(text)
    print(json.dumps({"config": config, "rows": rows, "bad_input": bad_input})
          if args.json else text)
    ok = bad_input is None or (bad_input["alive_throughout"] and not bad_input["collisions"])
    return 0 if ok else 1


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenarios", nargs="+", default=["paper4"],
                        help="ready scenario names or files (default paper4)")
    parser.add_argument("--kinds", nargs="+", metavar="KIND",
                        help=f"fault kinds (default all: {', '.join(LEVELS)})")
    parser.add_argument("--seeds", type=positive_int, default=2,
                        help="seeds per (kind, level) (default 2)")
    parser.add_argument("--out", type=Path, default=Path("runs/bench-faults"),
                        help="folder for faults.md and faults.json (default runs/bench-faults)")
    parser.add_argument("--jobs", type=positive_int, default=1,
                        help="worker processes (default 1)")
    parser.add_argument("--parts", nargs="+", choices=("table", "bad-input"),
                        default=["table", "bad-input"],
                        help="the fault table (in-process runs) and/or bad input on every "
                        "key of a real session (default both)")
    parser.add_argument("--bad-input-scenario", default="paper4",
                        help="scenario of the bad-input session (default paper4)")
    parser.add_argument("--repeats", type=positive_int, default=20,
                        help="bad-input payloads of each kind per key (default 20)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
