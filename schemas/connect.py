"""Zenoh connection flags shared by every subcommand, in one place.

Defaults are loopback-only: a client of the router at ``tcp/127.0.0.1:7447``
with multicast scouting off. ``--zenoh-config FILE`` (or ``ZENOH_CONFIG``)
replaces the defaults wholesale, for lab deployments with TLS and ACLs.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import threading
from dataclasses import dataclass

__all__ = [
    "DEFAULT_ENDPOINT",
    "DEFAULT_NAMESPACE",
    "PARENT_PID_ENV",
    "ConnectOptions",
    "add_connect_args",
    "options_from_args",
    "stop_on_signals",
    "zenoh_config",
]

DEFAULT_ENDPOINT = "tcp/127.0.0.1:7447"
DEFAULT_NAMESPACE = "insetnav"


@dataclass(frozen=True)
class ConnectOptions:
    """How a process joins a session: endpoint(s), mode, namespace, or a config file."""

    connect: tuple[str, ...] = (DEFAULT_ENDPOINT,)
    listen: tuple[str, ...] = ()
    mode: str = "client"
    namespace: str = DEFAULT_NAMESPACE
    config_file: str | None = None

    def to_args(self) -> list[str]:
        """Command-line flags that reproduce these options in a child process."""
        out = ["--namespace", self.namespace, "--mode", self.mode]
        if self.config_file:
            out += ["--zenoh-config", self.config_file]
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


def options_from_args(args: argparse.Namespace) -> ConnectOptions:
    connect = tuple(args.connect) if args.connect else (
        () if args.zenoh_config else (DEFAULT_ENDPOINT,))
    return ConnectOptions(
        connect=connect,
        listen=tuple(args.listen or ()),
        mode=args.mode,
        namespace=args.namespace,
        config_file=args.zenoh_config,
    )


def zenoh_config(options: ConnectOptions):  # -> zenoh.Config
    """Build a zenoh.Config; multicast scouting is always off unless a file says otherwise."""
    import zenoh

    if options.config_file:
        config = zenoh.Config.from_file(options.config_file)
        if options.connect:
            config.insert_json5("connect/endpoints", json.dumps(list(options.connect)))
        if options.listen:
            config.insert_json5("listen/endpoints", json.dumps(list(options.listen)))
        return config
    config = zenoh.Config()
    config.insert_json5("mode", json.dumps(options.mode))
    config.insert_json5("connect/endpoints", json.dumps(list(options.connect)))
    config.insert_json5("listen/endpoints", json.dumps(list(options.listen)))
    config.insert_json5("scouting/multicast/enabled", "false")
    config.insert_json5("scouting/gossip/enabled", "false")
    # the advanced publisher (latched goals and e-stops) needs timestamps on every node
    config.insert_json5("timestamping/enabled", "true")
    return config


#: set by a launcher in its children's environment: they stop when that process is gone
PARENT_PID_ENV = "INSETNAV_PARENT_PID"


def stop_on_signals(stop: threading.Event) -> None:
    """SIGINT/SIGTERM set ``stop``, so a process leaves its loop and closes its session.

    A child of ``insetnav up`` also stops when its launcher is gone, even if the
    launcher was killed with SIGKILL: no orphans are left driving robots.
    """
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: stop.set())
    parent = os.environ.get(PARENT_PID_ENV)
    if parent and parent.isdigit():
        threading.Thread(target=_watch_parent, args=(int(parent), stop), daemon=True,
                         name="parent-watch").start()


def _watch_parent(parent_pid: int, stop: threading.Event) -> None:
    while not stop.wait(0.5):
        if os.getppid() != parent_pid:
            stop.set()
