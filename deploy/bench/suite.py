"""``insetnav bench suite``: the scenario suite with every policy over N seeds.

Every run goes through :func:`deploy.run.offline.run_offline`: the same
:class:`agent.runtime.AgentRuntime` as an agent process, fed in the lockstep order of
``insetnav up --lockstep``, all in this process (a real process per robot would take
hours for a sweep). Writes ``suite.json`` (every run and the summaries) and ``suite.md``
(the tables, and the paper's Table I layout for the 4-agent cases).

Seeds: seed k of a scenario is its file's seed + k. Randomly generated scenarios
(``[generate] kind = "random"``) draw new starts and goals from it; the others keep their
layout and, for k > 0, have every start moved by up to 2 cm and turned by up to 0.1 rad
(uniform, from the seed), so that their N runs differ.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from deploy.bench.common import machine_info, positive_float, positive_int
from deploy.bench.suite_tables import (
    CONTRACT_COLUMNS,
    POLICIES,
    SUITE,
    mean_of,
    render_markdown,
    summarise,
    table_one,
)
from deploy.run.launcher import scenario_path
from deploy.run.offline import run_offline
from schemas.errors import UsageError
from schemas.scenario import Scenario, ScenarioError, load_scenario, scenario_from_mapping
from sim_world.monitor.contract_types import KINDS

__all__ = ["CONTRACT_COLUMNS", "POLICIES", "SUITE", "Case", "add_arguments", "at_fault",
           "contract_by_kind", "execute", "load_suite", "merge_runs", "metrics_columns", "run",
           "run_case", "seed_variant", "summarise", "table_one"]

#: start perturbation of fixed-layout scenarios for seeds k > 0 (m, rad)
_JITTER_M, _JITTER_RAD = 0.02, 0.1


@dataclass(frozen=True)
class Case:
    """One run: a scenario variant (already seeded) under one policy."""

    scenario: Scenario
    policy: str
    seed_index: int


def seed_variant(base: Scenario, k: int) -> Scenario:
    """Seed k of ``base`` (see the module docstring); k = 0 is the file itself."""
    if k == 0:
        return base
    seed = base.seed + k
    data = base.model_dump(mode="json", exclude_none=True)
    data["seed"] = seed
    generated = base.generate is not None and base.generate.kind == "random"
    if generated:
        data.pop("robots", None)
        return scenario_from_mapping(data, source=f"{base.name} seed {seed}")
    data.pop("generate", None)
    rng = np.random.default_rng(seed)
    for robot in data["robots"]:
        dx, dy = rng.uniform(-_JITTER_M, _JITTER_M, 2)
        dyaw = rng.uniform(-_JITTER_RAD, _JITTER_RAD)
        x, y, yaw = robot["start"]
        robot["start"] = [x + dx, y + dy, yaw + dyaw]
    return scenario_from_mapping(data, source=f"{base.name} seed {seed}")


def at_fault(metrics: Mapping[str, Any]) -> int:
    """Contacts a robot is to blame for: metrics.json's ``n_robot_at_fault_collisions``.

    sim_world/monitor/blame.py labels every contact when it starts: with a wall, an obstacle or
    another robot always robot-at-fault; with a person only when the robot was itself
    moving toward the person and the two were closing (else the person walked into it).
    """
    return int(metrics["n_robot_at_fault_collisions"])


def contract_by_kind(metrics: Mapping[str, Any]) -> dict[str, int]:
    """:data:`CONTRACT_COLUMNS` -> count, from metrics.json's ``contract.by_kind`` (all 0
    for a run without the monitor); they sum to ``contract_violations``."""
    by_kind = metrics.get("contract", {}).get("by_kind", {})
    return {f"contract_{kind}": int(by_kind.get(kind, 0)) for kind in KINDS}


def metrics_columns(metrics: Mapping[str, Any]) -> dict[str, Any]:
    """One run's metrics.json reduced to the columns every sweep reports (any runner)."""
    m = metrics  # the short name of every metrics.json key below
    robots = m["robots"]
    reached = [r for r in robots.values() if r["reached"]]
    return {
        "n_robots": len(robots), "success": bool(m["success"]), "n_reached": len(reached),
        "n_collisions": int(m["n_collisions"]), "n_at_fault": at_fault(m),
        "n_human_at_fault": int(m.get("n_human_at_fault_collisions", 0)),
        "makespan_s": m["makespan_s"],
        "mean_time_to_goal_s": mean_of([r["time_to_goal_s"] for r in reached]),
        "mean_path_length_m": mean_of([r["path_length_m"] for r in reached]),
        "mean_curvature": mean_of([r["mean_curvature"] for r in reached]),
        "min_clearance_m": m["min_clearance_m"],
        "contract_violations": int(m.get("contract_violations", 0)), **contract_by_kind(m),
        "deadline_misses": int(m.get("planner", {}).get("deadline_misses", 0)),
        "stops_towards_people": int(m.get("planner", {}).get("stops_towards_people", 0)),
        "uncertified_motion_s": float(m.get("uncertified_motion_s", 0.0)),
        "escape_motion_s": float(m.get("escape_motion_s", 0.0)),
        "n_deadlocks": int(m.get("n_deadlocks", 0)),
        "robots": {rid: {k: r[k] for k in ("reached", "path_length_m", "mean_curvature")}
                   for rid, r in robots.items()},
    }


def run_case(case: Case) -> dict:
    """Run one case to its end; its metrics reduced to the suite's columns."""
    scenario = case.scenario
    result = run_offline(scenario, params_override={"policy": case.policy})
    return {
        "scenario": scenario.name, "policy": case.policy, "seed": scenario.seed,
        "seed_index": case.seed_index, "n_humans": len(scenario.humans),
        **metrics_columns(result.metrics),
        "statuses": result.statuses, "rejected": result.rejected, "faults": result.faults,
        "compute_ms": [round(x, 4) for x in result.compute_ms],
        "wall_s": result.wall_s,
    }


def execute(cases: Sequence[Case], jobs: int, journal: Path | None = None) -> list[dict]:
    """Run the cases (in worker processes when jobs > 1), reporting progress on stderr and
    appending each finished run to ``journal`` (JSON lines), so a cut sweep keeps its runs."""
    runs: list[dict] = []
    if journal is not None:
        journal.parent.mkdir(parents=True, exist_ok=True)
        journal.write_text("")

    def note(r: dict) -> None:
        print(f"  {r['scenario']:>16} {r['policy']:>13} seed {r['seed']:>3}: "
              f"{r['n_reached']}/{r['n_robots']} arrived, {r['n_collisions']} contacts, "
              f"{r['wall_s']:.0f} s", file=sys.stderr, flush=True)
        if journal is not None:
            with journal.open("a") as fh:
                fh.write(json.dumps(r) + "\n")

    if jobs <= 1:
        for case in cases:
            runs.append(run_case(case))
            note(runs[-1])
        return runs
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        for r in pool.map(run_case, cases):
            runs.append(r)
            note(r)
    return runs


def load_suite(names: Sequence[str], seeds: int, policies: Sequence[str],
               duration: float | None) -> list[Case]:
    """Cases for every scenario, seed and policy; raises ScenarioError on a bad name/file."""
    cases = []
    for name in names:
        base = load_scenario(scenario_path(name))
        if duration is not None:
            base = base.model_copy(update={"duration_s": min(base.duration_s, duration)})
        for k in range(seeds):
            variant = seed_variant(base, k)
            cases += [Case(variant, policy, k) for policy in policies]
    return cases


def merge_runs(documents: Sequence[dict]) -> tuple[list[dict], dict]:
    """The runs of several suite.json documents (a later run of the same scenario, policy
    and seed replaces an earlier one) and a config naming every command."""
    runs: dict[tuple[str, str, int], dict] = {}
    for doc in documents:
        for r in doc["runs"]:
            runs[(r["scenario"], r["policy"], r["seed"])] = r
    configs = [doc["config"] for doc in documents]
    config = {"seeds": max(c["seeds"] for c in configs),
              "command": "; ".join(c["command"] for c in configs),
              "machine": configs[-1]["machine"], "wall_s": sum(c["wall_s"] for c in configs),
              "runner": configs[-1]["runner"], "merged_from": len(configs)}
    return list(runs.values()), config


def _load_doc(path: Path) -> dict:
    """A suite.json document, or the runs.jsonl journal of a sweep cut short."""
    if path.suffix != ".jsonl":
        return json.loads(path.read_text())
    runs = [json.loads(line) for line in path.read_text().splitlines() if line.strip()]
    seeds = max((r["seed_index"] + 1 for r in runs), default=0)
    return {"config": {"seeds": seeds, "command": f"(journal {path.name})",
                       "machine": machine_info(), "wall_s": sum(r["wall_s"] for r in runs),
                       "runner": "deploy.run.offline.run_offline (in-process lockstep)"},
            "runs": runs}


def _write(out: Path, runs: list[dict], config: dict) -> None:
    summary, table1 = summarise(runs), table_one(runs)
    out.mkdir(parents=True, exist_ok=True)
    (out / "suite.json").write_text(json.dumps(
        {"config": config, "summary": summary, "table1": table1, "runs": runs}, indent=1))
    (out / "suite.md").write_text(render_markdown(summary, table1, config))
    print(f"wrote {out / 'suite.md'} and suite.json ({len(runs)} runs, "
          f"{config['wall_s']:.0f} s)")


def run(args: argparse.Namespace) -> int:
    if args.merge:
        try:
            docs = [_load_doc(Path(f)) for f in args.merge]
            runs, config = merge_runs(docs)
        except (OSError, ValueError, KeyError, TypeError) as err:
            raise UsageError(str(err), command="bench suite --merge") from err
        _write(args.out, runs, config)
        return 0
    try:
        cases = load_suite(args.scenarios, args.seeds, args.policies, args.duration)
    except (ScenarioError, ValueError) as err:
        raise UsageError(str(err)) from err
    started = time.perf_counter()
    runs = execute(cases, args.jobs, args.out / "runs.jsonl")
    config = {"seeds": args.seeds, "scenarios": list(args.scenarios),
              "policies": list(args.policies), "duration_cap_s": args.duration,
              "command": _command(args),
              "machine": machine_info(), "wall_s": time.perf_counter() - started,
              "runner": "deploy.run.offline.run_offline (in-process lockstep)"}
    _write(args.out, runs, config)
    return 0


def _command(args: argparse.Namespace) -> str:
    text = f"insetnav bench suite --seeds {args.seeds} --scenarios {' '.join(args.scenarios)}"
    if list(args.policies) != list(POLICIES):
        text += f" --policies {' '.join(args.policies)}"
    if args.duration is not None:
        text += f" --duration {args.duration:g}"
    return text


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seeds", type=positive_int, default=3,
                        help="seeds per scenario and policy (default 3)")
    parser.add_argument("--out", type=Path, default=Path("runs/bench-suite"),
                        help="folder for suite.md and suite.json (default runs/bench-suite)")
    parser.add_argument("--scenarios", nargs="+", default=list(SUITE),
                        help="scenario names or files (default: the whole suite)")
    parser.add_argument("--policies", nargs="+", choices=POLICIES, default=list(POLICIES),
                        help="policies to run (default all four)")
    parser.add_argument("--duration", type=positive_float, metavar="S",
                        help="cap every scenario's duration_s (sim seconds)")
    parser.add_argument("--jobs", type=positive_int, default=1,
                        help="worker processes (default 1)")
    parser.add_argument("--merge", nargs="+", metavar="JSON",
                        help="run nothing: combine these suite.json (or runs.jsonl) files "
                        "(later ones win for the same scenario, policy and seed) into --out")

