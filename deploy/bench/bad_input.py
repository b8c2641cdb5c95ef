"""Bad input on every key a running session's robot side reads, tried per key and counted.

Part of ``insetnav bench faults`` (``--bad-input``): one real-time ``insetnav up`` of a small
scenario on loopback; a client puts, on each key in turn, every kind of bad payload
(:data:`KINDS`) ``repeats`` times between the session's own valid traffic, then reads the
receiving process's status (AgentStatus for the agent, ProcessStatus for sim_world and
mocap_bridge) and reports what it counted, by reason. A bad message overwritten on the wire
by a newer one before the process read it is never decoded (inputs are newest-only by
design), so counted <= sent; every counted one was dropped without effect. The scenario runs
as a patrol with a long ``duration_s`` so that the session is still live when the last key is
tried (robots that arrived would end it early); it is stopped with SIGINT at the end, must have
had no collision, and every process must have been alive throughout.
"""

from __future__ import annotations

import json
import math
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import msgpack
import numpy as np
import zenoh

from deploy.bench.common import wait_port
from deploy.run.launcher import scenario_path, write_scenario
from deploy.run.processes import insetnav_argv
from schemas.bus import Bus, Inbox
from schemas.codec import MAX_PAYLOAD, encode
from schemas.connect import ConnectOptions, free_port, zenoh_config
from schemas.keys import KeySpace
from schemas.messages import (
    AgentStatus,
    EStop,
    Goal,
    LaserScan,
    Message,
    MocapBody,
    MocapFrame,
    Pose2D,
    ProcessStatus,
    Twist2D,
)
from schemas.scenario import load_scenario, scenario_from_mapping

__all__ = ["KINDS", "bad_payloads", "run_bad_input"]

KINDS = ("random_bytes", "truncated", "oversized", "wrong_shape", "wrong_type", "wrong_version",
         "nan", "absurd", "future_stamp", "past_stamp", "length_mismatch")
_NS = "badinput"
#: s the session may run: far more than sending and settling every key takes under load
_SESSION_S = 600.0
#: s between two bad messages on an agent's key: its loop wakes on each, but a plan or a
#: loaded core can hold it for a while, and a message overwritten before it is read is lost
_AGENT_SPACING_S = 0.03


def _pack(obj: object) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def _wire(msg: Message) -> dict:
    return msgpack.unpackb(encode(msg), raw=False)


def bad_payloads(valid: Message, other: Message, rng: np.random.Generator
                 ) -> dict[str, bytes]:
    """One payload per kind that applies to ``valid``'s type (``other``: a different type)."""
    wire = _wire(valid)
    numbers = [k for k, v in wire.items() if isinstance(v, float) and k != "stamp"]
    out = {
        "random_bytes": rng.bytes(int(rng.integers(1, 200))),
        "truncated": encode(valid)[: max(1, len(encode(valid)) // 2)],
        "oversized": _pack({**wire, "pad": b"\0" * (MAX_PAYLOAD + 16)}),
        "wrong_shape": _pack([wire["t"], 1, 2.0, "x"]),
        "wrong_type": encode(other),
        "wrong_version": _pack({**wire, "v": 0}),
        "future_stamp": _pack({**wire, "stamp": 1e12}),
        "past_stamp": _pack({**wire, "stamp": -1.0}),
    }
    if numbers:
        out["nan"] = _pack({**wire, numbers[0]: math.nan})
        out["absurd"] = _pack({**wire, numbers[0]: 1e300})
    if isinstance(valid, LaserScan):
        out["length_mismatch"] = _pack({**wire, "angle_max": wire["angle_max"] / 2})
    return out


def _valid_inputs() -> list[tuple[str, str, Callable[[KeySpace], str], Message, Message]]:
    """(process, input name, key, a valid message, a message of another type)."""
    n = 360
    inc = 2 * math.pi / n
    scan = LaserScan(stamp=1.0, angle_min=-math.pi, angle_max=-math.pi + inc * (n - 1),
                     angle_increment=inc, time_increment=0.0, scan_time=0.2, range_min=0.16,
                     range_max=8.0, ranges=np.full(n, 3.0, dtype=np.float32))
    pose = Pose2D(stamp=1.0, x=0.0, y=0.0, yaw=0.0)
    frame = MocapFrame(stamp=1.0, frame_number=1,
                       bodies=[MocapBody(name="r1", x=0.0, y=0.0, yaw=0.0)])
    return [
        ("agent", "scan", lambda k: k.robot_scan("r1"), scan, pose),
        ("agent", "pose", lambda k: k.robot_pose("r1"), pose, scan),
        ("agent", "goal", lambda k: k.robot_goal("r1"), Goal(stamp=1.0, x=0.0, y=0.0), pose),
        ("agent", "estop", lambda k: k.robot_estop("r1"),
         EStop(stamp=1.0, engaged=False), pose),
        ("sim", "cmd_vel", lambda k: k.robot_cmd_vel("r1"),
         Twist2D(stamp=1.0, v=0.0, omega=0.0), pose),
        ("mocap", "frame", lambda k: k.mocap_frame(), frame, pose),
    ]


class _Statuses:
    """The newest rejected-counts of r1's agent, sim_world and mocap_bridge (over the bus)."""

    def __init__(self, bus: Bus) -> None:
        keys = bus.keys
        self.rejected: dict[str, Counter[str]] = {p: Counter() for p in ("agent", "sim", "mocap")}
        self.seen: Counter[str] = Counter()
        self._inbox = Inbox()
        bus.subscribe(self._inbox, keys.robot_status("r1"), AgentStatus, "agent")
        bus.subscribe(self._inbox, keys.sim_status(), ProcessStatus, "sim")
        bus.subscribe(self._inbox, keys.mocap_status(), ProcessStatus, "mocap")

    def poll(self, timeout_s: float) -> None:
        self._inbox.wait(timeout_s)
        for item in self._inbox.drain():
            if isinstance(item.msg, (AgentStatus, ProcessStatus)):
                self.rejected[item.name] = Counter(item.msg.rejected)
                self.seen[item.name] += 1

    def settle(self, quiet_s: float, max_s: float = 60.0) -> dict[str, Counter[str]]:
        """The counts once no process's changed for ``quiet_s`` (statuses come at 1 Hz; a
        loaded machine works through a backlog late), or after ``max_s``."""
        deadline = time.monotonic() + max_s
        snapshot = {p: Counter(c) for p, c in self.rejected.items()}
        quiet_until = time.monotonic() + quiet_s
        while (now := time.monotonic()) < min(deadline, quiet_until):
            self.poll(min(deadline, quiet_until) - now)
            current = {p: Counter(c) for p, c in self.rejected.items()}
            if current != snapshot:
                snapshot, quiet_until = current, time.monotonic() + quiet_s
        return snapshot


def run_bad_input(scenario: str, repeats: int, seed: int = 0) -> dict:
    """Run the session, send the payloads, return rows and the run's outcome."""
    rng = np.random.default_rng(seed)
    port = free_port()
    out = Path(tempfile.mkdtemp(prefix="insetnav-badinput-"))
    base = load_scenario(scenario_path(scenario))
    data = base.model_dump(mode="json", exclude_none=True)
    data.pop("generate", None)  # robots are already expanded
    data.update(duration_s=max(base.duration_s, _SESSION_S))
    data["sim"] = {**data.get("sim", {}), "patrol": True}
    # validated again: a patrol needs every start and goal apart
    live = scenario_from_mapping(data, source=f"bad-input session of {base.name}")
    scenario_file = write_scenario(live, out / "scenario.toml")
    launcher = subprocess.Popen(
        insetnav_argv("up", str(scenario_file), "--headless", "--no-record", "--port", str(port),
                      "--namespace", _NS, "--out", str(out / "run")),
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    rows: list[dict] = []
    try:
        if not wait_port(port, 60.0):
            raise RuntimeError("the session did not come up")
        keys = KeySpace(_NS)
        config = zenoh_config(ConnectOptions(connect=(f"tcp/127.0.0.1:{port}",),
                                             namespace=_NS))
        with zenoh.open(config) as session:
            statuses = _Statuses(Bus(session, keys))
            deadline = time.monotonic() + 60.0
            while min(statuses.seen[p] for p in ("agent", "sim", "mocap")) == 0:
                if time.monotonic() > deadline:
                    raise RuntimeError(f"no status from every process: {dict(statuses.seen)}")
                statuses.poll(0.2)
            before = statuses.settle(1.2)
            for process, name, key_of, valid, other in _valid_inputs():
                payloads = bad_payloads(valid, other, rng)
                key = key_of(keys)
                # an agent's inboxes are newest-only: a message overwritten before the agent
                # reads it is never counted, so the agent's keys get the time to read each
                spacing_s = _AGENT_SPACING_S if process == "agent" else 0.004
                for _ in range(repeats):
                    for data in payloads.values():
                        session.put(key, data)
                        time.sleep(spacing_s)
                after = statuses.settle(2.5)
                counted = {reason.split("/", 1)[1]: n - before[process][reason]
                           for reason, n in after[process].items()
                           if reason.startswith(f"{name}/") and n > before[process][reason]}
                rows.append({"process": process, "input": name, "key": key,
                             "kinds": sorted(payloads), "sent": repeats * len(payloads),
                             "counted": sum(counted.values()), "reasons": counted})
                before = after
        alive = launcher.poll() is None
        launcher.send_signal(signal.SIGINT)
        code = launcher.wait(timeout=60)
    finally:
        if launcher.poll() is None:
            launcher.kill()
            launcher.wait()
    metrics_file = out / "run" / "metrics.json"
    metrics = json.loads(metrics_file.read_text()) if metrics_file.exists() else {}
    return {"rows": rows, "alive_throughout": alive, "launcher_exit": code,
            "collisions": metrics.get("n_collisions"), "run_folder": str(out / "run")}


def render_bad_input(report: dict, command: str) -> str:
    lines = [f"## Bad input on every key: `{command}`", "",
             "| process | input | kinds | sent | counted (rejected) | reasons |",
             "|---|---|---|---|---|---|"]
    for r in report["rows"]:
        reasons = ", ".join(f"{k} {v}" for k, v in sorted(r["reasons"].items())) or "-"
        lines.append(f"| {r['process']} | {r['input']} | {len(r['kinds'])} | {r['sent']} "
                     f"| {r['counted']} | {reasons} |")
    lines += ["", f"Every process alive throughout: {report['alive_throughout']}; collisions "
              f"in the run: {report['collisions']}.", ""]
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover - manual use
    print(render_bad_input(run_bad_input(sys.argv[1] if len(sys.argv) > 1 else "paper4", 5),
                           "python -m deploy.bench.bad_input"))
