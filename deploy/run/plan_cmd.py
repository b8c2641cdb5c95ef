"""``insetnav plan``: one planning instance on a scan file, to answer "why did my robot go there?".

The scan is JSON with the LaserScan fields of deploy/docs/contract.md; ``ranges`` is a list in
which ``null`` reads as NaN and the strings ``"inf"`` / ``"-inf"`` as infinities;
optional ``velocities`` is a list of ``[vx, vy]`` per beam (m/s over ground, scan
frame). The scan's ``range_min`` / ``range_max`` describe the sensor and override
the parameters' values.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from agent.errors import NavigatorError
from agent.params import NavigatorParams, load_params, params_from_mapping
from agent.planner import Planner, PlanResult
from agent.scan import ScanInput
from schemas.errors import UsageError

__all__ = ["ScanFileError", "load_scan_file", "plan_report", "register", "run"]

_REQUIRED = ("angle_min", "angle_increment", "ranges")
_OPTIONAL = (
    "range_min", "range_max", "velocities", "moving", "unconfirmed",
    "stamp", "frame_id", "scan_time", "time_increment", "angle_max",
)


class ScanFileError(ValueError):
    """The scan file is unreadable or does not follow the format."""


def _number(key: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ScanFileError(f"'{key}' must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ScanFileError(f"'{key}' must be finite, got {value!r}")
    return float(value)


def _range_value(i: int, value: Any) -> float:
    if value is None:
        return math.nan
    if isinstance(value, str):
        if value in ("inf", "+inf", "Infinity"):
            return math.inf
        if value in ("-inf", "-Infinity"):
            return -math.inf
        if value.lower() == "nan":
            return math.nan
        raise ScanFileError(f"ranges[{i}]: unknown string {value!r} (use null, \"inf\", \"-inf\")")
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ScanFileError(f"ranges[{i}] must be a number, null or \"inf\"/\"-inf\"")
    return float(value)


def load_scan_file(path: Path) -> tuple[ScanInput, dict[str, float]]:
    """Parse a scan file; returns the scan and the sensor limits it states (may be empty)."""
    try:
        data = json.loads(path.read_text())
    except OSError as err:
        raise ScanFileError(f"cannot read {path}: {err.strerror}") from None
    except json.JSONDecodeError as err:
        raise ScanFileError(f"{path} is not valid JSON: {err}") from None
    if not isinstance(data, dict):
        raise ScanFileError("the scan file must hold one JSON object")
    for key in data:
        if key not in _REQUIRED and key not in _OPTIONAL:
            raise ScanFileError(f"unknown key '{key}' in the scan file")
    for key in _REQUIRED:
        if key not in data:
            raise ScanFileError(f"missing key '{key}'")
    ranges = data["ranges"]
    if not isinstance(ranges, list) or not ranges:
        raise ScanFileError("'ranges' must be a non-empty list")
    rng = np.array([_range_value(i, v) for i, v in enumerate(ranges)], dtype=float)
    n = rng.shape[0]
    velocities = None
    if data.get("velocities") is not None:
        try:
            velocities = np.array(data["velocities"], dtype=float)
        except (TypeError, ValueError):
            raise ScanFileError("'velocities' must be a list of [vx, vy] numbers") from None
        if velocities.shape != (n, 2):
            raise ScanFileError(
                f"'velocities' has shape {velocities.shape}, expected ({n}, 2) like 'ranges'"
            )
    flags: dict[str, np.ndarray | None] = {}
    for key in ("moving", "unconfirmed"):
        raw = data.get(key)
        if raw is not None and (
            not isinstance(raw, list) or len(raw) != n or not all(isinstance(x, bool) for x in raw)
        ):
            raise ScanFileError(f"'{key}' must be a list of {n} booleans")
        flags[key] = None if raw is None else np.array(raw, dtype=bool)
    limits = {k: _number(k, data[k]) for k in ("range_min", "range_max") if k in data}
    scan = ScanInput(
        ranges=rng,
        angle_min=_number("angle_min", data["angle_min"]),
        angle_increment=_number("angle_increment", data["angle_increment"]),
        velocities=velocities,
        moving=flags["moving"],
        unconfirmed=flags["unconfirmed"],
    )
    return scan, limits


def plan_report(result: PlanResult, params: NavigatorParams) -> dict[str, Any]:
    """The ``--json`` object."""
    return {
        "directions": [float(x) for x in result.directions],
        "D": [float(x) for x in result.D],
        "waypoint": [float(result.waypoint[0]), float(result.waypoint[1])],
        "radius": float(result.radius),
        "mode": result.mode,
        "status": result.status,
        "params": {**params.model_dump(), "horizon_s": params.horizon,
                   "certified_horizon_s": params.certified_horizon,
                   "r_inflated": params.r_inflated, "clearance_radius": params.clearance_radius,
                   "margin_budget": params.margin_budget.as_dict(),
                   "gains": list(params.gains()), "approach_gain_used": params.approach},
    }


def _print_text(result: PlanResult, params: NavigatorParams) -> None:
    n_beams = result.directions.shape[0] - 1
    print(f"{'#':>5} {'direction_deg':>13} {'D_m':>8}")
    for i, (t, d) in enumerate(zip(result.directions, result.D, strict=True)):
        tag = "goal" if i == n_beams else str(i)
        print(f"{tag:>5} {math.degrees(t):13.2f} {d:8.3f}")
    wx, wy = result.waypoint
    print(f"waypoint (scan frame): [{wx:.4f}, {wy:.4f}] m")
    print(f"R0: {result.radius:.4f} m   mode: {result.mode}   status: {result.status}")
    print(
        f"clearance {params.clearance_radius:.4f} m (body {params.r_body} + "
        f"{params.margin_budget.describe() if params.r_margin is None else params.r_margin}"
        f", floor range_min), horizon {params.horizon:.3f} s "
        f"(certified {params.certified_horizon:.3f} s), "
        f"range {params.range_min}-{params.range_max} m, velocity_mode {params.velocity_mode}, "
        f"v_max_obstacle {params.v_max_obstacle} m/s"
    )


def run(args: argparse.Namespace) -> int:
    try:
        params = load_params(args.params) if args.params else NavigatorParams()
        scan, limits = load_scan_file(Path(args.scan))
        if limits:
            params = params_from_mapping({**params.model_dump(exclude_unset=True), **limits})
        goal = np.array(args.goal, dtype=float)
        result = Planner(params).plan(scan, goal, 0.0)
    except (ScanFileError, NavigatorError) as err:
        raise UsageError(str(err)) from err
    if args.json:
        print(json.dumps(plan_report(result, params)))
    else:
        _print_text(result, params)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    parser = subparsers.add_parser(
        "plan",
        help="run one planning instance on a scan file and explain the chosen waypoint",
        description="Run one planning instance on a LaserScan given as JSON.",
    )
    parser.add_argument("--scan", required=True, metavar="SCAN.json", help="scan file (JSON)")
    parser.add_argument(
        "--goal", required=True, nargs=2, type=float, metavar=("X", "Y"),
        help="goal in the scan frame (m)",
    )
    parser.add_argument("--params", metavar="P.toml", help="navigator parameters (TOML)")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.set_defaults(func=run)
