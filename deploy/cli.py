"""The single ``insetnav`` console script.

Subcommands live in their own modules and are imported only when used, so that
``insetnav agent`` on a Raspberry Pi does not pay for importing the launcher,
the recorder or matplotlib. Each module named in :data:`COMMANDS` exposes
``register(subparsers) -> None``, which adds its parser and sets ``func``, a
callable taking the parsed namespace and returning the exit code.

Exit codes: 0 success, 1 failure at run time (e.g. no router to connect to), 2 bad arguments,
scenario or config files, with nothing started; 130 Ctrl-C. Errors go to stderr as
``insetnav COMMAND: ...`` naming the bad option, key or file, never as a traceback. The zenoh
options every networked subcommand shares (``--connect``, ``--listen``, ``--zenoh-config``,
``--namespace``) are checked here, before the subcommand runs.

Bad input is reported in one place: a subcommand raises :class:`schemas.errors.UsageError`
with the message and :func:`main` prints it as ``insetnav COMMAND: message`` and returns 2.
"""

from __future__ import annotations

import argparse
import importlib
import re
import sys
from collections.abc import Sequence
from pathlib import Path

from schemas.errors import UsageError

__all__ = ["COMMANDS", "EXIT_FAILURE", "EXIT_USAGE", "build_parser", "main"]

#: subcommand -> module that registers it
COMMANDS: dict[str, str] = {
    "up": "deploy.run.launcher",
    "agent": "agent.node",
    "sim": "sim_world.node",
    "mocap": "mocap_bridge.node",
    "router": "deploy.run.router",
    "goal": "deploy.run.operator",
    "stop": "deploy.run.operator",
    "status": "deploy.run.operator",
    "plan": "deploy.run.plan_cmd",
    "bench": "deploy.bench.command",
    "ros2-bridge": "deploy.lab.ros2_bridge",
    "lab-config": "deploy.lab.config",
    "human": "sim_world.people.human_node",
    "record": "deploy.record.recorder",
    "viz": "deploy.record.viz",
    "report": "deploy.record.report",
}

#: exit code for bad arguments, scenario or config files (nothing was started)
EXIT_USAGE = 2
#: exit code for a failure while running (the arguments were fine)
EXIT_FAILURE = 1


def _message(err: BaseException) -> str:
    """One line of a zenoh error: its Rust source locations dropped, a parse error's caret
    drawing kept only as "line:column: problem"."""
    text = re.sub(r" at /\S+\.rs:\d+\.?", "", str(err))
    parse = re.match(r"\s*--> (\d+:\d+).*=\s*(.+)", text, re.S)
    if parse:
        return f"syntax error at {parse.group(1)}: {parse.group(2).strip()}"
    return " ".join(text.split()) or type(err).__name__


def _check_connection(args: argparse.Namespace) -> None:
    """Raise UsageError when the shared zenoh options of ``args`` cannot work."""
    if not hasattr(args, "zenoh_config"):
        return
    from schemas.connect import options_from_args, zenoh_config
    from schemas.errors import SchemaError
    from schemas.keys import validate_namespace

    try:
        validate_namespace(args.namespace)
    except SchemaError as err:
        raise UsageError(f"--namespace: {err}") from None
    if args.zenoh_config and not Path(args.zenoh_config).is_file():
        raise UsageError(f"--zenoh-config {args.zenoh_config}: no such file")
    try:
        zenoh_config(options_from_args(args))
    except Exception as err:  # zenoh.ZError; zenoh is imported only by commands that use it
        if not _is_zenoh_error(err):
            raise
        where = (f"--zenoh-config {args.zenoh_config}" if args.zenoh_config
                 else "--connect/--listen")
        raise UsageError(f"{where}: {_message(err)}") from None


def _usage_line(err: UsageError, command: str) -> str:
    """The stderr line of a usage error raised while running ``command``."""
    return str(err) if err.bare else f"insetnav {err.command or command}: {err}"


def _is_zenoh_error(err: BaseException) -> bool:
    zenoh = sys.modules.get("zenoh")
    return zenoh is not None and isinstance(err, zenoh.ZError)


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
        _check_connection(args)
        return int(args.func(args) or 0)
    except UsageError as err:
        print(_usage_line(err, args.command), file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        return 130
    except Exception as err:  # only zenoh's, e.g. no router to connect to; others propagate
        if not _is_zenoh_error(err):
            raise
        print(f"insetnav {args.command}: zenoh: {_message(err)}", file=sys.stderr)
        return EXIT_FAILURE


if __name__ == "__main__":
    sys.exit(main())
