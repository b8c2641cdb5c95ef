"""``insetnav bench suite``: the scenario suite with both policies over N seeds.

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
from deploy.run.launcher import scenario_path
from deploy.run.offline import run_offline
from schemas.errors import UsageError
from schemas.scenario import Scenario, ScenarioError, load_scenario, scenario_from_mapping
from sim_world.monitor.contract_types import KINDS

__all__ = ["CONTRACT_COLUMNS", "POLICIES", "SUITE", "Case", "add_arguments", "at_fault",
           "contract_by_kind", "execute", "load_suite", "merge_runs", "metrics_columns", "run",
           "run_case", "seed_variant", "summarise", "table_one"]

#: the scenario suite, in the order of the tables
SUITE = ("paper4", "paper5", "paper8", "paper10", "reshuffle5", "swap8", "swap16",
         "crossing", "doorway", "humans_crossing", "human_crossing", "lobby")
POLICIES = ("invariant_set", "decoupled")
#: start perturbation of fixed-layout scenarios for seeds k > 0 (m, rad)
_JITTER_M, _JITTER_RAD = 0.02, 0.1
#: one column per kind of contract violation (sim_world/monitor/contract_types.py KINDS), in order
CONTRACT_COLUMNS = tuple(f"contract_{kind}" for kind in KINDS)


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
        "mean_time_to_goal_s": _mean([r["time_to_goal_s"] for r in reached]),
        "mean_path_length_m": _mean([r["path_length_m"] for r in reached]),
        "mean_curvature": _mean([r["mean_curvature"] for r in reached]),
        "min_clearance_m": m["min_clearance_m"],
        "contract_violations": int(m.get("contract_violations", 0)), **contract_by_kind(m),
        "deadline_misses": int(m.get("planner", {}).get("deadline_misses", 0)),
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


def _mean(values: Sequence[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.mean(vals)) if vals else None


def summarise(runs: Sequence[dict]) -> list[dict]:
    """Per scenario and policy over its seeds: rates, totals, means, pooled timings."""
    groups: dict[tuple[str, str], list[dict]] = {}
    for r in runs:
        groups.setdefault((r["scenario"], r["policy"]), []).append(r)
    rows = []
    for (name, policy), rs in groups.items():
        compute = np.asarray([x for r in rs for x in r["compute_ms"]], dtype=float)
        clearances = [r["min_clearance_m"] for r in rs if r["min_clearance_m"] is not None]
        stalled = sum(r["statuses"].get("stalled", 0) for r in rs)
        plans = sum(sum(r["statuses"].values()) for r in rs)
        rows.append({
            "scenario": name, "policy": policy, "runs": len(rs),
            "n_robots": rs[0]["n_robots"],
            "success_rate": sum(r["success"] for r in rs) / len(rs),
            "reached_rate": sum(r["n_reached"] for r in rs) / sum(r["n_robots"] for r in rs),
            "collisions": sum(r["n_collisions"] for r in rs),
            "at_fault": sum(r["n_at_fault"] for r in rs),
            "human_at_fault": sum(r.get("n_human_at_fault", 0) for r in rs),
            "contract_violations": sum(r.get("contract_violations", 0) for r in rs),
            # runs of an older suite.json have no per-kind counts: None, not a false 0
            **{c: (sum(r[c] for r in rs) if all(c in r for r in rs) else None)
               for c in CONTRACT_COLUMNS},
            "makespan_s": _mean([r["makespan_s"] for r in rs]),
            "mean_time_to_goal_s": _mean([r["mean_time_to_goal_s"] for r in rs]),
            "mean_path_length_m": _mean([r["mean_path_length_m"] for r in rs]),
            "mean_curvature": _mean([r["mean_curvature"] for r in rs]),
            "min_clearance_m": min(clearances) if clearances else None,
            "compute_ms_median": float(np.median(compute)) if compute.size else None,
            "compute_ms_p99": float(np.percentile(compute, 99)) if compute.size else None,
            "stalled_plan_fraction": stalled / plans if plans else 0.0,
        })
    order = {n: i for i, n in enumerate(SUITE)}
    rows.sort(key=lambda r: (order.get(r["scenario"], len(order)), r["scenario"],
                             POLICIES.index(r["policy"]) if r["policy"] in POLICIES else 9))
    return rows


def table_one(runs: Sequence[dict]) -> list[dict]:
    """Per agent of every 4-robot run without people: path length and mean curvature,
    decoupled vs proposed, in the layout of the paper's Table I (difference = proposed -
    decoupled, as there)."""
    by_key = {(r["scenario"], r["seed"], r["policy"]): r for r in runs
              if r["n_robots"] == 4 and r["n_humans"] == 0}
    rows = []
    for (name, seed, policy), dec in sorted(by_key.items()):
        prop = by_key.get((name, seed, "invariant_set"))
        if policy != "decoupled" or prop is None:
            continue
        for rid in sorted(dec["robots"]):
            d, p = dec["robots"][rid], prop["robots"][rid]
            rows.append({
                "scenario": name, "seed": seed, "robot": rid,
                "reached": [d["reached"], p["reached"]],
                "path_length_decoupled_m": d["path_length_m"],
                "path_length_proposed_m": p["path_length_m"],
                "difference_m": p["path_length_m"] - d["path_length_m"],
                "curvature_decoupled": d["mean_curvature"],
                "curvature_proposed": p["mean_curvature"],
            })
    return rows


def _f(x: float | None, fmt: str) -> str:
    return "–" if x is None else format(x, fmt)


def render_markdown(summary: Sequence[dict], table1: Sequence[dict], config: dict) -> str:
    lines = [
        "# Scenario suite: invariant-set navigator vs decoupled baseline", "",
        f"{config['seeds']} seed(s) per scenario and policy; `{config['command']}`; "
        f"{config['machine']['cpu']} ({config['machine']['cores']} cores), "
        f"{config['wall_s']:.0f} s wall.", "",
        "Every run went in-process through `deploy/run/offline.py` (`run_offline`): the same "
        "`AgentRuntime` as an agent process, in the lockstep order of `insetnav up "
        "--lockstep`. Seed k is the file's seed + k; random scenarios draw new starts and "
        "goals, fixed ones jitter their starts (2 cm, 0.1 rad) for k > 0.", "",
        "Success: every robot reached its goal without any contact. Collisions are "
        "contacts summed over the runs; at fault: robot-at-fault contacts as metrics.json "
        "counts them (`n_robot_at_fault_collisions`, sim_world/monitor/blame.py: every "
        "contact with a wall, obstacle or robot, and a contact with a person when the "
        "robot was moving toward them and closing; the rest of the contacts with people "
        "are the person's). Contract violations: events of the runtime safety monitor "
        "(sim_world/monitor/contract.py), then by kind: left set, body entered, static "
        "overlap, moved while holding (they sum to the total). Makespan over fully "
        "successful runs, time to "
        "goal / path length / curvature over the robots that arrived (curvature: Menger, "
        "1 cm samples, averaged over path length, 1/m). Clearance: the worst over the runs. "
        "Planner: compute time per plan pooled over the runs (ms).", "",
        "| scenario | policy | runs | success | reached | coll. | at fault | contract viol. "
        "| left set | body entered | static overlap | moved holding | makespan s "
        "| time to goal s | path m | curvature | min clear. m | plan ms p50 | p99 "
        "| stalled plans |",
        "|" + "---|" * 20,
    ]
    for r in summary:
        lines.append(
            f"| {r['scenario']} | {r['policy']} | {r['runs']} | {r['success_rate']:.0%} "
            f"| {r['reached_rate']:.0%} | {r['collisions']} | {r['at_fault']} "
            f"| {r.get('contract_violations', 0)} "
            + "".join(f"| {_f(r.get(c), 'd')} " for c in CONTRACT_COLUMNS)
            + f"| {_f(r['makespan_s'], '.1f')} | {_f(r['mean_time_to_goal_s'], '.1f')} "
            f"| {_f(r['mean_path_length_m'], '.2f')} | {_f(r['mean_curvature'], '.2f')} "
            f"| {_f(r['min_clearance_m'], '.3f')} | {_f(r['compute_ms_median'], '.2f')} "
            f"| {_f(r['compute_ms_p99'], '.2f')} | {r['stalled_plan_fraction']:.1%} |")
    lines += ["", "## Table I layout (4-agent runs without people)", "",
              "| scenario | seed | agent | path (decoupled) m | path (proposed) m | "
              "difference m | curvature (decoupled) | curvature (proposed) |",
              "|---|---|---|---|---|---|---|---|"]
    for r in table1:
        mark = "" if all(r["reached"]) else " (not arrived)"
        lines.append(
            f"| {r['scenario']} | {r['seed']} | {r['robot']}{mark} "
            f"| {r['path_length_decoupled_m']:.2f} | {r['path_length_proposed_m']:.2f} "
            f"| {r['difference_m']:+.2f} | {r['curvature_decoupled']:.2f} "
            f"| {r['curvature_proposed']:.2f} |")
    lines += ["", "Paper (Table I, three random 4-agent cases): curvature 2.9–11.9 "
              "(proposed) against 34–295 (decoupled); path lengths within a few tenths of a "
              "metre (one case 1.8 m shorter with the proposed method).", ""]
    return "\n".join(lines)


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
                        help="policies to run (default both)")
    parser.add_argument("--duration", type=positive_float, metavar="S",
                        help="cap every scenario's duration_s (sim seconds)")
    parser.add_argument("--jobs", type=positive_int, default=1,
                        help="worker processes (default 1)")
    parser.add_argument("--merge", nargs="+", metavar="JSON",
                        help="run nothing: combine these suite.json (or runs.jsonl) files "
                        "(later ones win for the same scenario, policy and seed) into --out")

