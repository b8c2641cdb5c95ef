"""The single ``insetnav`` console script.

Subcommands live in their own modules and are imported only when used, so that
``insetnav agent`` on a Raspberry Pi does not pay for importing the launcher,
the recorder or matplotlib. Each module named in :data:`COMMANDS` exposes
``register(subparsers) -> None``, which adds its parser and sets ``func``, a
callable taking the parsed namespace and returning the exit code.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

__all__ = ["COMMANDS", "build_parser", "main"]

#: subcommand -> module that registers it
COMMANDS: dict[str, str] = {
    "up": "deploy.launcher",
    "agent": "agent.node",
    "sim": "sim_world.node",
    "mocap": "mocap_bridge.node",
    "router": "deploy.router",
    "goal": "deploy.operator",
    "stop": "deploy.operator",
    "status": "deploy.operator",
    "plan": "deploy.plan_cmd",
    "bench": "deploy.bench",
    "ros2-bridge": "deploy.ros2_bridge",
    "lab-config": "deploy.lab_config",
    "human": "sim_world.human_node",
    "record": "deploy.recorder",
    "viz": "deploy.viz",
    "report": "deploy.report",
}

#: exit code for bad arguments, scenario or config files (nothing was started)
EXIT_USAGE = 2


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """Build the parser; with ``only`` import just that subcommand's module."""
    parser = argparse.ArgumentParser(
        prog="insetnav",
        description="Invariant-set crowd navigation over Zenoh.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    modules = [COMMANDS[only]] if only in COMMANDS else list(dict.fromkeys(COMMANDS.values()))
    for name in modules:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as err:
            if err.name != name:
                raise
            continue  # a subcommand not built yet is simply not offered
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    first = args_list[0] if args_list else None
    parser = build_parser(first if first in COMMANDS else None)
    args = parser.parse_args(args_list)
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
