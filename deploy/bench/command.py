"""``insetnav bench NAME``: micro-benchmarks, one module per benchmark, imported lazily.

Each module named in :data:`BENCHES` exposes ``add_arguments(parser)`` and
``run(args) -> int``; its options follow the benchmark's name on the command line. A
benchmark reports bad input by raising :class:`schemas.errors.UsageError`; unless it names
its own command, the message goes out as ``insetnav bench NAME: message`` (exit 2).
"""

from __future__ import annotations

import argparse
import importlib

from schemas.errors import UsageError

__all__ = ["BENCHES", "register", "run"]

#: benchmark name -> module implementing it
BENCHES: dict[str, str] = {
    "planner": "deploy.bench.planner",
    "sim": "deploy.bench.sim",
    "latency": "deploy.bench.latency",
    "crowd": "deploy.bench.crowd",
    "perception": "deploy.bench.perception",
    "suite": "deploy.bench.suite",
    "swap": "deploy.bench.swap",
    "soak": "deploy.bench.soak",
    "faults": "deploy.bench.faults",
    "pi": "deploy.bench.pi",
    "floor": "deploy.bench.floor",
}


def run(args: argparse.Namespace) -> int:
    module = importlib.import_module(BENCHES[args.bench])
    parser = argparse.ArgumentParser(prog=f"insetnav bench {args.bench}")
    module.add_arguments(parser)
    try:
        sub_args = parser.parse_args(args.bench_args)
    except SystemExit as exc:  # argparse exits 2 on bad options, 0 on --help
        return int(exc.code or 0)
    try:
        return int(module.run(sub_args))
    except UsageError as err:
        if err.command is None:
            err.command = f"bench {args.bench}"
        raise


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    parser = subparsers.add_parser(
        "bench",
        help="run a micro-benchmark (" + ", ".join(BENCHES) + ")",
        description="Run a micro-benchmark; options after the name go to the benchmark "
        "(e.g. 'insetnav bench planner --json').",
    )
    parser.add_argument("bench", choices=sorted(BENCHES), help="benchmark to run")
    parser.add_argument("bench_args", nargs=argparse.REMAINDER, help="options of the benchmark")
    parser.set_defaults(func=run)
