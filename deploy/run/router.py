"""The zenoh router: embedded in ``insetnav up`` for local runs, ``insetnav router`` for the lab."""

from __future__ import annotations

import argparse
import json
import re
import threading
from pathlib import Path

import zenoh

from schemas.connect import SHARED_MEMORY_OFF
from schemas.errors import UsageError
from schemas.lifecycle import stop_on_signals

__all__ = ["register", "router_config", "run"]


def router_config(listen: str, *, adminspace: bool = True) -> zenoh.Config:
    """A loopback router config: multicast scouting off, admin space readable (for tests/status)."""
    config = zenoh.Config()
    config.insert_json5("mode", '"router"')
    config.insert_json5("listen/endpoints", json.dumps([listen]))
    config.insert_json5("connect/endpoints", "[]")
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    config.insert_json5("timestamping/enabled", "true")
    config.insert_json5(*SHARED_MEMORY_OFF)
    if adminspace:
        config.insert_json5("adminspace/enabled", "true")
    return config


def _message(err: zenoh.ZError) -> str:
    """A zenoh error on one line, without its Rust source locations."""
    return " ".join(re.sub(r" at /\S+\.rs:\d+\.?", "", str(err)).split())


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("router", help="run a zenoh router (lab: with a config file)")
    parser.add_argument("--listen", default="tcp/127.0.0.1:7447",
                        help="endpoint to listen on (default tcp/127.0.0.1:7447)")
    parser.add_argument("--config", metavar="FILE",
                        help="router JSON5 config (TLS, users, ACL); replaces the defaults")
    parser.set_defaults(func=run)


def _endpoint_problem(endpoint: str) -> str | None:
    """Why ``--listen`` cannot be listened on (None: it looks like ``proto/host:port``)."""
    proto, _, address = endpoint.partition("/")
    host, _, port = address.rpartition(":")
    if not proto or not host or not port.isdigit() or not 0 < int(port) < 65536:
        return "expected PROTOCOL/HOST:PORT with a port of 1-65535, e.g. tcp/127.0.0.1:7447"
    return None


def run(args: argparse.Namespace) -> int:
    if args.config:
        if not Path(args.config).is_file():
            raise UsageError(f"--config {args.config}: no such file")
        where = f"--config {args.config}"
    else:
        problem = _endpoint_problem(args.listen)
        if problem is not None:
            raise UsageError(f"--listen {args.listen}: {problem}")
        where = f"--listen {args.listen}"
    try:
        config = (zenoh.Config.from_file(args.config) if args.config
                  else router_config(args.listen))
    except zenoh.ZError as err:
        raise UsageError(f"{where}: {_message(err)}") from None
    stop = threading.Event()
    stop_on_signals(stop)
    with zenoh.open(config) as session:
        where = args.config or args.listen
        print(f"router {session.zid()} up ({where})", flush=True)
        stop.wait()
    return 0
