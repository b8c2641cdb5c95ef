"""``insetnav bench latency``: scan-to-command through real agent processes vs a zenoh ping-pong.

The bench process plays sim_world and the mocap bridge: it opens a loopback router, starts
N ``insetnav agent`` processes (clients of it), publishes 100 Hz poses to every agent and a
5 Hz scan to each (phases staggered over the period, as sim_world's are), and times, with
``perf_counter_ns`` in this process, a scan's ``put`` to the arrival of the command that
answers the pose of the same stamp (published right after the scan, same priority, so the
agent plans on that scan before it answers the pose): ``answered`` counts those commands,
``answered_on_new_plan`` those of them made on the plan of that scan (``plan_stamp`` equal to
the scan's stamp; a command on an older plan, or on none, answers the pose but not the
scan, and its time is still in the loop figures). In the same run, interleaved with
the scans, an echo process (same client setup, same callback-then-wake pattern as the
agent, no planning) answers a scan-sized ping with a command-sized pong: both sides of the
comparison see the same load. Added latency = loop median - ping-pong median; the target is
at most the agents' planner time (their AgentStatus compute median) + 0.5 ms. Before all
that, :func:`runtime_cost` times the agent runtime alone in this process (no zenoh), which
splits an agent process's CPU into runtime and transport.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import threading
import time
from collections import deque
from pathlib import Path

import numpy as np
import zenoh

from agent.params import NavigatorParams
from agent.runtime import AgentRuntime
from deploy.bench.common import ProcSample, int_list, machine_info, proc_sample
from deploy.bench.planner import make_scene
from deploy.run.processes import ProcessGroup, insetnav_argv
from deploy.run.router import router_config
from schemas.codec import decode, encode
from schemas.connect import ConnectOptions, free_port, zenoh_config
from schemas.errors import DecodeError, SchemaError
from schemas.keys import KeySpace, validate_namespace
from schemas.lifecycle import stop_on_signals
from schemas.messages import AgentStatus, LaserScan, Pose2D, Twist2D

__all__ = ["add_arguments", "echo_main", "run", "runtime_cost", "synthetic_scan"]

_POSE_HZ = 100.0
_TICKS_PER_SCAN = 20  # 5 Hz scans
_GOAL = ("4.0", "3.0")


def synthetic_scan(stamp: float, ranges: np.ndarray) -> LaserScan:
    """A 360-beam LDS-like scan (bench_planner's room with pillars) at ``stamp``."""
    beams = ranges.size
    inc = 2.0 * np.pi / beams
    return LaserScan(stamp=stamp, angle_min=-np.pi, angle_max=-np.pi + (beams - 1) * inc,
                     angle_increment=inc, time_increment=0.0, scan_time=0.2, range_min=0.16,
                     range_max=8.0, ranges=ranges.astype(np.float32))


class _Recorder:
    """Arrival times of samples, appended from zenoh threads (list.append is atomic)."""

    def __init__(self) -> None:
        self.items: list[tuple[int, str, bytes]] = []

    def __call__(self, sample: zenoh.Sample) -> None:
        self.items.append((time.perf_counter_ns(), str(sample.key_expr),
                           sample.payload.to_bytes()))


def _wait_alive(session: zenoh.Session, keys: KeySpace, ids: list[str], timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    want = {keys.alive("agent", i) for i in ids}
    while time.monotonic() < deadline:
        got = {str(r.ok.key_expr) for r in session.liveliness().get(keys.alive("agent", "*"),
                                                                    timeout=1.0)
               if r.ok is not None}
        if want <= got:
            return
        time.sleep(0.2)
    raise TimeoutError(f"agents not alive after {timeout_s} s: {sorted(want)[:4]}...")


def _measure(session: zenoh.Session, keys: KeySpace, ids: list[str], rounds: int,
             ranges: np.ndarray, pids: list[int]) -> dict[str, object]:
    """Stream poses and scans to ``ids`` for ``rounds`` scan periods; returns the case row.

    ``pids`` (the agents' processes) are sampled over 2 s before streaming (idle) and over
    the measured periods (busy: 5 Hz scans, 100 Hz poses).
    """
    idle0 = _samples(pids)
    time.sleep(2.0)
    idle = _usage(idle0, _samples(pids))
    busy0: list[ProcSample | None] = []
    cmds, plans, pongs, statuses = _Recorder(), _Recorder(), _Recorder(), _Recorder()
    subs = [session.declare_subscriber(keys.robot_cmd_vel("*"), cmds),
            # not read: subscribed as sim_world is, so the agents' PlanInfo goes out
            session.declare_subscriber(keys.robot_plan("*"), plans),
            session.declare_subscriber(f"{keys.ns}/bench/pong", pongs),
            session.declare_subscriber(keys.robot_status("*"), statuses)]
    block = zenoh.CongestionControl.BLOCK
    # scans and poses at the same (data) priority: the agent sees the scan first
    pubs = {i: (session.declare_publisher(keys.robot_scan(i), congestion_control=block),
                session.declare_publisher(keys.robot_pose(i), congestion_control=block))
            for i in ids}
    ping_pub = session.declare_publisher(f"{keys.ns}/bench/ping", congestion_control=block)
    ping = encode(synthetic_scan(0.0, ranges))
    scan_sent: dict[tuple[str, float], int] = {}
    ping_sent: list[int] = []
    slot = {i: (k * _TICKS_PER_SCAN) // len(ids) for k, i in enumerate(ids)}
    period_ns = int(1e9 / _POSE_HZ)
    t0 = time.perf_counter_ns()
    warmup = 2 * _TICKS_PER_SCAN
    for tick in range(warmup + rounds * _TICKS_PER_SCAN):
        if tick == warmup:
            busy0 = _samples(pids)
        stamp = round(tick / _POSE_HZ, 6)
        pose = encode(Pose2D(stamp=stamp, x=0.02 * stamp, y=0.0, yaw=0.3))
        for i in ids:
            scan_pub, pose_pub = pubs[i]
            if tick % _TICKS_PER_SCAN == slot[i]:
                payload = encode(synthetic_scan(stamp, ranges))
                sent = time.perf_counter_ns()
                scan_pub.put(payload)
                if tick >= warmup:
                    scan_sent[(i, stamp)] = sent
            pose_pub.put(pose)
        if tick >= warmup and tick % _TICKS_PER_SCAN == _TICKS_PER_SCAN // 2 + 1:
            _sleep_until(t0 + tick * period_ns + period_ns // 2)
            ping_sent.append(time.perf_counter_ns())
            ping_pub.put(ping)
        _sleep_until(t0 + (tick + 1) * period_ns)
    busy = _usage(busy0, _samples(pids))
    time.sleep(1.5)  # the last answers and a status from every agent
    for handle in [*subs, ping_pub, *(p for pair in pubs.values() for p in pair)]:
        handle.undeclare()
    row = _row(ids, rounds, cmds, pongs, statuses, scan_sent, ping_sent)
    for name, (cpu, rss, threads) in (("idle", idle), ("busy", busy)):
        row[f"agent_cpu_{name}"] = cpu
        row[f"agent_rss_mb_{name}"] = rss
        row[f"agent_threads_{name}"] = threads
    return row


def _samples(pids: list[int]) -> list[ProcSample | None]:
    return [proc_sample(p) for p in pids]


def _usage(first: list[ProcSample | None],
           last: list[ProcSample | None]) -> tuple[float, float, int]:
    """Mean CPU (fraction of a core) between two samples, median RSS (MB), max threads."""
    pairs = [(a, b) for a, b in zip(first, last, strict=True)
             if a is not None and b is not None and b.t > a.t]
    if not pairs:
        return float("nan"), float("nan"), 0
    cpu = float(np.mean([(b.cpu_s - a.cpu_s) / (b.t - a.t) for a, b in pairs]))
    return cpu, float(np.median([b.rss_mb for _, b in pairs])), max(b.threads for _, b in pairs)


def _sleep_until(t_ns: int) -> None:
    left = (t_ns - time.perf_counter_ns()) / 1e9
    if left > 0:
        time.sleep(left)


def _row(ids: list[str], rounds: int, cmds: _Recorder, pongs: _Recorder,
         statuses: _Recorder, scan_sent: dict[tuple[str, float], int],
         ping_sent: list[int]) -> dict[str, object]:
    keys_of = {f"/robot/{i}/": i for i in ids}

    def robot(key: str) -> str:
        return next(i for frag, i in keys_of.items() if frag in key)

    loop, on_plan = [], 0
    for t, key, data in cmds.items:
        cmd = decode(data, Twist2D)
        if cmd.answers_stamp is None:
            continue
        k = (robot(key), round(cmd.answers_stamp, 6))
        sent = scan_sent.pop(k, None)
        if sent is not None:
            loop.append((t - sent) / 1e6)
            # the scan's stamp is the pose's (one tick); the agent copies it exactly
            on_plan += cmd.plan_stamp is not None and round(cmd.plan_stamp, 6) == k[1]
    pong_t = [t for t, _, _ in pongs.items]
    pp = [(b - a) / 1e6 for a, b in zip(ping_sent, pong_t, strict=False)]
    compute, misses, plans_n = [], 0, 0
    newest: dict[str, AgentStatus] = {}
    for _, _, data in statuses.items:
        try:
            st = decode(data, AgentStatus)
        except DecodeError:
            continue
        newest[st.robot_id] = st
    for st in newest.values():
        compute.append(st.compute_ms_median)
        misses += st.deadline_misses
        plans_n += st.plans
    loop_a, pp_a = np.array(loop or [np.nan]), np.array(pp or [np.nan])
    planner = float(np.median(compute)) if compute else float("nan")
    added = float(np.median(loop_a) - np.median(pp_a))
    return {
        "agents": len(ids), "scans_sent": rounds * len(ids), "answered": len(loop),
        "answered_on_new_plan": on_plan,
        "loop_ms_median": float(np.median(loop_a)), "loop_ms_p10": float(np.percentile(loop_a, 10)),
        "loop_ms_p99": float(np.percentile(loop_a, 99)),
        "pingpong_ms_median": float(np.median(pp_a)),
        "pingpong_ms_p10": float(np.percentile(pp_a, 10)),
        "pingpong_ms_p99": float(np.percentile(pp_a, 99)), "pings": len(pp),
        "ratio": float(np.median(loop_a) / np.median(pp_a)),
        "added_ms": added, "planner_ms_median": planner,
        "meets_target": bool(added <= planner + 0.5),
        "deadline_misses": misses, "plans": plans_n,
    }


def runtime_cost(seconds: int, ranges: np.ndarray) -> dict[str, float]:
    """CPU of the agent runtime alone (no zenoh) at 5 Hz scans and 100 Hz poses.

    ``AgentRuntime`` is fed decoded messages and its outputs are encoded, as in the agent
    process; the inputs' encoding (the sim side) is outside the timed part. Returns CPU ms
    per second in the planning cycles (a pose that completes a plan) and in the plain pose
    cycles, after one warm-up second.
    """
    runtime = AgentRuntime("r1", NavigatorParams(), time.monotonic,
                           goal=(float(_GOAL[0]), float(_GOAL[1])))
    plan_ns = pose_ns = poses = 0
    for k in range((seconds + 1) * int(_POSE_HZ)):
        stamp = round(k / _POSE_HZ, 6)
        scan = encode(synthetic_scan(stamp, ranges)) if k % _TICKS_PER_SCAN == 0 else None
        pose = encode(Pose2D(stamp=stamp, x=0.02 * stamp, y=0.0, yaw=0.3))
        t0 = time.process_time_ns()
        if scan is not None:
            info = runtime.on_scan(decode(scan, LaserScan))
            if info is not None:
                encode(info)
        cmd, info = runtime.on_pose(decode(pose, Pose2D))
        if info is not None:
            encode(info)
        encode(cmd)
        spent = time.process_time_ns() - t0
        if k < _POSE_HZ:
            continue
        if info is not None:
            plan_ns += spent
        else:
            pose_ns += spent
            poses += 1
    return {"runtime_cpu_ms_per_s": (plan_ns + pose_ns) / seconds / 1e6,
            "planning_cycles_cpu_ms_per_s": plan_ns / seconds / 1e6,
            "pose_cycles_cpu_ms_per_s": pose_ns / seconds / 1e6,
            "pose_cycle_us": pose_ns / max(poses, 1) / 1e3}


def run(args: argparse.Namespace) -> int:
    keys = KeySpace(args.namespace)
    endpoint = f"tcp/127.0.0.1:{args.port or free_port()}"
    connect = ["--connect", endpoint, "--namespace", keys.ns]
    ranges = make_scene(360, 0.0, np.random.default_rng(0)).scan.ranges
    ranges = np.where(np.isfinite(ranges), ranges, np.inf)
    cases: list[dict[str, object]] = []
    before = machine_info()
    in_process = runtime_cost(args.runtime_seconds, ranges)
    with tempfile.TemporaryDirectory() as tmp, zenoh.open(router_config(endpoint)):
        group = ProcessGroup(Path(tmp) / "logs")
        client = zenoh_config(ConnectOptions(connect=(endpoint,), namespace=keys.ns))
        try:
            group.start("echo", [sys.executable, "-m", "deploy.bench.latency", *connect])
            started: list[str] = []
            with zenoh.open(client) as session:
                for n in sorted(set(args.agents)):
                    for k in range(len(started), n):
                        rid = f"b{k}"
                        group.start(f"agent_{rid}", insetnav_argv(
                            "agent", "--id", rid, "--goal", *_GOAL, "--log-level", "WARNING",
                            *connect))
                        started.append(rid)
                    _wait_alive(session, keys, started, timeout_s=60.0 + n)
                    time.sleep(1.0)
                    pids = [group.children[f"agent_{r}"].process.pid for r in started]
                    cases.append(_measure(session, keys, list(started), args.rounds, ranges,
                                          pids))
        finally:
            group.shutdown()
    report = {"machine": before, "loadavg_after": machine_info()["loadavg"],
              "runtime_in_process": in_process, "cases": cases}
    if args.json:
        print(json.dumps(report))
        return 0
    m = report["machine"]
    print(f"machine: {m['cpu']}, {m['cores']} cores, load {m['loadavg']} -> "
          f"{report['loadavg_after']}")
    print(f"{'agents':>6} | {'scan->cmd ms':>20} | {'ping-pong ms':>20} | {'ratio':>5} "
          f"{'added':>6} {'planner':>7} {'ok':>3} | answered")
    print(f"{'':>6} | {'median':>6} {'p10':>6} {'p99':>6} | {'median':>6} {'p10':>6} "
          f"{'p99':>6} |")
    for c in cases:
        print(f"{c['agents']:>6} | {c['loop_ms_median']:6.3f} {c['loop_ms_p10']:6.3f} "
              f"{c['loop_ms_p99']:6.2f} | {c['pingpong_ms_median']:6.3f} "
              f"{c['pingpong_ms_p10']:6.3f} {c['pingpong_ms_p99']:6.2f} | {c['ratio']:5.2f} "
              f"{c['added_ms']:6.3f} {c['planner_ms_median']:7.3f} "
              f"{'yes' if c['meets_target'] else 'no':>3} | {c['answered']}/{c['scans_sent']}")
    for c in cases:
        print(f"{c['agents']:>6} agents, per agent: idle {100 * c['agent_cpu_idle']:.1f}% of a "
              f"core, {c['agent_rss_mb_idle']:.0f} MB, {c['agent_threads_idle']} threads; busy "
              f"{100 * c['agent_cpu_busy']:.1f}%, {c['agent_rss_mb_busy']:.0f} MB, "
              f"{c['agent_threads_busy']} threads")
    r = in_process
    print(f"agent runtime alone (no zenoh): {r['runtime_cpu_ms_per_s']:.1f} ms CPU per second "
          f"= {r['planning_cycles_cpu_ms_per_s']:.1f} planning + "
          f"{r['pose_cycles_cpu_ms_per_s']:.1f} in pose cycles ({r['pose_cycle_us']:.0f} us each)")
    return 0


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--agents", type=int_list, default=[1, 32],
                        help="agent counts, comma-separated (default 1,32)")
    parser.add_argument("--rounds", type=_positive_int, default=50,
                        help="scan periods (0.2 s) measured per case (default 50)")
    parser.add_argument("--port", type=_port, default=0, help="router port (default: a free one)")
    parser.add_argument("--runtime-seconds", type=_positive_int, default=10,
                        help="simulated seconds of the in-process runtime measurement (default 10)")
    parser.add_argument("--namespace", type=_namespace, default="insetnav_bench",
                        help="key-space prefix")


def _positive_int(text: str) -> int:
    value = int(text)  # argparse turns a ValueError into "invalid value"
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text}")
    return value


def _port(text: str) -> int:
    value = int(text)
    if not 0 <= value < 65536:
        raise argparse.ArgumentTypeError(f"not a port (0 for a free one): {text}")
    return value


def _namespace(text: str) -> str:
    try:
        return validate_namespace(text)
    except SchemaError as err:
        raise argparse.ArgumentTypeError(str(err)) from None


def echo_main(argv: list[str]) -> int:
    """The ping-pong peer: a client that answers each ping with a command-sized pong.

    Same shape as an agent (zenoh callback hands over, the main thread wakes and publishes),
    minus decoding and planning.
    """
    parser = argparse.ArgumentParser(prog="deploy.bench.latency (echo)")
    parser.add_argument("--connect", required=True)
    parser.add_argument("--namespace", required=True)
    args = parser.parse_args(argv)
    stop = threading.Event()
    stop_on_signals(stop)
    pending: deque[bytes] = deque()
    wake = threading.Event()

    def on_ping(sample: zenoh.Sample) -> None:
        pending.append(sample.payload.to_bytes())
        wake.set()

    # the size of an agent's command on a plan
    pong = encode(Twist2D(stamp=0.0, v=0.1, omega=0.2, answers_stamp=0.0, plan_stamp=0.0))
    config = zenoh_config(ConnectOptions(connect=(args.connect,), namespace=args.namespace))
    with zenoh.open(config) as session:
        pub = session.declare_publisher(f"{args.namespace}/bench/pong", express=True,
                                        congestion_control=zenoh.CongestionControl.BLOCK)
        sub = session.declare_subscriber(f"{args.namespace}/bench/ping", on_ping)
        while not stop.is_set():
            wake.wait(0.1)
            wake.clear()
            while pending:
                pending.popleft()
                pub.put(pong)
        sub.undeclare()
        pub.undeclare()
    return 0


if __name__ == "__main__":
    sys.exit(echo_main(sys.argv[1:]))
