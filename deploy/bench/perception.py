"""``insetnav bench perception``: the tracker against simulator ground truth, and its effect.

Replay mode (default): record scans, poses and the true state of every body from a
scenario run in sim_world (or ``--load`` a recording saved with ``--save``), replay
them through a fresh :class:`agent.perception.Perception` per robot and report, against
ground truth: velocity RMSE and bias by range and by relative speed, how often a
moving body is missed (treated static), the false moving-track rate on static walls,
track latency (scans from first sight to a confirmed moving track) and update time
(CPU time of the thread, so a shared machine does not inflate it).

``--closed-loop``: each scenario x seed is run with perception on (for every
velocity mode in ``--variants``) and with every point treated as static (perception
disabled), reporting collisions, min clearance and makespan. These runs go through
:func:`deploy.run.offline.run_offline`, i.e. the agents' own AgentRuntime in lockstep.
The recordings for the replay come from the small harness :func:`record_run` here
(World + Navigator + Perception, true pose at every scan stamp), which also exposes
the true state of every body at every scan.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import time
from collections import defaultdict

import numpy as np

from agent.errors import InvalidScanError
from agent.navigator import Navigator
from agent.params import NavigatorParams, params_from_mapping
from agent.perception import Perception, PerceptionParams
from agent.perception.scoring import binned_errors, mode_coverage, truth_labels
from agent.scan import ScanInput
from deploy.run.launcher import agent_params, scenario_path
from deploy.run.offline import run_offline
from schemas.errors import UsageError
from schemas.scenario import Scenario, load_scenario
from sim_world.build import lidar_spec, world_from_scenario

__all__ = ["add_arguments", "evaluate", "record_run", "run"]

_RANGE_BINS = (0.0, 1.0, 2.0, 3.0, 5.0, 8.0)
_SPEED_BINS = (0.0, 0.25, 0.5, 0.75, 1.0, 1.5, 10.0)
_MOVING_MPS = 0.1  # a body this fast or faster is moving in the ground truth
_STILL_MPS = 0.02
_NEAR_M = 1.5  # centre distance below which a neighbour can limit the robot's next set
_FRESH_SCANS = 6  # unseen this long (1.2 s at 5 Hz), the tracker has forgotten the body


def _variant(scenario: Scenario, seed: int, noise: float | None) -> Scenario:
    update: dict[str, object] = {"seed": seed}
    if noise is not None:
        update["sensor"] = scenario.sensor.model_copy(update={"noise_std": noise})
    return scenario.model_copy(update=update)


def record_run(scenario: Scenario, pparams: PerceptionParams) -> list[dict]:
    """Run a scenario to its end with perception on; every scan with the true state of
    every body (ids, poses (K, 3), velocities (K, 2) world, radii (K,)) at its stamp."""
    world = world_from_scenario(scenario, np.random.default_rng(scenario.seed))
    spec = lidar_spec(scenario)
    angles = spec.angles()
    navs: dict[str, Navigator] = {}
    percs: dict[str, Perception] = {}
    for robot in scenario.robots:
        navs[robot.id] = Navigator(params_from_mapping(agent_params(scenario, robot)))
        navs[robot.id].set_goal(np.array(robot.goal))
        percs[robot.id] = Perception(pparams)
    frame_every = max(1, round(scenario.sim.physics_hz / scenario.sim.mocap_hz))
    records: list[dict] = []
    while not world.all_arrived() and world.t < scenario.duration_s:
        t = world.t
        snap = world.snapshot()
        pose_of = dict(zip(snap.ids, snap.poses, strict=True))
        due = [rid for rid in world.due_scans() if rid in navs]
        for rid, row in zip(due, world.scans(due) if due else [], strict=True):
            pose = pose_of[rid]
            ranges = row.astype(np.float64)
            m = percs[rid].update(ranges, angles, pose, t, spec.range_min, spec.range_max)
            scan = ScanInput(ranges, spec.angle_min, spec.angle_increment,
                             velocities=m.velocities, moving=m.moving,
                             unconfirmed=m.unconfirmed, bodies=m.track_id >= 0)
            with contextlib.suppress(InvalidScanError):  # the navigator holds itself
                navs[rid].on_scan(scan, pose, t)
            records.append({"robot": rid, "t": t, "ranges": row, "pose": pose.copy(),
                            "ids": snap.ids, "poses": snap.poses,
                            "velocities": snap.velocities, "radii": snap.radii})
        if world.step_index % frame_every == 0:
            for rid, nav in navs.items():
                world.set_command(rid, *nav.on_pose(pose_of[rid], t))
        world.step()
    return records


def evaluate(records: list[dict], angles: np.ndarray, range_min: float, range_max: float,
             noise: float, pparams: PerceptionParams) -> dict:
    """Replay the records (per robot, in stamp order) and score against their truth."""
    nav = NavigatorParams()
    percs: dict[str, Perception] = defaultdict(lambda: Perception(pparams))
    rows: list[tuple[float, float, np.ndarray, np.ndarray]] = []  # range, rel speed, est, true
    counts = defaultdict(int)
    wall_tracks: set[tuple[str, int]] = set()
    episodes: dict[tuple[str, str], list[int | None]] = defaultdict(list)
    first: dict[tuple[str, str], int] = {}  # scan count of the observer at first sight
    last: dict[tuple[str, str], int] = {}
    seen_scans: dict[str, int] = defaultdict(int)
    upd_ms: list[float] = []
    cover: list[tuple[str, np.ndarray, np.ndarray]] = []  # class, est, true (moving bodies)
    near: list[bool] = []  # the body is within _NEAR_M: where the constraint can bind
    for rec in records:
        rid, pose = rec["robot"], rec["pose"]
        observer = f"{rec.get('run', '')}/{rid}"
        ranges = np.asarray(rec["ranges"], dtype=np.float64)
        # CPU time of this thread: the machine may be shared, and waiting is not cost
        t0 = time.thread_time_ns()
        m = percs[observer].update(ranges, angles, pose, rec["t"], range_min, range_max)
        upd_ms.append((time.thread_time_ns() - t0) * 1e-6)
        truth = truth_labels(pose, ranges, angles, rec["poses"][:, :2], rec["radii"],
                             3.0 * noise + 0.02)
        good = np.isfinite(ranges) & (ranges >= range_min) & (ranges <= range_max)
        wall = good & (truth < 0)
        counts["wall_beams"] += int(wall.sum())
        counts["wall_moving_beams"] += int((wall & m.moving).sum())
        counts["wall_unconfirmed_beams"] += int((wall & m.unconfirmed).sum())
        counts["scans"] += 1
        counts["scans_wall_moving"] += int((wall & m.moving).any())
        wall_tracks.update((observer, int(i)) for i in np.unique(m.track_id[wall & m.moving]))
        c, s = math.cos(pose[2]), math.sin(pose[2])
        me = rec["ids"].index(rid)
        v_self = rec["velocities"][me]
        seen_scans[observer] += 1
        now = seen_scans[observer]
        for k in np.unique(truth[truth >= 0]).tolist():
            on = truth == k
            if on.sum() < 2 or k == me:
                continue
            body = rec["ids"][k]
            v_true = rec["velocities"][k]
            speed = float(np.hypot(*v_true))
            moving = m.moving[on].mean() >= 0.5
            kind = "moving" if moving else "unconfirmed" if m.unconfirmed[on].mean() >= 0.5 \
                else "static"
            vs = m.velocities[on & m.moving].mean(axis=0) if moving else np.zeros(2)
            v_est = np.array([c * vs[0] - s * vs[1], s * vs[0] + c * vs[1]])
            if speed >= _MOVING_MPS:
                counts[f"moving_body_{kind}"] += 1
                cover.append((kind, v_est, v_true))
                near.append(float(np.hypot(*(rec["poses"][k, :2] - pose[:2]))) < _NEAR_M)
                key = (observer, body)
                # a fresh sighting: first ever, or after longer unseen than a track lives
                if now - last.get(key, -_FRESH_SCANS) >= _FRESH_SCANS:
                    first[key] = now
                    episodes[key].append(None)
                last[key] = now
                if moving and episodes[key][-1] is None:
                    episodes[key][-1] = now - first[key] + 1
            elif speed <= _STILL_MPS:
                counts[f"still_body_{kind}"] += 1
            if moving:
                dist = float(np.hypot(*(rec["poses"][k, :2] - pose[:2])))
                rows.append((dist, float(np.hypot(*(v_true - v_self))), v_est, v_true))
    lat = [x for eps in episodes.values() for x in eps]
    done = [x for x in lat if x is not None]
    ms = np.asarray(upd_ms)
    scan_minutes = counts["scans"] / (5.0 * 60.0)
    moving_total = sum(counts[f"moving_body_{k}"] for k in ("moving", "unconfirmed", "static"))
    return {
        "velocity_by_range": binned_errors(rows, 0, _RANGE_BINS),
        "velocity_by_relative_speed": binned_errors(rows, 1, _SPEED_BINS),
        "velocity_all": binned_errors(rows, 0, (0.0, 100.0)),
        "moving_body_scans": moving_total,
        "moving_body_fraction": {k: counts[f"moving_body_{k}"] / max(moving_total, 1)
                                 for k in ("moving", "unconfirmed", "static")},
        "still_body_scans": {k: counts[f"still_body_{k}"]
                             for k in ("moving", "unconfirmed", "static")},
        "wall_beam_moving_rate": counts["wall_moving_beams"] / max(counts["wall_beams"], 1),
        "wall_beam_unconfirmed_rate": counts["wall_unconfirmed_beams"]
        / max(counts["wall_beams"], 1),
        "scans_with_moving_wall_beam": counts["scans_wall_moving"] / max(counts["scans"], 1),
        "false_wall_tracks_per_robot_minute": len({k for k in wall_tracks if k[1] >= 0})
        / max(scan_minutes, 1e-9),
        "mode_coverage": mode_coverage(cover, nav.horizon, nav.margin, nav.v_max_obstacle),
        "mode_coverage_near": mode_coverage([c for c, ok in zip(cover, near, strict=True) if ok],
                                            nav.horizon, nav.margin, nav.v_max_obstacle),
        "latency_scans": {"episodes": len(lat), "confirmed": len(done),
                          "median": float(np.median(done)) if done else None,
                          "p90": float(np.percentile(done, 90)) if done else None},
        "update_cpu_ms": {"median": float(np.median(ms)), "p90": float(np.percentile(ms, 90)),
                      "p99": float(np.percentile(ms, 99)), "max": float(ms.max())},
        "scans": counts["scans"],
    }


def _save(path: str, records: list[dict], meta: dict) -> None:
    arrays: dict[str, np.ndarray] = {"meta": np.array(json.dumps(meta))}
    for i, rec in enumerate(records):
        for key in ("ranges", "pose", "poses", "velocities", "radii"):
            arrays[f"{i}/{key}"] = np.asarray(rec[key])
        arrays[f"{i}/info"] = np.array(json.dumps({"robot": rec["robot"], "t": rec["t"],
                                                   "run": rec.get("run", ""),
                                                   "ids": list(rec["ids"])}))
    np.savez_compressed(path, **arrays)


def _load(path: str) -> tuple[list[dict], dict]:
    with np.load(path) as data:
        meta = json.loads(str(data["meta"]))
        records = []
        for i in range(meta["n"]):
            info = json.loads(str(data[f"{i}/info"]))
            rec = {k: data[f"{i}/{k}"] for k in ("ranges", "pose", "poses", "velocities",
                                                  "radii")}
            records.append({**rec, "robot": info["robot"], "t": info["t"],
                            "run": info["run"], "ids": tuple(info["ids"])})
    return records, meta


def _replay(args: argparse.Namespace, pparams: PerceptionParams) -> dict:
    if args.load:
        records, meta = _load(args.load)
    else:
        records, meta = [], {}
        for name in args.scenario:
            base = load_scenario(scenario_path(name))
            for k in range(args.seeds):
                sc = _variant(base, base.seed + k, args.noise)
                rec = record_run(sc, pparams)
                for r in rec:
                    r["run"] = f"{name}/{k}"  # one tracker per run and robot
                records.extend(rec)
                spec = lidar_spec(sc)
                meta = {"beams": spec.beams, "angle_min": spec.angle_min,
                        "angle_increment": spec.angle_increment, "range_min": spec.range_min,
                        "range_max": spec.range_max, "noise": sc.sensor.noise_std}
        meta["n"] = len(records)
        if args.save:
            _save(args.save, records, meta)
    angles = meta["angle_min"] + meta["angle_increment"] * np.arange(meta["beams"])
    return evaluate(records, angles, meta["range_min"], meta["range_max"], meta["noise"],
                    pparams)


def _closed_loop_table(args: argparse.Namespace, pparams: PerceptionParams) -> list[dict]:
    rows = []
    # tracked_static: tracks found (so the runtime knows which points are bodies) but
    # every point planned as static: isolates the moving-point constraints themselves
    frozen = pparams.model_copy(update={"confirm_hits": 1, "static_speed_mps": 1e6,
                                        "max_speed_mps": 1e6})
    variants = [(v if v in ("static", "tracked_static") else f"perception/{v}", v)
                for v in args.variants]
    for name in args.scenario:
        base = load_scenario(scenario_path(name))
        for label, mode in variants:
            runs = []
            for k in range(args.seeds):
                sc = _variant(base, base.seed + k, args.noise)
                override: dict[str, object] = {"perception": {"enabled": False}}
                if mode == "tracked_static":
                    override = {"perception": frozen.model_dump()}
                elif mode != "static":
                    override = {"velocity_mode": mode, "perception": pparams.model_dump()}
                result = run_offline(sc, params_override={**args.nav_overrides, **override})
                metrics = dict(result.metrics)
                metrics["wall_s"] = result.wall_s
                runs.append(metrics)
                if not args.json:
                    print(f"  {name} {label} seed {sc.seed}: success {metrics['success']} "
                          f"collisions {metrics['n_collisions']} min clear "
                          f"{metrics['min_clearance_m']} makespan {metrics['makespan_s']} "
                          f"({result.wall_s:.0f} s)", flush=True)
            clear = [r["min_clearance_m"] for r in runs if r["min_clearance_m"] is not None]
            spans = [r["makespan_s"] for r in runs if r["makespan_s"] is not None]
            rows.append({
                "scenario": name, "variant": label, "runs": len(runs),
                "success": sum(r["success"] for r in runs),
                "collisions": sum(r["n_collisions"] for r in runs),
                "runs_with_collision": sum(r["n_collisions"] > 0 for r in runs),
                "min_clearance_m": min(clear) if clear else None,
                "median_min_clearance_m": float(np.median(clear)) if clear else None,
                "makespan_median_s": float(np.median(spans)) if spans else None,
                "makespan_max_s": max(spans) if spans else None,
                "all_arrived": len(spans),
                "plan_ms_median": float(np.median([r["planner"]["compute_ms_median"]
                                                   for r in runs])),
                "wall_s": float(sum(r["wall_s"] for r in runs)),
            })
            if not args.json:
                _print_closed(rows[-1])
    return rows


def _print_closed(r: dict) -> None:
    def f(x: float | None, spec: str) -> str:
        return "-" if x is None else format(x, spec)
    print(f"{r['scenario']:>16} {r['variant']:>26}  ok {r['success']:>2}/{r['runs']}  "
          f"collisions {r['collisions']:>3} (in {r['runs_with_collision']} runs)  "
          f"min clear {f(r['min_clearance_m'], '+.3f')} (median "
          f"{f(r['median_min_clearance_m'], '+.3f')})  makespan median "
          f"{f(r['makespan_median_s'], '.1f')} max {f(r['makespan_max_s'], '.1f')} s "
          f"[{r['all_arrived']} finished]  plan {r['plan_ms_median']:.2f} ms  "
          f"({r['wall_s']:.0f} s)", flush=True)


def _print_replay(rep: dict) -> None:
    u = rep["update_cpu_ms"]
    print(f"scans {rep['scans']}, update CPU ms median {u['median']:.3f} p90 {u['p90']:.3f} "
          f"p99 {u['p99']:.3f} max {u['max']:.3f}")
    for title, key in (("range (m)", "velocity_by_range"),
                       ("relative speed (m/s)", "velocity_by_relative_speed"),
                       ("all", "velocity_all")):
        print(f"velocity error by {title}:")
        for b in rep[key]:
            print(f"  [{b['lo']:.2f}, {b['hi']:.2f})  n {b['n']:>6}  rmse {b['rmse']:.3f} m/s  "
                  f"|err| p50 {b['p50']:.3f} p95 {b['p95']:.3f}  "
                  f"speed bias {b['speed_bias']:+.3f} m/s  mean err "
                  f"({b['mean_err'][0]:+.3f}, {b['mean_err'][1]:+.3f})")
    fr = rep["moving_body_fraction"]
    print(f"moving body-scans {rep['moving_body_scans']}: on moving tracks {fr['moving']:.3f}, "
          f"unconfirmed {fr['unconfirmed']:.3f}, missed (static) {fr['static']:.3f}")
    print(f"still body-scans (moving/unconfirmed/static): {rep['still_body_scans']}")
    print(f"static walls: moving beams {rep['wall_beam_moving_rate']:.5f}, unconfirmed beams "
          f"{rep['wall_beam_unconfirmed_rate']:.5f}, scans with a moving wall beam "
          f"{rep['scans_with_moving_wall_beam']:.4f}, false moving wall tracks "
          f"{rep['false_wall_tracks_per_robot_minute']:.2f} per robot-minute")
    for key, what in (("mode_coverage", "all"), ("mode_coverage_near", f"< {_NEAR_M} m")):
        print(f"planner rule covers the true motion ({what} moving body-scans): " + ", ".join(
            f"{k} {v:.3f}" for k, v in rep[key].items()))
    lat = rep["latency_scans"]
    print(f"latency: {lat['confirmed']}/{lat['episodes']} sightings confirmed moving, "
          f"median {lat['median']} p90 {lat['p90']} scans")


def run(args: argparse.Namespace) -> int:
    try:
        pparams = PerceptionParams.model_validate(json.loads(args.params or "{}"))
    except (ValueError, TypeError) as err:
        raise UsageError(f"--params: {err}") from err
    try:
        args.nav_overrides = dict(json.loads(args.nav or "{}"))
    except (ValueError, TypeError) as err:
        raise UsageError(f"--nav: {err}") from err
    try:
        if args.closed_loop:
            out: object = _closed_loop_table(args, pparams)
        else:
            out = _replay(args, pparams)
            if not args.json:
                _print_replay(out)  # type: ignore[arg-type]
    except (OSError, ValueError) as err:
        raise UsageError(str(err)) from err
    if args.json:
        print(json.dumps(out))
    return 0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", nargs="+", default=["humans_crossing"],
                        help="scenario names or files (default humans_crossing)")
    parser.add_argument("--seeds", type=_positive_int, default=1,
                        help="seeds per scenario: scenario seed + 0..N-1 (default 1)")
    parser.add_argument("--noise", type=float, default=None,
                        help="override the LiDAR range noise std (m)")
    parser.add_argument("--params", default=None, help="PerceptionParams overrides as JSON")
    parser.add_argument("--save", default=None, help="save the recording (.npz) for replays")
    parser.add_argument("--load", default=None, help="replay a saved recording instead")
    parser.add_argument("--closed-loop", action="store_true",
                        help="compare perception on (per --modes) with all-static runs")
    parser.add_argument("--variants", nargs="+", default=["static", "exact"],
                        choices=["static", "tracked_static", "exact", "speed_only",
                                 "direction_only", "worst_case"],
                        help="--closed-loop runs: all-static (perception off), tracked_static "
                        "(bodies tracked, all planned static), or perception with a velocity "
                        "mode (default static exact)")
    parser.add_argument("--nav", default=None,
                        help="--closed-loop: NavigatorParams overrides as JSON, e.g. "
                        "'{\"horizon_s\": 1.0}'")
    parser.add_argument("--json", action="store_true", help="print one JSON document")


def _positive_int(text: str) -> int:
    if int(text) < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text}")
    return int(text)
