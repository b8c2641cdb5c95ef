"""Real scans of a crowded run, recorded once and replayed through a fresh agent.

:data:`CROWDED` is the sequence the benchmarks time the agent's whole per-scan work on:
the ready scenario ``swap16`` (16 robots on a 2.5 m circle swap to the antipodal point, a
360-beam LiDAR at 5 Hz, no sensor noise), seed 1 (it draws each robot's LiDAR phase, when
in the 0.2 s period its scans are taken), run in-process with
:func:`deploy.run.offline.run_offline` (the lockstep protocol, the same
:class:`agent.runtime.AgentRuntime` as an agent process) and stopped at 10 s of sim time.
For the robots r1-r4 (neighbours on the circle) it keeps every pose and every LaserScan
their runtimes were handed from t = 0, in delivery order (poses at 20 Hz, scans at 5 Hz),
with the commands and plans they answered. The timed window is the scans stamped in
[7, 10) s, the crowd at the centre (rotating LiDAR, 2026-12-20): the four are 0.96-1.7 m
from it, every scan has its nearest return 0.41-0.58 m away and 25-63 beams under 0.8 m,
and perception marks 37-98 beams of each as moving; r1 ends in the stall fallback, the
others make progress. 15 scans per robot, 60 in all, about 250 messages per robot
(~0.4 MB on the wire). Building it runs all 16 robots for 10 s of sim time: about 2 s of
CPU on the 2-core development machine.

Replaying a robot's stream from its first message through a fresh AgentRuntime with the
same parameters and goal reproduces the run's answers exactly (:func:`replay`), since an
agent's dynamics follow the message stamps only; its clock measures compute time alone.
:func:`time_per_scan` times ``AgentRuntime.on_scan`` on every scan of the window, the call
an agent process makes when a scan arrives (scan checks, perception update, planning, the
PlanInfo). In lockstep order a scan follows the pose at its stamp, so that call plans.

Pure: no global state; the run's seed is part of :class:`SequenceSpec`, and the only cache
is the one a caller keeps (the sequence is an immutable value).
"""

from __future__ import annotations

import copy
import hashlib
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import TypeVar

import numpy as np

from agent.params import params_from_mapping
from agent.runtime import AgentRuntime
from deploy.run.launcher import agent_params, scenario_path
from deploy.run.offline import run_offline
from schemas.codec import decode, encode
from schemas.messages import LaserScan, Message, PlanInfo, Pose2D, Twist2D
from schemas.scenario import load_scenario

__all__ = ["CROWDED", "PEOPLE", "Answer", "Recorded", "RobotStream", "ScanSequence", "SequenceSpec",
           "build_sequence", "close_answer", "replay", "same_answer", "time_per_scan"]

M = TypeVar("M", bound=Message)

#: what a runtime answered one message with: (command for a pose, plan it completed)
Answer = tuple[Twist2D | None, PlanInfo | None]


@dataclass(frozen=True)
class SequenceSpec:
    """Which run to record: a ready scenario, its seed, the robots kept, the timed window."""

    scenario: str
    seed: int
    robots: tuple[str, ...]
    #: s: [start, end) of the scan stamps timed; the run stops at ``end``
    window_s: tuple[float, float]


CROWDED = SequenceSpec(scenario="swap16", seed=1, robots=("r1", "r2", "r3", "r4"),
                       window_s=(7.0, 10.0))

#: the same work among people: ``hall_straight`` seed 0 (eight walkers crossing six robots'
#: paths), four of the robots, scans stamped in [10, 20) s, while every robot crosses the
#: walkers' lines (the look-ahead and the people rule at work); 200 scans
PEOPLE = SequenceSpec(scenario="hall_straight", seed=0, robots=("r1", "r2", "r4", "r5"),
                      window_s=(10.0, 20.0))


@dataclass(frozen=True)
class Recorded:
    """One message a runtime was handed, as decoded from the wire, and what it answered."""

    msg: Pose2D | LaserScan
    cmd: Twist2D | None
    plan: PlanInfo | None


@dataclass(frozen=True)
class RobotStream:
    """Everything one robot's runtime got, from its first message, and how it was set up."""

    robot_id: str
    #: the agent parameters the run gave it (what ``params/ID.toml`` of a run holds)
    params: Mapping[str, object]
    goal: tuple[float, float]
    events: tuple[Recorded, ...]
    #: index of the first event of the timed window (events before it only build state)
    window_start: int

    def fresh_runtime(self, clock: Callable[[], float] = time.perf_counter,
                      policy: str | None = None) -> AgentRuntime:
        """A runtime as the run set it up; ``policy`` replaces the run's policy."""
        params = dict(self.params) if policy is None else {**self.params, "policy": policy}
        return AgentRuntime(self.robot_id, params_from_mapping(params), clock, goal=self.goal)

    def window_scans(self) -> list[Recorded]:
        return [e for e in self.events[self.window_start:] if isinstance(e.msg, LaserScan)]


@dataclass(frozen=True)
class ScanSequence:
    spec: SequenceSpec
    streams: tuple[RobotStream, ...]

    def to_bytes(self) -> bytes:
        """Every recorded input, robot by robot, as the wire carries it (msgpack)."""
        return b"".join(b"%s\0%d\0" % (s.robot_id.encode(), s.window_start)
                        + b"".join(encode(e.msg) for e in s.events) for s in self.streams)

    def sha256(self) -> str:
        return hashlib.sha256(self.to_bytes()).hexdigest()

    def window_scans(self) -> int:
        return sum(len(s.window_scans()) for s in self.streams)


def _wire(msg: M | None) -> M | None:
    """The message as a receiver decodes it (a copy: the sim may reuse its scan buffers)."""
    return None if msg is None else decode(encode(msg), type(msg))


def build_sequence(spec: SequenceSpec) -> ScanSequence:
    """Run ``spec``'s scenario to the end of its window and keep its robots' inputs.

    :class:`ValueError` for a robot the scenario does not have or an empty window."""
    start_s, end_s = spec.window_s
    if not 0.0 <= start_s < end_s:
        raise ValueError(f"window {spec.window_s}: expected 0 <= start < end (s)")
    base = load_scenario(scenario_path(spec.scenario))
    robots = {r.id: r for r in base.robots}
    unknown = [rid for rid in spec.robots if rid not in robots]
    if unknown:
        raise ValueError(f"{spec.scenario} has no robot {', '.join(unknown)}")
    # duration_s only bounds the loop: the run up to end_s is the same as a full run's
    scenario = base.model_copy(update={"seed": spec.seed, "duration_s": end_s})
    events: dict[str, list[Recorded]] = {rid: [] for rid in spec.robots}

    def observe(robot_id: str, msg: Pose2D | LaserScan, cmd: Twist2D | None,
                plan: PlanInfo | None) -> None:
        kept = events.get(robot_id)
        if kept is not None:
            wired = _wire(msg)
            if wired is not None:
                kept.append(Recorded(wired, _wire(cmd), _wire(plan)))

    run_offline(scenario, observer=observe)
    streams = []
    for rid in spec.robots:
        kept = events[rid]
        first = next((i for i, e in enumerate(kept) if e.msg.stamp >= start_s), len(kept))
        goal = robots[rid].goal
        streams.append(RobotStream(rid, MappingProxyType(agent_params(scenario, robots[rid])),
                                   (float(goal[0]), float(goal[1])), tuple(kept), first))
    return ScanSequence(spec, tuple(streams))


def _feed(runtime: AgentRuntime, msg: Pose2D | LaserScan) -> Answer:
    if isinstance(msg, LaserScan):
        return None, runtime.on_scan(msg)
    return runtime.on_pose(msg)


def replay(stream: RobotStream) -> list[Answer]:
    """The answers of a fresh runtime fed ``stream`` in its order (one per event)."""
    runtime = stream.fresh_runtime()
    return [_feed(runtime, e.msg) for e in stream.events]


def _canonical(msg: Twist2D | PlanInfo | None) -> bytes:
    if msg is None:
        return b""
    if isinstance(msg, PlanInfo):  # compute_ms is wall time, the one field a replay changes
        msg = msg.model_copy(update={"compute_ms": 0.0})
    return encode(msg)


def same_answer(recorded: Recorded, answer: Answer) -> bool:
    """True when ``answer`` is, on the wire, what the run answered (compute time aside)."""
    cmd, plan = answer
    return (_canonical(recorded.cmd) == _canonical(cmd)
            and _canonical(recorded.plan) == _canonical(plan))


#: relative and absolute tolerance of :func:`close_answer` (doubles differ in the last bits)
_CLOSE_REL, _CLOSE_ABS = 1e-9, 1e-12


def _close(a: object, b: object) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return math.isclose(a, b, rel_tol=_CLOSE_REL, abs_tol=_CLOSE_ABS)
    if isinstance(a, np.ndarray) and isinstance(b, np.ndarray):
        return a.shape == b.shape and bool(np.allclose(a, b, rtol=_CLOSE_REL, atol=_CLOSE_ABS))
    return a == b


def close_answer(recorded: Recorded, answer: Answer) -> bool:
    """True when ``answer`` is the run's answer field by field, every float within a relative
    1e-9 (compute time aside): the same work done with other rounding. Under valgrind numpy
    takes other SIMD kernels than natively, and the last bits of a double differ (seen:
    v = 0.21718891996324421 against 0.2171889199632442); a different decision still shows."""
    for rec, got in zip((recorded.cmd, recorded.plan), answer, strict=True):
        if (rec is None) != (got is None):
            return False
        if rec is None:
            continue
        if type(rec) is not type(got):
            return False
        skip = {"compute_ms"} if isinstance(rec, PlanInfo) else set()
        for name in type(rec).model_fields:
            if name not in skip and not _close(getattr(rec, name), getattr(got, name)):
                return False
    return True


def time_per_scan(sequence: ScanSequence, passes: int,
                  policy: str | None = None) -> np.ndarray:
    """Wall time (ms) of ``AgentRuntime.on_scan`` for each window scan, ``passes`` times.

    Per robot, a fresh runtime takes the messages before the window untimed (tracks,
    adopted waypoint, pose history: the state the run had); each pass then replays the
    window on a copy of that state, poses untimed. Every answer is checked against the run
    after its timing, so what is timed is the run's work: :class:`RuntimeError` if not.
    With ``policy`` (another than the run's) the same inputs go to a runtime of that
    policy and its own answers are not checked: the same scans, that policy's work."""
    if passes < 1:
        raise ValueError(f"passes must be >= 1, got {passes}")
    out: list[float] = []
    for stream in sequence.streams:
        primed = stream.fresh_runtime(policy=policy)
        for e in stream.events[:stream.window_start]:
            _feed(primed, e.msg)
        window = stream.events[stream.window_start:]
        for _ in range(passes):
            runtime = copy.deepcopy(primed)  # the state at the window's start, for this pass
            for e in window:
                if isinstance(e.msg, LaserScan):
                    t0 = time.perf_counter_ns()
                    answer: Answer = (None, runtime.on_scan(e.msg))
                    out.append((time.perf_counter_ns() - t0) / 1e6)
                else:
                    answer = runtime.on_pose(e.msg)
                if policy is None and not same_answer(e, answer):
                    raise RuntimeError(f"{stream.robot_id}: the replay diverged from the run "
                                       f"at stamp {e.msg.stamp:.3f} s")
    return np.asarray(out)
