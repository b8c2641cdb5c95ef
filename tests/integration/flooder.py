"""An attacker for the security tests: floods keys as fast as one Python process can.

``python -m tests.integration.flooder --seconds S --target CONFIG KEY KIND ...`` opens one
zenoh session per distinct CONFIG (a lab client config: the attacker's credentials), prints
``ready`` once every session is up, then puts round-robin on every target for S seconds
and prints one JSON line: puts issued per target and the rate achieved.

KINDs: ``garbage`` (random bytes), ``stale-scan`` / ``stale-pose`` (valid messages stamped
:data:`STALE_STAMP`, long before the run's current time: a free-space scan, a pose 1 m
off), and ``mixed-scan`` / ``mixed-pose`` (the two alternating).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np
import zenoh

from schemas.codec import encode
from schemas.messages import LaserScan, Pose2D

__all__ = ["STALE_STAMP", "flood_report", "main", "payloads", "start_flood"]

REPO = Path(__file__).resolve().parents[2]

#: s: the stamp of every stale message (a run's first second; floods come later)
#: between two sim stamps (k * 10 ms): no real pose or scan of the run carries it
STALE_STAMP = 0.505
KINDS = ("garbage", "stale-scan", "stale-pose", "mixed-scan", "mixed-pose")


def _stale_scan() -> bytes:
    n = 360
    inc = 2 * np.pi / n
    return encode(LaserScan(stamp=STALE_STAMP, angle_min=-np.pi, angle_max=-np.pi + inc * (n - 1),
                            angle_increment=inc, time_increment=0.0, scan_time=0.2,
                            range_min=0.16, range_max=8.0,
                            ranges=np.full(n, np.inf, dtype=np.float32)))


def _stale_pose() -> bytes:
    return encode(Pose2D(stamp=STALE_STAMP, x=1.0, y=1.0, yaw=0.0))


def payloads(kind: str, rng: np.random.Generator) -> Callable[[int], bytes]:
    """The i-th payload of a kind (garbage is drawn once: 64 random buffers)."""
    garbage = [rng.bytes(int(rng.integers(1, 200))) for _ in range(64)]
    valid = {"scan": _stale_scan(), "pose": _stale_pose()}
    if kind == "garbage":
        return lambda i: garbage[i % 64]
    family = kind.split("-", 1)[1]
    if kind.startswith("stale-"):
        return lambda i: valid[family]
    return lambda i: valid[family] if i % 2 else garbage[i % 64]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seconds", type=float, required=True)
    parser.add_argument("--target", nargs=3, action="append", required=True,
                        metavar=("CONFIG", "KEY", "KIND"))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    rng = np.random.default_rng(args.seed)
    sessions: dict[str, zenoh.Session] = {}
    pubs = []
    for config, key, kind in args.target:
        if kind not in KINDS:
            parser.error(f"unknown kind {kind!r}; one of {KINDS}")
        if config not in sessions:
            cfg = zenoh.Config.from_file(config)
            cfg.insert_json5("connect/timeout_ms", "10000")
            sessions[config] = zenoh.open(cfg)
        pubs.append((key, sessions[config].declare_publisher(key), payloads(kind, rng)))
    time.sleep(0.5)  # the router has our publishers (and we know its subscribers)
    print("ready", flush=True)
    counts = [0] * len(pubs)
    started = time.monotonic()
    end = started + args.seconds
    i = 0
    while True:
        for n, (_, pub, make) in enumerate(pubs):
            pub.put(make(i))
            counts[n] += 1
        i += 1
        if i % 64 == 0 and time.monotonic() >= end:
            break
    elapsed = time.monotonic() - started
    for _, pub, _ in pubs:
        pub.undeclare()
    for session in sessions.values():
        session.close()
    print(json.dumps({"seconds": elapsed, "puts": {key: c for (key, _, _), c in
                                                   zip(pubs, counts, strict=True)},
                      "rate_hz": sum(counts) / elapsed}), flush=True)
    return 0


def start_flood(clients: Mapping[str, Path], seconds: float,
                *targets: tuple[str, str, str]) -> subprocess.Popen:
    """Start a flooder process, (user, key, kind) per target with the client config of
    each user in ``clients``; return once it is connected and flooding."""
    args = [sys.executable, "-m", "tests.integration.flooder", "--seconds", str(seconds)]
    for user, key, kind in targets:
        args += ["--target", str(clients[user]), key, kind]
    proc = subprocess.Popen(args, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    line = proc.stdout.readline() if proc.stdout else ""
    if line.strip() != "ready":
        raise RuntimeError(line + (proc.stdout.read() if proc.stdout else ""))
    return proc


def flood_report(proc: subprocess.Popen) -> dict:
    """The flooder's closing line: puts per key, seconds, rate (raises if it failed)."""
    out = proc.communicate(timeout=60)[0]
    if proc.returncode != 0:
        raise RuntimeError(f"flooder exited with {proc.returncode}: {out}")
    return json.loads(out.strip().splitlines()[-1])


if __name__ == "__main__":
    sys.exit(main())
