"""``insetnav bench pi``: instructions of a whole agent process, for the Raspberry Pi budget.

One real ``insetnav agent`` runs under valgrind's callgrind (every thread counted: our
Python, numpy, zenoh's Rust runtime; user space only) behind a loopback router, fed over
zenoh the messages one robot's runtime got in a crowded run: the busiest robot (most beams
marked moving) of :data:`deploy.bench.scan_sequence.CROWDED` (swap16, seed 1, scans stamped in
[7, 10) s), with that run's parameters and goal. Each message goes out once the one before
was answered, as in lockstep, so callgrind's ~50x slowdown drops nothing; poses are also
paced at ``--pose-hz`` of wall time. First the robot's messages from t = 0 up to the window
(untimed: the tracks and waypoint the run had), then three windows, counters zeroed before
and dumped after each (``callgrind_control``):

* idle (``--seconds`` / 2, nothing sent): zenoh's timers, the agent's watchdog tick,
* poses+scans: the window's recorded poses (20 Hz stamps) and scans (5 Hz), in run order,
* poses (``--seconds``): the robot's last pose again, stamps 10 ms apart (no scans, so after
  ``scan_timeout_s`` of stamps the agent answers with its stale-scan stop),

giving idle instructions per wall second, instructions per pose in and command out
(transport included) and per scan in, plan and PlanInfo out (perception, planner,
transport), and the agent at 5 Hz scans and 100 Hz poses, in instructions per second.
Every command and plan of the recorded part is checked against the run's
(``answers_as_recorded``), every float within a relative 1e-9 (under valgrind numpy takes
other SIMD kernels, and doubles differ in their last bits): the process did the run's
per-scan work. The Pi 4 estimate uses
stated assumptions (Cortex-A72 at 1.5 GHz; AArch64 instructions per x86-64 instruction and
instructions per cycle as ranges): the instructions are measured, the Pi is not.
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
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import TypeVar

import numpy as np
import tomli_w
import zenoh

from deploy.bench.common import machine_info
from deploy.bench.scan_sequence import (
    CROWDED,
    Recorded,
    RobotStream,
    ScanSequence,
    build_sequence,
    close_answer,
)
from deploy.run.processes import ProcessGroup
from deploy.run.router import router_config
from schemas.bus import Bus, Inbox
from schemas.connect import ConnectOptions, free_port, zenoh_config
from schemas.errors import UsageError
from schemas.keys import KeySpace
from schemas.messages import AgentStatus, LaserScan, PlanInfo, Pose2D, Twist2D

__all__ = ["PI_ASSUMPTIONS", "Feed", "Window", "add_arguments", "agent_session", "pi_share",
           "pi_stream", "replay_to_agent", "run", "summarise"]

A = TypeVar("A", Twist2D, PlanInfo)

_STAMP_STEP_S = 0.01  # the poses-only window: a 100 Hz mocap system's stamps
_POSES_PER_S, _SCANS_PER_S = 100.0, 5.0
#: s: the longest wait for one answer (a crowded scan under callgrind takes seconds)
_ANSWER_TIMEOUT_S = 120.0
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


def pi_stream(sequence: ScanSequence) -> RobotStream:
    """The robot whose window scans have the most beams marked moving (median; first wins)."""
    def moving(stream: RobotStream) -> float:
        counts = [e.plan.n_moving for e in stream.window_scans() if e.plan is not None]
        return float(np.median(counts)) if counts else 0.0
    return max(sequence.streams, key=moving)


class Feed:
    """Puts recorded messages to one agent over zenoh, each once the one before is answered.

    The agent keeps the newest unread message of a key only, so a second message sent
    before it read the first would be lost: waiting for the answer (a command stamped
    ``answers_stamp`` = the pose's stamp, a plan stamped as the scan) makes the feed
    lossless whatever the agent's speed, as lockstep does."""

    def __init__(self, bus: Bus, robot_id: str) -> None:
        keys = bus.keys
        self._replies = Inbox()
        bus.subscribe(self._replies, keys.robot_cmd_vel(robot_id), Twist2D, "cmd",
                      keep_every=100_000)
        bus.subscribe(self._replies, keys.robot_plan(robot_id), PlanInfo, "plan",
                      keep_every=100_000)
        self._pose_pub = bus.publisher(keys.robot_pose(robot_id), Pose2D, express=True)
        self._scan_pub = bus.publisher(keys.robot_scan(robot_id), LaserScan, express=True)
        self._cmds: dict[float, Twist2D] = {}
        self._plans: dict[float, PlanInfo] = {}
        self.commands = 0  # commands that answer a pose (not the watchdog's stops)
        self.plans = 0

    def _collect(self) -> None:
        for item in self._replies.drain():
            if isinstance(item.msg, Twist2D) and item.msg.answers_stamp is not None:
                self.commands += 1
                self._cmds[item.msg.answers_stamp] = item.msg
            elif isinstance(item.msg, PlanInfo):
                self.plans += 1
                self._plans[item.msg.stamp] = item.msg

    def _await(self, box: dict[float, A], stamp: float, timeout_s: float) -> A | None:
        deadline = time.monotonic() + timeout_s
        while stamp not in box and time.monotonic() < deadline:
            self._replies.wait(0.5)
            self._collect()
        return box.pop(stamp, None)

    def send(self, msg: Pose2D | LaserScan,
             timeout_s: float = _ANSWER_TIMEOUT_S) -> tuple[Twist2D | None, PlanInfo | None]:
        """Put ``msg``; its answer (command for a pose, plan for a scan), None on timeout."""
        if isinstance(msg, LaserScan):
            self._scan_pub.put(msg)
            return None, self._await(self._plans, msg.stamp, timeout_s)
        self._pose_pub.put(msg)
        return self._await(self._cmds, msg.stamp, timeout_s), None


@contextmanager
def agent_session(stream: RobotStream, out_dir: Path,
                  wrapper: Sequence[str] = ()) -> Iterator[tuple[int, Feed]]:
    """A loopback router and ``insetnav agent`` for ``stream``'s robot, with the run's
    parameters and goal (run under ``wrapper``, e.g. valgrind): (its pid, a Feed to it)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    namespace = f"benchpi{os.getpid()}"
    keys = KeySpace(namespace)
    params_file = out_dir / f"{stream.robot_id}.toml"
    params_file.write_text(tomli_w.dumps(dict(stream.params)))
    # The interpreter itself (valgrind cannot run a shell shim), by the path this process
    # was started with: a venv's python is a symlink, and resolving it would lose the venv's
    # site-packages (Python finds pyvenv.cfg next to the path it was run by).
    python = sys.executable
    group = ProcessGroup(out_dir)
    with zenoh.open(router_config(endpoint)):
        try:
            agent = group.start("agent", [
                *wrapper, python, "-m", "deploy.cli", "agent", "--id", stream.robot_id,
                "--goal", repr(stream.goal[0]), repr(stream.goal[1]),
                "--params", str(params_file), "--connect", endpoint,
                "--namespace", namespace])
            with zenoh.open(zenoh_config(ConnectOptions(connect=(endpoint,)))) as session:
                bus = Bus(session, keys)
                status = Inbox()
                bus.subscribe(status, keys.robot_status(stream.robot_id), AgentStatus, "status")
                feed = Feed(bus, stream.robot_id)
                deadline = time.monotonic() + 600.0
                while not any(i.msg is not None for i in status.drain()):
                    if agent.process.poll() is not None or time.monotonic() > deadline:
                        raise RuntimeError(f"the agent did not start (log: {out_dir}/agent.log)")
                    status.wait(1.0)
                yield agent.process.pid, feed
                bus.close()
        finally:
            group.shutdown(timeout_s=60.0)


def replay_to_agent(feed: Feed, events: Iterable[Recorded],
                    pose_hz: float | None = None) -> tuple[int, int]:
    """Send recorded events (:class:`deploy.bench.scan_sequence.Recorded`) in order, poses at most
    ``pose_hz`` per wall second: (answers that match the run's, answers compared)."""
    start, n_pose, matched, compared = time.monotonic(), 0, 0, 0
    for e in events:
        if isinstance(e.msg, Pose2D) and pose_hz is not None:
            n_pose += 1
            time.sleep(max(0.0, start + n_pose / pose_hz - time.monotonic()))
        answer = feed.send(e.msg)
        compared += 1
        matched += close_answer(e, answer)
    return matched, compared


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


@contextmanager
def _counted(name: str, pid: int, out_dir: Path, feed: Feed,
             sent: list[Pose2D | LaserScan], out: list[Window]) -> Iterator[None]:
    """Zero callgrind's counters, run the body (which appends what it sent), dump them."""
    before = set(glob.glob(str(out_dir / "cg.*")))
    commands, plans = feed.commands, feed.plans
    _callgrind(pid, "-z")
    start = time.monotonic()
    yield
    time.sleep(1.0)  # every answer is in; what the agent does after it stays in the window
    wall = time.monotonic() - start
    _callgrind(pid, "-d")
    total = _dump_total(out_dir, before)
    out.append(Window(name, wall, sum(isinstance(m, Pose2D) for m in sent),
                      sum(isinstance(m, LaserScan) for m in sent), feed.commands - commands,
                      feed.plans - plans, total))


def measure(seconds: float, pose_hz: float, out_dir: Path,
            sequence: ScanSequence) -> tuple[list[Window], RobotStream, tuple[int, int]]:
    """Run the agent under callgrind and count the three windows (idle, poses, poses+scans),
    with the busiest robot of ``sequence``; also (answers as recorded, answers compared)."""
    stream = pi_stream(sequence)
    valgrind = ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out_dir}/cg.%p"]
    windows: dict[str, list[Window]] = {"idle": [], "poses": [], "poses+scans": []}
    with agent_session(stream, out_dir, valgrind) as (pid, feed):
        warm = replay_to_agent(feed, stream.events[:stream.window_start])
        with _counted("idle", pid, out_dir, feed, [], windows["idle"]):
            time.sleep(seconds / 2)
        recorded = stream.events[stream.window_start:]
        with _counted("poses+scans", pid, out_dir, feed, [e.msg for e in recorded],
                      windows["poses+scans"]):
            timed = replay_to_agent(feed, recorded, pose_hz)
        last = next(e.msg for e in reversed(recorded) if isinstance(e.msg, Pose2D))
        sent: list[Pose2D | LaserScan] = []
        with _counted("poses", pid, out_dir, feed, sent, windows["poses"]):
            start = time.monotonic()
            while time.monotonic() - start < seconds:
                pose = Pose2D(stamp=round(last.stamp + (len(sent) + 1) * _STAMP_STEP_S, 6),
                              x=last.x, y=last.y, yaw=last.yaw)
                feed.send(pose, timeout_s=10.0)
                sent.append(pose)
                time.sleep(max(0.0, start + len(sent) / pose_hz - time.monotonic()))
    answers = (warm[0] + timed[0], warm[1] + timed[1])
    return [windows["idle"][0], windows["poses"][0], windows["poses+scans"][0]], stream, answers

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
                        help="length of the poses window (idle: half); the poses+scans "
                             "window is the crowded sequence's, however long it takes")
    parser.add_argument("--pose-hz", type=float, default=10.0,
                        help="most poses per wall second under callgrind (each message also "
                             "waits for its answer); stamps are the recorded ones")
    parser.add_argument("--json", action="store_true", help="print JSON instead of a table")


def run(args: argparse.Namespace) -> int:
    missing = [tool for tool in ("valgrind", "callgrind_control") if shutil.which(tool) is None]
    if missing:
        raise UsageError(f"insetnav bench pi needs {' and '.join(missing)} (Debian/Ubuntu: "
                         "apt install valgrind)", bare=True)
    if not (args.seconds > 0 and 0 < args.pose_hz <= 20):
        raise UsageError("--seconds must be > 0 and --pose-hz in (0, 20]", bare=True)
    built = time.perf_counter()
    sequence = build_sequence(CROWDED)
    build_s = time.perf_counter() - built
    with tempfile.TemporaryDirectory(prefix="insetnav-bench-pi-") as tmp:
        windows, stream, (matched, compared) = measure(args.seconds, args.pose_hz, Path(tmp),
                                                        sequence)
    for w in windows:
        if w.commands < w.poses or w.plans < w.scans:
            print(f"window {w.name}: the agent answered {w.commands}/{w.poses} poses and "
                  f"{w.plans}/{w.scans} scans within {_ANSWER_TIMEOUT_S:g} s each",
                  file=sys.stderr)
            return 1
    if matched < compared:
        # the figures would not be the run's per-scan work: say so rather than print them
        print(f"the agent answered {compared - matched} of the {compared} recorded messages "
              "differently from the run", file=sys.stderr)
        return 1
    summary = summarise(windows)
    spec = sequence.spec
    machine = machine_info()
    report = {"machine": machine, "assumptions": PI_ASSUMPTIONS,
              "sequence": {"scenario": spec.scenario, "seed": spec.seed,
                           "robot": stream.robot_id, "window_s": list(spec.window_s),
                           "messages": len(stream.events),
                           "window_scans": len(stream.window_scans()),
                           "sequence_sha256": sequence.sha256(), "build_s": build_s},
              "answers_as_recorded": matched, "answers_compared": compared,
              "windows": [asdict(w) for w in windows], **summary}
    if args.json:
        print(json.dumps(report, indent=2))
        return 0
    print(f"machine: {machine['cpu']}, load {machine['loadavg']}, valgrind callgrind, "
          "user-space instructions of every thread of one agent process")
    print(f"fed: {stream.robot_id} of {spec.scenario} seed {spec.seed} (crowded scans "
          f"stamped [{spec.window_s[0]:g}, {spec.window_s[1]:g}) s, after its "
          f"{stream.window_start} messages from t = 0); {matched}/{compared} answers as "
          "the run's")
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
