"""Zenoh connection flags shared by every subcommand, in one place.

Defaults are loopback-only: a client of the router at ``tcp/127.0.0.1:7447``
with multicast scouting off. ``--zenoh-config FILE`` (or ``ZENOH_CONFIG``)
replaces the defaults wholesale, for lab deployments with TLS and ACLs.

A client waits for its router for as long as it takes (``--connect-timeout`` bounds
that): a robot's process may boot before the mocap PC, and zenoh 1.x's default for a
client is to fail at once. Once connected, zenoh reconnects a client whose router went
away by itself; the retry period set here (0.2 s growing to 1 s) keeps a restarted
router's outage short for everyone instead of up to 4 s after it is back.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import socket
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Final

from .errors import SchemaError

__all__ = [
    "DEFAULT_ENDPOINT",
    "DEFAULT_NAMESPACE",
    "RETRY",
    "SHARED_MEMORY_OFF",
    "ConnectOptions",
    "add_connect_args",
    "free_port",
    "options_from_args",
    "zenoh_config",
]

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
DEFAULT_NAMESPACE = "insetnav"

#: zenoh's ``connect/retry``: how often a client tries its router again, at start and after
#: losing it (ms; the period grows by the factor up to the maximum)
RETRY: Final[Mapping[str, float]] = MappingProxyType(
    {"period_init_ms": 200, "period_max_ms": 1000, "period_increase_factor": 2.0})


@dataclass(frozen=True)
class ConnectOptions:
    """How a process joins a session: endpoint(s), mode, namespace, or a config file."""

    connect: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    listen: tuple[str, ...] = ()
    mode: str = "client"
    namespace: str = DEFAULT_NAMESPACE
    config_file: str | None = None
    #: how long to wait for the first connection (s); None waits for ever
    connect_timeout_s: float | None = None

    def __post_init__(self) -> None:
        t = self.connect_timeout_s
        if t is not None and not (math.isfinite(t) and t > 0):
            raise SchemaError(f"connect timeout must be a positive number of seconds, got {t}")

    def to_args(self) -> list[str]:
        """Command-line flags that reproduce these options in a child process."""
        out = ["--namespace", self.namespace, "--mode", self.mode]
        if self.config_file:
            out += ["--zenoh-config", self.config_file]
        if self.connect_timeout_s is not None:
            out += ["--connect-timeout", repr(self.connect_timeout_s)]
        for endpoint in self.connect:
            out += ["--connect", endpoint]
        for endpoint in self.listen:
            out += ["--listen", endpoint]
        return out


def add_connect_args(parser: argparse.ArgumentParser) -> None:
    """Add ``--connect/--listen/--mode/--zenoh-config/--namespace`` to a parser."""
    group = parser.add_argument_group("zenoh")
    group.add_argument(
        "--connect", "-e", action="append", metavar="ENDPOINT",
        help=f"endpoint to connect to (repeatable; default {DEFAULT_ENDPOINT})",
    )
    group.add_argument("--listen", "-l", action="append", metavar="ENDPOINT", default=[],
                       help="endpoint to listen on (repeatable)")
    group.add_argument("--mode", choices=["client", "peer", "router"], default="client",
                       help="zenoh session mode (default client)")
    group.add_argument("--zenoh-config", metavar="FILE", default=os.environ.get("ZENOH_CONFIG"),
                       help="zenoh JSON5 config file (default $ZENOH_CONFIG); replaces defaults")
    group.add_argument("--namespace", "-n", default=DEFAULT_NAMESPACE,
                       help=f"key-space prefix NS (default {DEFAULT_NAMESPACE})")
    group.add_argument("--connect-timeout", type=_seconds, default=None, metavar="S",
                       help="give up when no router answers within S seconds "
                            "(default: keep trying)")


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a positive number of seconds, got {text!r}")
    return value


def options_from_args(args: argparse.Namespace) -> ConnectOptions:
    connect = tuple(args.connect) if args.connect else (
        () if args.zenoh_config else (DEFAULT_ENDPOINT,))
    return ConnectOptions(
        connect=connect,
        listen=tuple(args.listen or ()),
        mode=args.mode,
        namespace=args.namespace,
        config_file=args.zenoh_config,
        connect_timeout_s=getattr(args, "connect_timeout", None),
    )


def _timeout_ms(options: ConnectOptions) -> str:
    t = options.connect_timeout_s
    return "-1" if t is None else str(max(1, round(t * 1e3)))


#: zenoh 1.x's shared-memory transport, on by default, gives every session a 16 MB pool for its
#: puts over 3 KB to processes on the same host, and a receiver maps, resident in full, the
#: pool of every local sender: with 64 agents (a 360-beam PlanInfo is 3.1 KB) sim_world and
#: the router each held ~1 GB of pools. Our messages are a few KB and cheap to copy, and
#: between a Pi and the router shared memory never applies; insetnav turns it off everywhere.
SHARED_MEMORY_OFF: Final = ("transport/shared_memory/enabled", "false")


def zenoh_config(options: ConnectOptions):  # -> zenoh.Config
    """Build a zenoh.Config; multicast scouting is always off unless a file says otherwise.

    A config file keeps its own connect timeout and retry (``insetnav lab-config`` writes
    both) unless ``--connect-timeout`` is given.
    """
    import zenoh

    if options.config_file:
        config = zenoh.Config.from_file(options.config_file)
        if options.connect:
            config.insert_json5("connect/endpoints", json.dumps(list(options.connect)))
        if options.listen:
            config.insert_json5("listen/endpoints", json.dumps(list(options.listen)))
        if options.connect_timeout_s is not None:
            config.insert_json5("connect/timeout_ms", _timeout_ms(options))
        config.insert_json5(*SHARED_MEMORY_OFF)
        return config
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(options.mode))
    config.insert_json5("connect/endpoints", json.dumps(list(options.connect)))
    config.insert_json5("connect/timeout_ms", _timeout_ms(options))
    config.insert_json5("connect/retry", json.dumps(dict(RETRY)))
    config.insert_json5("listen/endpoints", json.dumps(list(options.listen)))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    # the advanced publisher (latched goals and e-stops) needs timestamps on every node
    config.insert_json5("timestamping/enabled", "true")
    config.insert_json5(*SHARED_MEMORY_OFF)
    return config


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now (for a local run's router, a test, a bench)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])
