"""``insetnav viz``: the recorder's scene, live, through the Foxglove SDK's WebSocket server.

Serves on loopback (``ws://127.0.0.1:8765`` by default); open Foxglove, "Open connection",
Foxglove WebSocket, that address. Topics are those of :mod:`deploy.record.recorder`; the static
scene and the goals are sent again every second, so a viewer that connects late has them.
"""

from __future__ import annotations

import argparse
import logging
import sys
import threading
from pathlib import Path
from typing import Final

import foxglove
import zenoh

from deploy.errors import DeployError
from deploy.record.recorder import SceneLogger, bridge
from schemas.bus import open_bus
from schemas.connect import add_connect_args, options_from_args, zenoh_config
from schemas.errors import UsageError
from schemas.keys import KeySpace
from schemas.lifecycle import stop_on_signals
from schemas.scenario import ScenarioError, load_scenario

__all__ = ["DEFAULT_PORT", "VizError", "register", "run", "serve"]

_log = logging.getLogger("insetnav.viz")

DEFAULT_PORT: Final = 8765
_HOST: Final = "127.0.0.1"  # loopback only: the viewer is for this machine
_REPUBLISH_S: Final = 1.0


class VizError(DeployError):
    """The WebSocket server could not start (e.g. the port is taken)."""


def serve(config: zenoh.Config, keys: KeySpace, port: int, stop: threading.Event, *,
          scenario_file: Path | None = None) -> None:
    """Serve the session's scene on ``ws://127.0.0.1:port`` until ``stop``."""
    scenario = None if scenario_file is None else load_scenario(scenario_file)
    context = foxglove.Context()
    try:
        server = foxglove.start_server(name=f"insetnav {keys.ns}", host=_HOST, port=port,
                                       context=context)
    except RuntimeError as err:  # the SDK's FoxgloveError, e.g. address in use
        raise VizError(f"cannot serve on {_HOST}:{port}: {err}") from None
    try:
        _log.info("Foxglove WebSocket server on ws://%s:%d", _HOST, server.port)
        logger = SceneLogger(context, keys, None if scenario is None else scenario.world)
        with open_bus(config, keys) as bus:
            bus.liveliness_token(keys.alive("viz", "foxglove"))
            robots = [] if scenario is None else [r.id for r in scenario.robots]
            bridge(bus, logger, stop, robot_ids=robots, republish_every_s=_REPUBLISH_S)
    finally:
        server.stop()


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("viz", help="live Foxglove view of a session (WebSocket)")
    parser.add_argument("--port", type=int, default=DEFAULT_PORT,
                        help=f"WebSocket port on {_HOST} (default {DEFAULT_PORT})")
    parser.add_argument("--scenario", type=Path, help="scenario TOML: draw its walls/obstacles")
    parser.add_argument("--log-level", default="INFO")
    add_connect_args(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(message)s")
    if not 0 < args.port < 65536:
        raise UsageError(f"--port {args.port}: not a port")
    if args.scenario is not None:
        try:
            load_scenario(args.scenario)
        except ScenarioError as err:
            raise UsageError(str(err)) from err
    options = options_from_args(args)
    stop = threading.Event()
    stop_on_signals(stop)
    try:
        serve(zenoh_config(options), KeySpace(options.namespace), args.port, stop,
              scenario_file=args.scenario)
    except (zenoh.ZError, VizError) as err:
        print(f"insetnav viz: {err}", file=sys.stderr)
        return 1
    return 0
