"""``insetnav bench pi``: instructions of a whole agent process, for the Raspberry Pi budget.

One real ``insetnav agent`` runs under valgrind's callgrind (every thread counted: our
Python, numpy, zenoh's Rust runtime; user space only) behind a loopback router, fed over
zenoh like ``bench latency`` feeds it. callgrind runs code ~50x slower, so the feed is slow
in wall time (poses at ``--pose-hz``, a scan every 20th pose) while the stamps advance as a
100 Hz mocap system's and 5 Hz LiDAR's would. Three windows, counters zeroed before and
dumped after each (``callgrind_control``): idle, poses only, poses and scans. From them:

* idle instructions per wall second (zenoh's timers, the agent's watchdog tick),
* instructions per pose in and command out (transport included),
* instructions per scan in, plan and PlanInfo out (perception, planner, transport),

and the agent at 5 Hz scans and 100 Hz poses, in instructions per second. The Pi 4 estimate
uses stated assumptions (Cortex-A72 at 1.5 GHz; AArch64 instructions per x86-64 instruction
and instructions per cycle as ranges): the instructions are measured, the Pi is not.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import zenoh

from deploy.bench_crowd import free_port
from deploy.bench_latency import synthetic_scan
from deploy.bench_planner import make_scene
from deploy.bench_sim import machine_info
from deploy.processes import ProcessGroup
from deploy.router import router_config
from schemas.bus import Bus, Inbox
from schemas.connect import ConnectOptions, zenoh_config
from schemas.keys import KeySpace
from schemas.messages import AgentStatus, LaserScan, PlanInfo, Pose2D, Twist2D

__all__ = ["PI_ASSUMPTIONS", "Window", "add_arguments", "pi_share", "run"]

_SCAN_EVERY = 20  # poses per scan: 5 Hz scans beside 100 Hz poses
_STAMP_STEP_S = 0.01  # a 100 Hz mocap system's stamps
_POSES_PER_S, _SCANS_PER_S = 100.0, 5.0
#: Cortex-A72 clock (Hz), AArch64 / x86-64 instruction ratio, instructions per cycle: ranges
PI_ASSUMPTIONS = {"clock_hz": 1.5e9, "insn_ratio": (1.0, 1.3), "ipc": (0.8, 1.2)}


@dataclass(frozen=True)
class Window:
    """One counted window: its wall length (s), what was sent and answered, instructions."""

    name: str
    wall_s: float
    poses: int
    scans: int
    commands: int
    plans: int
    instructions: int


def pi_share(instructions_per_s: float) -> tuple[float, float]:
    """(best, worst) share of one Pi 4 core for this many x86-64 instructions per second."""
    a = PI_ASSUMPTIONS
    best = instructions_per_s * a["insn_ratio"][0] / (a["ipc"][1] * a["clock_hz"])
    worst = instructions_per_s * a["insn_ratio"][1] / (a["ipc"][0] * a["clock_hz"])
    return best, worst


def _dump_total(out_dir: Path, before: set[str]) -> int:
    """Instructions in the newest callgrind dump (the ``summary:``/``totals:`` line)."""
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:
        new = sorted(set(glob.glob(str(out_dir / "cg.*"))) - before)
        for path in new:
            for line in Path(path).read_text(errors="replace").splitlines():
                if line.startswith(("summary:", "totals:")):
                    return int(line.split()[1])
        time.sleep(0.5)
    raise RuntimeError("callgrind wrote no dump")


def _callgrind(pid: int, option: str) -> None:
    subprocess.run(["callgrind_control", option, str(pid)], check=True, capture_output=True,
                   timeout=120)


def _window(name: str, seconds: float, pose_hz: float, scans: bool, pid: int, out_dir: Path,
            pose_pub, scan_pub, replies: Inbox, ranges: np.ndarray, k0: int) -> tuple[Window, int]:
    replies.drain()
    before = set(glob.glob(str(out_dir / "cg.*")))
    _callgrind(pid, "-z")
    start = time.monotonic()
    k = k0
    n_pose = n_scan = 0
    while time.monotonic() - start < seconds:
        stamp = round(k * _STAMP_STEP_S, 6)
        if name != "idle":
            if scans and k % _SCAN_EVERY == 0:
                scan_pub.put(synthetic_scan(stamp, ranges))
                n_scan += 1
            pose_pub.put(Pose2D(stamp=stamp, x=0.02 * stamp, y=0.0, yaw=0.3))
            n_pose += 1
        k += 1
        time.sleep(max(0.0, start + (k - k0) / pose_hz - time.monotonic()))
    time.sleep(2.0)  # the last answers leave inside the window
    wall = time.monotonic() - start
    _callgrind(pid, "-d")
    total = _dump_total(out_dir, before)
    items = replies.drain()
    return Window(name, wall, n_pose, n_scan, sum(i.name == "cmd" for i in items),
                  sum(i.name == "plan" for i in items), total), k


def measure(seconds: float, pose_hz: float, out_dir: Path) -> list[Window]:
    """Run the agent under callgrind and count the three windows."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    ns = f"benchpi{os.getpid()}"
    keys = KeySpace(ns)
    ranges = make_scene(360, 0.0, np.random.default_rng(0)).scan.ranges
    ranges = np.where(np.isfinite(ranges), ranges, np.inf)
    python = os.path.realpath(sys.executable)  # valgrind needs the interpreter, not a shim
    group = ProcessGroup(out_dir)
    with zenoh.open(router_config(endpoint)):
        try:
            agent = group.start("agent", [
                "valgrind", "--tool=callgrind", f"--callgrind-out-file={out_dir}/cg.%p",
                python, "-m", "deploy.cli", "agent", "--id", "r1", "--goal", "3", "0",
                "--connect", endpoint, "--namespace", ns])
            with zenoh.open(zenoh_config(ConnectOptions(connect=(endpoint,)))) as session:
                bus = Bus(session, keys)
                replies, status = Inbox(), Inbox()
                bus.subscribe(replies, keys.robot_cmd_vel("r1"), Twist2D, "cmd",
                              keep_every=100_000)
                bus.subscribe(replies, keys.robot_plan("r1"), PlanInfo, "plan",
                              keep_every=100_000)
                bus.subscribe(status, keys.robot_status("r1"), AgentStatus, "status")
                pose_pub = bus.publisher(keys.robot_pose("r1"), Pose2D, express=True)
                scan_pub = bus.publisher(keys.robot_scan("r1"), LaserScan, express=True)
                deadline = time.monotonic() + 600.0
                while not any(i.msg is not None for i in status.drain()):
                    if agent.process.poll() is not None or time.monotonic() > deadline:
                        raise RuntimeError("the agent under callgrind did not start "
                                           f"(log: {out_dir / 'agent.log'})")
                    status.wait(1.0)
                k = 0
                for k in range(2 * _SCAN_EVERY):  # first calls (allocations, caches) go first
                    stamp = round(k * _STAMP_STEP_S, 6)
                    if k % _SCAN_EVERY == 0:
                        scan_pub.put(synthetic_scan(stamp, ranges))
                    pose_pub.put(Pose2D(stamp=stamp, x=0.02 * stamp, y=0.0, yaw=0.3))
                    time.sleep(1.0 / pose_hz)
                time.sleep(3.0)
                k += 1
                windows = []
                for name, length, scans in (("idle", seconds / 2, False),
                                            ("poses", seconds, False),
                                            ("poses+scans", seconds, True)):
                    w, k = _window(name, length, pose_hz, scans, agent.process.pid, out_dir,
                                   pose_pub, scan_pub, replies, ranges, k)
                    windows.append(w)
                bus.close()
        finally:
            group.shutdown(timeout_s=60.0)
    return windows


def summarise(windows: list[Window]) -> dict[str, float]:
    """Instructions per idle second, per pose, per scan, and per second of the full load."""
    idle, poses, both = windows
    idle_per_s = idle.instructions / idle.wall_s
    per_pose = (poses.instructions - idle_per_s * poses.wall_s) / poses.poses
    per_scan = (both.instructions - idle_per_s * both.wall_s - per_pose * both.poses) / both.scans
    per_s = idle_per_s + _POSES_PER_S * per_pose + _SCANS_PER_S * per_scan
    best, worst = pi_share(per_s)
    scan_best, scan_worst = pi_share(per_scan)
    return {"idle_instructions_per_s": idle_per_s, "instructions_per_pose": per_pose,
            "instructions_per_scan": per_scan, "instructions_per_s_at_5hz_100hz": per_s,
            "pi_core_share_best": best, "pi_core_share_worst": worst,
            "pi_ms_per_scan_best": scan_best * 1e3, "pi_ms_per_scan_worst": scan_worst * 1e3}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=60.0,
                        help="length of the poses and poses+scans windows (idle: half)")
    parser.add_argument("--pose-hz", type=float, default=10.0,
                        help="wall-clock pose rate under callgrind (stamps still 10 ms apart)")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def run(args: argparse.Namespace) -> int:
    missing = [tool for tool in ("valgrind", "callgrind_control") if shutil.which(tool) is None]
    if missing:
        print(f"insetnav bench pi needs {' and '.join(missing)} (Debian/Ubuntu: "
              "apt install valgrind)", file=sys.stderr)
        return 2
    if not (args.seconds > 0 and 0 < args.pose_hz <= 20):
        print("--seconds must be > 0 and --pose-hz in (0, 20]", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="insetnav-bench-pi-") as tmp:
        windows = measure(args.seconds, args.pose_hz, Path(tmp))
    for w in windows:
        if w.commands < w.poses or w.plans < w.scans:
            print(f"window {w.name}: the agent answered {w.commands}/{w.poses} poses and "
                  f"{w.plans}/{w.scans} scans: lower --pose-hz", file=sys.stderr)
            return 1
    summary = summarise(windows)
    report = {"machine": machine_info(), "assumptions": PI_ASSUMPTIONS,
              "windows": [asdict(w) for w in windows], **summary}
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"machine: {report['machine']['cpu']}, valgrind callgrind, user-space instructions "
          "of every thread of one agent process")
    for w in windows:
        print(f"  {w.name:12s} {w.wall_s:5.1f} s wall, {w.poses:4d} poses, {w.scans:3d} scans "
              f"-> {w.commands} commands, {w.plans} plans: {w.instructions / 1e6:9.1f} M")
    s = summary
    print(f"idle: {s['idle_instructions_per_s'] / 1e6:.2f} M/s; per pose in + command out: "
          f"{s['instructions_per_pose'] / 1e6:.3f} M; per scan in + plan out: "
          f"{s['instructions_per_scan'] / 1e6:.2f} M")
    print(f"at 5 Hz scans and 100 Hz poses: {s['instructions_per_s_at_5hz_100hz'] / 1e6:.1f} M "
          "instructions per second")
    a = PI_ASSUMPTIONS
    print(f"Pi 4 (assumed: A72 {a['clock_hz'] / 1e9:.1f} GHz, {a['insn_ratio'][0]}-"
          f"{a['insn_ratio'][1]} AArch64 instructions per x86-64 one, IPC {a['ipc'][0]}-"
          f"{a['ipc'][1]}): {100 * s['pi_core_share_best']:.1f}-"
          f"{100 * s['pi_core_share_worst']:.1f}% of one core in user space; per scan "
          f"{s['pi_ms_per_scan_best']:.1f}-{s['pi_ms_per_scan_worst']:.1f} ms; kernel time "
          "(syscalls, wake-ups) is not counted")
    return 0
