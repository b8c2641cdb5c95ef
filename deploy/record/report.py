"""``insetnav report RUN``: metrics and figures of a recorded run (a run folder or an MCAP file).

The recording (``run.mcap`` of ``insetnav record``) is the source: its ground truth
(``NS/sim/state``, at the sim's state rate) is fed to the same
:class:`~sim_world.monitor.metrics.MetricsAccumulator` the simulator uses, so the recomputed
metrics differ from the simulator's own only by the coarser sampling (state rate instead
of every physics step). The scenario comes from the file's attachment, else from
``scenario.toml`` beside it; without one, goals come from the recorded Goal messages and
there is no static map.

Outputs (into the run folder, or ``--out``): ``metrics.json`` (or ``metrics_recorded.json``
when a ``metrics.json`` of the runtime is already there: it is never overwritten),
``trajectories.png``, ``trajectories_xyt.png``, ``clearance.png``, ``planner.png``.
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Iterable
from pathlib import Path
from typing import Final

import numpy as np

from deploy.errors import ReportError
from deploy.record.recording import Recording, load_recording, static_map_of
from schemas.errors import UsageError
from schemas.scenario import ScenarioError
from sim_world.monitor.metrics import MetricsAccumulator, is_planner_call, planner_compute

__all__ = ["RUN_MCAP", "compare", "recompute_metrics", "register", "report_run", "run"]

#: the recording's name inside a run folder
RUN_MCAP: Final = "run.mcap"


def _planner_summary(rec: Recording) -> dict:
    # as sim_world counts in a live run
    return {**planner_compute([p.compute_ms for plans in rec.plans.values() for p in plans
                               if is_planner_call(p.status, p.compute_ms)]),
            "deadline_misses": int(sum(s.deadline_misses for s in rec.statuses.values())),
            "stops_towards_people": int(sum(s.stops_towards_people
                                            for s in rec.statuses.values()))}


def recompute_metrics(rec: Recording) -> dict:
    """The metrics.json document of the recorded ground truth (deploy/docs/contract.md,
    "Run outputs")."""
    if not rec.states:
        raise ReportError("the recording has no ground truth (no sim/state messages)")
    ids: list[str] = []
    goals: list[tuple[float, float]] = []
    tols: list[float] = []
    if rec.scenario is not None:
        for robot in rec.scenario.resolved_robots():
            ids.append(robot.id)
            goals.append((robot.goal[0], robot.goal[1]))
            tols.append(float(robot.goal_tolerance or 0.05))
    name = rec.scenario.name if rec.scenario is not None else "recorded"
    seed = rec.scenario.seed if rec.scenario is not None else 0
    acc = MetricsAccumulator(ids, np.array(goals).reshape(-1, 2), np.array(tols), name, seed)
    smap = static_map_of(rec)
    for state in rec.states:
        for body in state.bodies:
            if body.kind == "robot" and body.id not in acc.robot_ids:
                goal = rec.goals.get(body.id)
                acc.add_robot(body.id, None if goal is None else (goal.x, goal.y),
                              0.05 if goal is None else goal.tolerance)
        bodies = state.bodies
        acc.update(state.stamp, [b.id for b in bodies], [b.kind for b in bodies],
                   np.array([(b.x, b.y) for b in bodies]).reshape(-1, 2),
                   np.array([(b.vx, b.vy) for b in bodies]).reshape(-1, 2),
                   np.array([b.radius for b in bodies]), smap)
    rejected = sum(sum(s.rejected.values()) for s in rec.statuses.values())
    return acc.to_dict(planner=_planner_summary(rec), messages={"rejected": int(rejected)})


def _inputs(run_path: Path) -> tuple[Path, Path | None, Path]:
    """(mcap file, scenario file or None, default output folder) of a run folder or file."""
    if run_path.is_dir():
        mcap_path = run_path / RUN_MCAP
        if not mcap_path.is_file():
            raise ReportError(f"{run_path}: no {RUN_MCAP} in this run folder")
        return mcap_path, run_path / "scenario.toml", run_path
    if run_path.is_file():
        return run_path, run_path.parent / "scenario.toml", run_path.parent
    raise ReportError(f"{run_path}: no such run folder or file")


def report_run(run_dir: Path, out_dir: Path | None = None) -> list[Path]:
    """Recompute the metrics and draw the figures of a run; return the files written.

    ``run_dir`` is a run folder (with ``run.mcap``) or an MCAP file. Raises ReportError.
    """
    from deploy.record import figures

    mcap_path, scenario_file, default_out = _inputs(Path(run_dir))
    out = Path(out_dir) if out_dir is not None else default_out
    out.mkdir(parents=True, exist_ok=True)
    rec = load_recording(mcap_path, scenario_file)
    metrics = recompute_metrics(rec)
    metrics_path = out / "metrics.json"
    if metrics_path.exists():
        metrics_path = out / "metrics_recorded.json"
    metrics_path.write_text(json.dumps(metrics, indent=2))
    written = [metrics_path]
    written += figures.draw_all(rec, metrics, static_map_of(rec), out)
    return written


def compare(recorded: dict, runtime: dict) -> Iterable[str]:
    """Lines comparing the recomputed metrics with the runtime's (the largest differences)."""
    yield f"success: recorded {recorded['success']}, runtime {runtime.get('success')}"
    for key in ("makespan_s", "min_clearance_m", "n_collisions"):
        yield f"{key}: recorded {recorded.get(key)}, runtime {runtime.get(key)}"
    for quantity in ("path_length_m", "mean_curvature", "time_to_goal_s"):
        worst = 0.0
        for rid, row in recorded["robots"].items():
            other = runtime.get("robots", {}).get(rid, {}).get(quantity)
            if row.get(quantity) is not None and other is not None:
                worst = max(worst, abs(row[quantity] - other))
        yield f"{quantity}: largest per-robot difference {worst:.4g}"


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("report", help="metrics and figures of a recorded run")
    parser.add_argument("run", type=Path, help="run folder (with run.mcap) or an MCAP file")
    parser.add_argument("--out", type=Path, help="output folder (default: the run folder)")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    try:
        written = report_run(args.run, args.out)
    except (ReportError, ScenarioError) as err:
        raise UsageError(str(err)) from err
    recorded = json.loads(written[0].read_text())
    runtime_file = written[0].with_name("metrics.json")
    if runtime_file != written[0]:
        for line in compare(recorded, json.loads(runtime_file.read_text())):
            print(f"  {line}")
    clearance = recorded["min_clearance_m"]
    print(f"{recorded['scenario']}: success {recorded['success']}, "
          f"makespan {recorded['makespan_s']} s, {recorded['n_collisions']} collisions, "
          f"min clearance {'-' if clearance is None else format(clearance, '.3f')} m")
    for path in written:
        print(f"  wrote {path}")
    return 0
