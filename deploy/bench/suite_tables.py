"""The tables of ``insetnav bench suite``: per scenario and policy, and the paper's Table I.

Pure functions of the runs (dicts as :func:`deploy.bench.suite.run_case` returns them), so a
sweep cut short or merged from several files renders the same tables.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sim_world.monitor.contract_types import KINDS

__all__ = ["CONTRACT_COLUMNS", "POLICIES", "SUITE", "mean_of", "render_markdown", "summarise",
           "table_one"]

#: the scenario suite, in the order of the tables
SUITE = ("paper4", "paper5", "paper8", "paper10", "reshuffle5", "swap8", "swap16",
         "crossing", "doorway", "humans_crossing", "human_crossing", "lobby")
#: every policy, in the order of the tables
POLICIES = ("invariant_set", "decoupled", "orca", "dwa")
#: one column per kind of contract violation (sim_world/monitor/contract_types.py KINDS), in order
CONTRACT_COLUMNS = tuple(f"contract_{kind}" for kind in KINDS)


def mean_of(values: Sequence[float | None]) -> float | None:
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
            "makespan_s": mean_of([r["makespan_s"] for r in rs]),
            "mean_time_to_goal_s": mean_of([r["mean_time_to_goal_s"] for r in rs]),
            "mean_path_length_m": mean_of([r["mean_path_length_m"] for r in rs]),
            "mean_curvature": mean_of([r["mean_curvature"] for r in rs]),
            "min_clearance_m": min(clearances) if clearances else None,
            "compute_ms_median": float(np.median(compute)) if compute.size else None,
            "compute_ms_p99": float(np.percentile(compute, 99)) if compute.size else None,
            "stalled_plan_fraction": stalled / plans if plans else 0.0,
            # runs of an older suite.json lack these: None, not a false 0
            **{k: (sum(r[k] for r in rs) if all(k in r for r in rs) else None)
               for k in ("uncertified_motion_s", "escape_motion_s", "n_deadlocks",
                         "stops_towards_people")},
        })
    order = {n: i for i, n in enumerate(SUITE)}
    rows.sort(key=lambda r: (order.get(r["scenario"], len(order)), r["scenario"],
                             POLICIES.index(r["policy"]) if r["policy"] in POLICIES else 9))
    return rows


def table_one(runs: Sequence[dict]) -> list[dict]:
    """Per agent of every 4-robot run without people: path length and mean curvature of the
    decoupled baseline, DWA (None where it was not run) and the proposed navigator, in the
    layout of the paper's Table I (difference = proposed - decoupled, as there)."""
    by_key = {(r["scenario"], r["seed"], r["policy"]): r for r in runs
              if r["n_robots"] == 4 and r["n_humans"] == 0}
    rows = []
    for (name, seed, policy), dec in sorted(by_key.items()):
        prop = by_key.get((name, seed, "invariant_set"))
        if policy != "decoupled" or prop is None:
            continue
        dwa = by_key.get((name, seed, "dwa"))
        for rid in sorted(dec["robots"]):
            d, p = dec["robots"][rid], prop["robots"][rid]
            w = None if dwa is None else dwa["robots"][rid]
            rows.append({
                "scenario": name, "seed": seed, "robot": rid,
                "reached": [d["reached"], p["reached"]] + ([] if w is None else [w["reached"]]),
                "path_length_decoupled_m": d["path_length_m"],
                "path_length_dwa_m": None if w is None else w["path_length_m"],
                "path_length_proposed_m": p["path_length_m"],
                "difference_m": p["path_length_m"] - d["path_length_m"],
                "curvature_decoupled": d["mean_curvature"],
                "curvature_dwa": None if w is None else w["mean_curvature"],
                "curvature_proposed": p["mean_curvature"],
            })
    return rows


def _f(x: float | None, fmt: str) -> str:
    return "–" if x is None else format(x, fmt)


def render_markdown(summary: Sequence[dict], table1: Sequence[dict], config: dict) -> str:
    lines = [
        "# Scenario suite: invariant-set navigator against the decoupled, ORCA and DWA "
        "baselines", "",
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
        "Planner: compute time per plan pooled over the runs (ms). Uncertified: seconds a "
        "robot moved with no certified plan (sim_world/monitor/certificate.py; every motion of "
        "a baseline, which certifies nothing, counts); escape: seconds on escapes (no disc "
        "was free of the movers); deadlocks: groups of robots near each other with no "
        "progress for 20 s (sim_world/monitor/deadlock.py); people stops: commands whose "
        "speed the invariant set's people rule set to 0 (deploy/docs/navigator.md).", "",
        "| scenario | policy | runs | success | reached | coll. | at fault | contract viol. "
        "| left set | body entered | static overlap | moved holding | makespan s "
        "| time to goal s | path m | curvature | min clear. m | plan ms p50 | p99 "
        "| stalled plans | uncertified s | escape s | deadlocks | people stops |",
        "|" + "---|" * 24,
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
            f"| {_f(r['compute_ms_p99'], '.2f')} | {r['stalled_plan_fraction']:.1%} "
            f"| {_f(r.get('uncertified_motion_s'), '.1f')} "
            f"| {_f(r.get('escape_motion_s'), '.1f')} | {_f(r.get('n_deadlocks'), 'd')} "
            f"| {_f(r.get('stops_towards_people'), 'd')} |")
    lines += ["", "## Table I layout (4-agent runs without people)", "",
              "| scenario | seed | agent | path (decoupled) m | path (DWA) m "
              "| path (proposed) m | difference m | curvature (decoupled) | curvature (DWA) "
              "| curvature (proposed) |",
              "|---|---|---|---|---|---|---|---|---|---|"]
    for r in table1:
        mark = "" if all(r["reached"]) else " (not arrived)"
        lines.append(
            f"| {r['scenario']} | {r['seed']} | {r['robot']}{mark} "
            f"| {r['path_length_decoupled_m']:.2f} | {_f(r['path_length_dwa_m'], '.2f')} "
            f"| {r['path_length_proposed_m']:.2f} "
            f"| {r['difference_m']:+.2f} | {r['curvature_decoupled']:.2f} "
            f"| {_f(r['curvature_dwa'], '.2f')} | {r['curvature_proposed']:.2f} |")
    lines += ["", "Paper (Table I, three random 4-agent cases): curvature 2.9–11.9 "
              "(proposed) against 34–295 (decoupled); path lengths within a few tenths of a "
              "metre (one case 1.8 m shorter with the proposed method).", ""]
    return "\n".join(lines)


