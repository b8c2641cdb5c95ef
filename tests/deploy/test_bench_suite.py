"""bench suite / bench swap: tiny runs (shape only), seed variants, fault and deadlock rules,
and the policy choice of ``insetnav up``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import pytest

from agent.params import load_params
from deploy.bench.suite import (
    CONTRACT_COLUMNS,
    Case,
    at_fault,
    metrics_columns,
    run_case,
    seed_variant,
)
from deploy.bench.suite_tables import summarise, table_one
from deploy.bench.swap import parse_sizes, swap_rows
from deploy.cli import build_parser, main
from deploy.run import launcher
from schemas.scenario import load_scenario, scenario_from_mapping
from sim_world.build import world_from_scenario

SCENARIOS = Path(__file__).resolve().parents[2] / "deploy" / "scenarios"


def test_tiny_suite_writes_both_files_with_every_column(tmp_path: Path, capsys) -> None:
    out = tmp_path / "suite"
    code = main(["bench", "suite", "--seeds", "2", "--scenarios", "paper4", "--duration", "2",
                 "--out", str(out)])
    assert code == 0
    doc = json.loads((out / "suite.json").read_text())
    policies = ("invariant_set", "decoupled", "orca", "dwa")
    assert len(doc["runs"]) == 8  # 1 scenario x 2 seeds x 4 policies
    assert {(r["policy"], r["seed_index"]) for r in doc["runs"]} == {
        (p, k) for p in policies for k in (0, 1)}
    assert [(s["scenario"], s["policy"]) for s in doc["summary"]] == [
        ("paper4", p) for p in policies]
    keys = {"success_rate", "collisions", "at_fault", "makespan_s", "mean_time_to_goal_s",
            "mean_path_length_m", "mean_curvature", "min_clearance_m", "compute_ms_median",
            "compute_ms_p99", "runs", "reached_rate", "human_at_fault", "contract_violations",
            "uncertified_motion_s", "escape_motion_s", "n_deadlocks", "stops_towards_people",
            *CONTRACT_COLUMNS}
    assert all(keys <= set(s) for s in doc["summary"])
    for s in doc["summary"]:
        assert sum(s[c] for c in CONTRACT_COLUMNS) == s["contract_violations"]
    assert all(s["runs"] == 2 for s in doc["summary"])
    # Table I: one row per agent of each seed, decoupled, DWA and proposed side by side
    assert len(doc["table1"]) == 2 * 4
    assert {r["seed"] for r in doc["table1"]} == {11, 12}
    for r in doc["table1"]:
        assert r["difference_m"] == pytest.approx(
            r["path_length_proposed_m"] - r["path_length_decoupled_m"])
        assert r["path_length_dwa_m"] is not None and r["curvature_dwa"] is not None
    md = (out / "suite.md").read_text()
    assert "| paper4 | invariant_set | 2 |" in md and "| paper4 | decoupled | 2 |" in md
    assert "Table I" in md and "in-process" in md
    assert "| contract viol. | left set | body entered | static overlap | moved holding |" in md
    assert "n_robot_at_fault_collisions" in md
    # the journal of finished runs renders the same tables (a sweep cut short keeps its runs)
    journal = (out / "runs.jsonl").read_text().splitlines()
    assert len(journal) == 8
    again = tmp_path / "again"
    assert main(["bench", "suite", "--merge", str(out / "runs.jsonl"), "--out", str(again)]) == 0
    assert json.loads((again / "suite.json").read_text())["summary"] == doc["summary"]


def test_tiny_swap_writes_one_row_per_size_and_policy(tmp_path: Path, capsys) -> None:
    out = tmp_path / "swap"
    code = main(["bench", "swap", "--n", "2,3", "--duration", "2", "--out", str(out),
                 "--policies", "invariant_set", "decoupled"])
    assert code == 0
    doc = json.loads((out / "swap.json").read_text())
    assert [(r["n"], r["policy"]) for r in doc["rows"]] == [
        (2, "invariant_set"), (2, "decoupled"), (3, "invariant_set"), (3, "decoupled")]
    # 2 s is too short for anyone to arrive: every robot of a contact-free run is deadlocked
    for row in doc["rows"]:
        if row["collisions"] == 0:
            assert row["deadlocked_robots"] == row["n"]
    assert "| 3 | decoupled |" in (out / "swap.md").read_text()


def test_bad_options_exit_2(capsys) -> None:
    assert main(["bench", "swap", "--n", "4,x"]) == 2
    assert main(["bench", "suite", "--seeds", "0"]) == 2
    assert main(["bench", "suite", "--scenarios", "no_such_scenario"]) == 2


def test_random_scenarios_redraw_and_fixed_ones_jitter_their_starts() -> None:
    paper4 = load_scenario(SCENARIOS / "paper4.toml")
    assert seed_variant(paper4, 0) is paper4
    other = seed_variant(paper4, 1)
    assert other.seed == paper4.seed + 1
    assert [r.goal for r in other.robots] != [r.goal for r in paper4.robots]
    crossing = load_scenario(SCENARIOS / "crossing.toml")
    moved = seed_variant(crossing, 2)
    a = np.array([r.start for r in crossing.robots])
    b = np.array([r.start for r in moved.robots])
    assert [r.goal for r in moved.robots] == [r.goal for r in crossing.robots]
    assert 0 < np.max(np.abs(b[:, :2] - a[:, :2])) <= 0.02
    assert 0 < np.max(np.abs(b[:, 2] - a[:, 2])) <= 0.1
    assert seed_variant(crossing, 2) == moved  # from the seed, reproducibly


def test_at_fault_is_the_robot_at_fault_count_of_a_run_with_one_of_each() -> None:
    """A tiny world: r1 drives into a person walking slowly ahead of it (the robot's
    fault), a person walks into r2 standing still (the person's): at fault is 1."""
    scenario = scenario_from_mapping({
        "name": "blame", "seed": 0, "duration_s": 20,
        "world": {"bounds": [-4, -4, 4, 4], "walls": False},
        "robots": [{"id": "r1", "start": [-2.0, 0.0, 0.0], "goal": [3.0, 0.0]},
                   {"id": "r2", "start": [2.0, 2.0, 0.0], "goal": [3.0, 3.0]}],
        "humans": [
            {"id": "h1", "speed": 0.05, "waypoints": [[-1.3, 0.0], [3.0, 0.0]], "loop": False},
            {"id": "h2", "speed": 0.5, "waypoints": [[2.0, 3.5], [2.0, -3.0]], "loop": False}],
    }, source="test")
    world = world_from_scenario(scenario, np.random.default_rng(0))
    for _ in range(400):  # 4 s: both contacts start at 2.3 s
        world.set_command("r1", 0.2, 0.0)
        world.step()
    metrics = world.report(planner={}, messages={})
    assert sorted((c["a"], c["b"]) for c in metrics["collisions"]) == [("r1", "h1"),
                                                                       ("r2", "h2")]
    assert at_fault(metrics) == 1  # not 0 (every contact with a person excused), not 2
    cols = metrics_columns(metrics)
    assert (cols["n_collisions"], cols["n_at_fault"], cols["n_human_at_fault"]) == (2, 1, 1)


def test_contract_kinds_of_a_run_sum_to_its_violations() -> None:
    """A person crosses a robot's path at 1 m/s: its invariant sets are entered."""
    scenario = scenario_from_mapping({
        "name": "crossed", "seed": 1, "duration_s": 10, "world": {"bounds": [-2, -2, 2, 2]},
        "sim": {"contract_tolerance_m": 0.0},
        "robots": [{"id": "r1", "start": [-1.0, 0.0, 0.0], "goal": [1.0, 0.0]}],
        "humans": [{"id": "h1", "speed": 1.0, "waypoints": [[0.0, -1.5], [0.0, 1.5]]}],
    }, source="test")
    run = run_case(Case(scenario, "invariant_set", 0))
    assert run["contract_violations"] > 0
    assert run["contract_body_entered"] > 0
    assert sum(run[c] for c in CONTRACT_COLUMNS) == run["contract_violations"]
    (row,) = summarise([run, {**run, "seed": 2}])
    assert row["contract_violations"] == 2 * run["contract_violations"]
    assert sum(row[c] for c in CONTRACT_COLUMNS) == row["contract_violations"]


def _run(policy: str, seed: int, n: int, reached: int, contacts: int = 0,
         humans: int = 0, stalled: int = 0) -> dict:
    robots = {f"r{i}": {"reached": i < reached, "path_length_m": 1.0 + i + (policy == "decoupled"),
                        "mean_curvature": 2.0 * i} for i in range(n)}
    return {"scenario": "x", "policy": policy, "seed": seed, "n_robots": n, "n_humans": humans,
            "n_reached": reached, "n_collisions": contacts,
            "success": reached == n and not contacts,
            "makespan_s": 10.0 if reached == n else None, "robots": robots,
            "statuses": {"ok": 10, "stalled": stalled}, "wall_s": 1.0}


def test_table_one_pairs_the_same_seed_and_skips_people_and_other_sizes() -> None:
    runs = [_run("invariant_set", 1, 4, 4), _run("decoupled", 1, 4, 4),
            _run("decoupled", 2, 4, 4),  # no proposed run to pair with
            _run("invariant_set", 3, 4, 4, humans=1), _run("decoupled", 3, 4, 4, humans=1),
            _run("invariant_set", 4, 5, 5), _run("decoupled", 4, 5, 5)]
    rows = table_one(runs)
    assert [(r["seed"], r["robot"]) for r in rows] == [(1, f"r{i}") for i in range(4)]
    assert all(r["difference_m"] == -1.0 for r in rows)


def test_swap_rows_count_deadlocks_only_in_contact_free_runs() -> None:
    runs = [_run("invariant_set", 0, 8, 6, stalled=5), _run("invariant_set", 1, 8, 8),
            _run("invariant_set", 2, 8, 7, contacts=1)]
    (row,) = swap_rows(runs, scan_rate_hz=5.0)
    assert row["deadlocked_robots"] == 2 and row["runs_with_deadlock"] == 1
    assert row["stalled_plans"] == 5 and row["fallback_robot_s"] == 1.0
    assert row["runs_with_fallback"] == 1 and row["runs_with_fallback_all_arrived"] == 0
    assert row["success_rate"] == pytest.approx(1 / 3)


def test_parse_sizes() -> None:
    assert parse_sizes("4, 8,16") == [4, 8, 16]
    for bad in ("", "0,4", "a"):
        with pytest.raises(argparse.ArgumentTypeError):
            parse_sizes(bad)


@pytest.mark.parametrize(("table", "flag", "want"), [
    (None, None, "invariant_set"), ("decoupled", None, "decoupled"),
    ("decoupled", "invariant_set", "invariant_set"), (None, "decoupled", "decoupled")])
def test_up_policy_flag_wins_over_the_agent_table(tmp_path: Path, table, flag, want) -> None:
    text = (SCENARIOS / "crossing.toml").read_text()
    if table is not None:
        text = text.replace('[agent]\n', f'[agent]\npolicy = "{table}"\n')
    path = tmp_path / "s.toml"
    path.write_text(text)
    argv = ["up", str(path)] + ([] if flag is None else ["--policy", flag])
    args = build_parser("up").parse_args(argv)
    scenario = launcher._load(args)
    launcher.prepare_run(scenario, tmp_path / "run")
    for robot in scenario.robots:
        assert launcher.agent_params(scenario, robot).get("policy", "invariant_set") == want
        # what the agent process reads
        assert load_params(tmp_path / "run" / "params" / f"{robot.id}.toml").policy == want


def test_merge_lets_a_later_sweep_replace_runs_and_renders_both_policies(tmp_path: Path,
                                                                         capsys) -> None:
    cfg = {"seeds": 1, "command": "a", "machine": {"cpu": "x", "cores": 2}, "wall_s": 1.0,
           "runner": "r"}
    old = _run("decoupled", 1, 4, 3)
    first = {"config": cfg, "runs": [_run("invariant_set", 1, 4, 4), old]}
    second = {"config": {**cfg, "command": "b"}, "runs": [_run("decoupled", 1, 4, 4)]}
    files = []
    for i, doc in enumerate((first, second)):
        for r in doc["runs"]:
            r.update(mean_time_to_goal_s=None, mean_path_length_m=None, mean_curvature=None,
                     min_clearance_m=0.1, compute_ms=[0.5], n_at_fault=0, seed_index=0)
        files.append(tmp_path / f"{i}.json")
        files[-1].write_text(json.dumps(doc))
    out = tmp_path / "merged"
    assert main(["bench", "suite", "--merge", *map(str, files), "--out", str(out)]) == 0
    doc = json.loads((out / "suite.json").read_text())
    assert len(doc["runs"]) == 2
    dec = next(s for s in doc["summary"] if s["policy"] == "decoupled")
    assert dec["success_rate"] == 1.0  # the later sweep's run
    # runs written before the per-kind columns: unknown, not zero
    assert all(dec[c] is None for c in CONTRACT_COLUMNS)
    assert "| – | – | – | – |" in (out / "suite.md").read_text()
    assert doc["config"]["command"] == "a; b"
    assert main(["bench", "suite", "--merge", str(tmp_path / "missing.json")]) == 2
