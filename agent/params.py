"""Navigator parameters: one frozen, validated model with TurtleBot3 Burger defaults.

Gains left unset are derived from the actuator limits so that the controller's
proven bounds (``|v| <= K1``, ``|omega| <= K2*sqrt(pi/2) + K1*K0``, or
``K2*sqrt(pi) + K1*K0`` forward-only) fit inside ``v_max`` and ``w_max``.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from agent.baselines.params import DecoupledParams, DwaParams, OrcaParams
from agent.errors import InvalidParamsError
from agent.margin import MarginBudget, margin_budget
from agent.perception.params import PerceptionParams
from agent.route.params import RouteParams

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - exercised on 3.10 only
    import tomli as tomllib

__all__ = [
    "NavigatorParams",
    "Policy",
    "VelocityMode",
    "load_params",
    "omega_bound_factor",
    "params_from_mapping",
]

VelocityMode = Literal["exact", "speed_only", "direction_only", "worst_case"]
#: the paper's navigator, its decoupled baseline (agent.decoupled), or the baselines users
#: know: ORCA (agent.baselines.orca) and DWA as Nav2's DWB runs it (agent.baselines.dwa)
Policy = Literal["invariant_set", "decoupled", "orca", "dwa"]

# Relative slack when checking explicit gains against the limits, so that gains
# derived from the same limits elsewhere (and rounded in a TOML file) still pass.
_LIMIT_SLACK = 1e-9


def omega_bound_factor(forward_only: bool) -> float:
    """Factor f in ``|omega| <= K2*f + K1``: sqrt(pi/2) with reversing, sqrt(pi) without."""
    return math.sqrt(math.pi) if forward_only else math.sqrt(math.pi / 2.0)


_Pos = Field(gt=0.0, allow_inf_nan=False)


class NavigatorParams(BaseModel):
    """Parameters of one agent's navigator (SI units)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    policy: Policy = "invariant_set"
    r_body: float = Field(0.105, gt=0.0, allow_inf_nan=False)
    #: m: clearance beyond the body; None derives it from its terms (agent/margin.py)
    r_margin: float | None = Field(None, ge=0.0, allow_inf_nan=False)
    #: m, 1 sigma: LiDAR range noise (LDS-02 class), for the margin budget
    range_noise_std: float = Field(0.01, ge=0.0, allow_inf_nan=False)
    #: m, 1 sigma: error of the pose that places a scan in the world (mocap), for the budget
    pose_noise_std: float = Field(0.002, ge=0.0, allow_inf_nan=False)
    #: m/s: how wrong a tracked mover's velocity may be, for the budget
    velocity_error_mps: float = Field(0.02, ge=0.0, allow_inf_nan=False)
    v_max: float = Field(0.22, gt=0.0, allow_inf_nan=False)
    w_max: float = Field(2.84, gt=0.0, allow_inf_nan=False)
    k1: float | None = Field(None, gt=0.0, allow_inf_nan=False)
    k2: float | None = Field(None, gt=0.0, allow_inf_nan=False)
    #: 1/m: the gain inside the speed's tanh, v = K1 tanh(K0 R) (the paper's law is K0 = 1).
    #: 3 from two sweeps (deploy/docs/comparison.md, "Speed"): against 2, paper4 24.2 s
    #: against 30.1 s over 10 seeds, reshuffle5 -20%, paper8 -8%, swap8 -16%, crossing
    #: 8/8 in all three runs, no contact; the first sweep (older code) had 3 pin a robot in
    #: both crossing runs, which no longer happens
    k0: float = Field(3.0, gt=0.0, allow_inf_nan=False)
    #: 1/s: how fast the robot closes in on its goal once W is the goal itself, heading at
    #: it (agent/controller.py; the speed across the line to W keeps the K0 law, so the
    #: omega bound is unchanged); None derives it from the drive, a_max / (2 v_max); 0: the
    #: speed depends on R alone, as in the paper. The derived gain took paper4 from 23.3 s
    #: to 21.3 s over 10 seeds (deploy/docs/comparison.md, "The final approach")
    approach_gain: float | None = Field(None, ge=0.0, allow_inf_nan=False)
    forward_only: bool = False
    range_min: float = Field(0.16, ge=0.0, allow_inf_nan=False)
    range_max: float = Field(8.0, gt=0.0, allow_inf_nan=False)
    scan_rate_hz: float = Field(5.0, gt=0.0, allow_inf_nan=False)
    latency_s: float = Field(0.05, ge=0.0, allow_inf_nan=False)
    horizon_s: float | None = Field(None, gt=0.0, allow_inf_nan=False)
    velocity_mode: VelocityMode = "exact"
    v_max_obstacle: float = Field(1.5, ge=0.0, allow_inf_nan=False)
    max_invalid_fraction: float = Field(0.5, ge=0.0, lt=1.0, allow_inf_nan=False)
    # Right-of-way rule: when the goal ray is blocked closer than yield_distance_m, aim
    # yield_angle_deg to the right of the goal (0 disables it). 45 deg / 0.6 m resolved
    # every circle swap and crossing in the ready scenarios (deploy/run/offline.py sweeps);
    # without it swap8 and swap16 jam at the centre.
    yield_angle_deg: float = Field(45.0, ge=0.0, lt=90.0, allow_inf_nan=False)
    yield_distance_m: float = Field(0.6, gt=0.0, allow_inf_nan=False)
    #: s: how far ahead the planner predicts the movers when it chooses among certified
    #: waypoints and when it escapes (agent/lookahead.py; 0 disables both)
    lookahead_s: float = Field(3.0, ge=0.0, allow_inf_nan=False)
    #: m: the longest move of an escape, taken when no certified disc exists (0: hold)
    escape_step_m: float = Field(0.5, ge=0.0, allow_inf_nan=False)
    #: m: the longest move of a dodge out of a walker's predicted way, taken within D when
    #: the greedy waypoint is predicted to meet them (agent/planner.py; 0: no dodge). Off
    #: by default: over 10 seeds it took the lobby's contacts from 30 to 12 but made the
    #: lobby, humans_crossing and the hall 12-19% slower, and left walkers who walk straight
    #: on as they were (deploy/docs/comparison.md, "A dodge out of a walker's way")
    dodge_step_m: float = Field(0.0, ge=0.0, allow_inf_nan=False)
    stall_time_s: float = Field(4.0, gt=0.0, allow_inf_nan=False)
    #: seed of the robot's own Generator for the jam resolver's random waits (agent/liveness.py);
    #: the launcher derives it from the scenario's seed and the robot's index
    rng_seed: int = Field(0, ge=0)
    stall_progress_m: float = Field(0.05, ge=0.0, allow_inf_nan=False)
    goal_tolerance: float = Field(0.05, gt=0.0, allow_inf_nan=False)
    pose_timeout_s: float = Field(0.25, gt=0.0, allow_inf_nan=False)
    #: m: a pose farther than v_max * dt + this from the previous one is a mocap glitch
    pose_jump_m: float = Field(0.1, gt=0.0, allow_inf_nan=False)
    #: m/s^2: the forward deceleration the drive achieves (Nav2's default decel_lim_x, which
    #: TurtleBot3 setups run with); a plan's certificate includes braking to a stop at it
    a_max: float = Field(2.5, gt=0.0, allow_inf_nan=False)
    perception: PerceptionParams = PerceptionParams()
    orca: OrcaParams = OrcaParams()
    dwa: DwaParams = DwaParams()
    decoupled: DecoupledParams = DecoupledParams()
    route: RouteParams = RouteParams()

    @model_validator(mode="after")
    def _check_consistency(self) -> NavigatorParams:
        if self.range_min >= self.range_max:
            raise ValueError(
                f"range_min ({self.range_min}) must be below range_max ({self.range_max})"
            )
        k1, k2 = self._derive_gains()
        if k2 <= 0.0:
            raise ValueError(
                f"no positive k2 fits w_max = {self.w_max} with k1 = {k1}: "
                "need w_max > k1*k0"
            )
        bound = k2 * omega_bound_factor(self.forward_only) + k1 * self.k0
        if bound > self.w_max * (1 + _LIMIT_SLACK):
            raise ValueError(
                f"omega bound k2*{omega_bound_factor(self.forward_only):.4f} + k1*k0 = "
                f"{bound:.4f} "
                f"exceeds w_max = {self.w_max}"
            )
        return self

    def _derive_gains(self) -> tuple[float, float]:
        k1 = self.v_max if self.k1 is None else self.k1
        if self.k2 is not None:
            return k1, self.k2
        return k1, (self.w_max - k1 * self.k0) / omega_bound_factor(self.forward_only)

    def gains(self) -> tuple[float, float]:
        """Effective ``(K1, K2)``: explicit values, or the largest that fit the limits."""
        return self._derive_gains()

    @property
    def margin_budget(self) -> MarginBudget:
        """The margin's terms (agent/margin.py), whether or not r_margin overrides them."""
        return margin_budget(self.v_max, self.latency_s, self.a_max, self.range_noise_std,
                             self.pose_noise_std, self.velocity_error_mps,
                             self.certified_horizon)

    @property
    def margin(self) -> float:
        """Clearance beyond the body (m): r_margin if set, else the budget's total."""
        return self.margin_budget.total if self.r_margin is None else self.r_margin

    @property
    def r_inflated(self) -> float:
        """Body plus margin (m)."""
        return self.r_body + self.margin

    @property
    def clearance_radius(self) -> float:
        """The radius the planner keeps points from the certified disc (m): body plus margin,
        and never below range_min (a point inside the LiDAR's blind zone is not seen)."""
        return max(self.r_inflated, self.range_min)

    @property
    def horizon(self) -> float:
        """Planning period T (s): scan period plus latency, the time a plan is executed at
        full speed before the next one should have replaced it."""
        if self.horizon_s is not None:
            return self.horizon_s
        return 1.0 / self.scan_rate_hz + self.latency_s

    @property
    def approach(self) -> float:
        """K_a (1/s): approach_gain if set, else a_max / (2 v_max): at the speed's corner
        (R = v_max / K_a) the deceleration is half the drive's, and a command held for less
        than 1 / K_a (0.18 s with the defaults) never drives past W."""
        if self.approach_gain is not None:
            return self.approach_gain
        return self.a_max / (2.0 * self.v_max)

    @property
    def braking_s(self) -> float:
        """Time (s) to stop from v_max at a_max."""
        return self.v_max / self.a_max

    @property
    def certified_horizon(self) -> float:
        """How long (s) after its scan a plan is certified: moving points are swept over it.

        The planning period, the braking time and the latency allowance once more: past the
        period with no new plan the robot brakes to a standstill inside the same disc
        (agent/runtime.py), and it does so by the end minus ``latency_s`` on its own clock
        (the pose stamps), since its commands take effect up to that much later than the
        pose they answer was taken. So it never needs uncertified time to stop."""
        return self.horizon + self.braking_s + self.latency_s


def _format_validation_error(err: ValidationError) -> str:
    parts = []
    for item in err.errors():
        key = ".".join(str(p) for p in item["loc"]) or "<root>"
        if item["type"] == "extra_forbidden":
            parts.append(f"unknown key '{key}'")
        else:
            parts.append(f"'{key}': {item['msg']}" if item["loc"] else item["msg"])
    return "; ".join(parts)


def params_from_mapping(data: Mapping[str, object]) -> NavigatorParams:
    """Validate a mapping into parameters; :class:`InvalidParamsError` names the bad key."""
    try:
        return NavigatorParams.model_validate(dict(data))
    except ValidationError as err:
        raise InvalidParamsError(
            f"invalid navigator parameters: {_format_validation_error(err)}"
        ) from None


def load_params(path: str | Path) -> NavigatorParams:
    """Read parameters from a TOML file (top-level keys, or an ``[agent]`` table)."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            data = tomllib.load(fh)
    except OSError as err:
        raise InvalidParamsError(f"cannot read parameters file {p}: {err.strerror}") from err
    except tomllib.TOMLDecodeError as err:
        raise InvalidParamsError(f"{p} is not valid TOML: {err}") from err
    if set(data) == {"agent"} and isinstance(data["agent"], dict):
        data = data["agent"]
    try:
        return params_from_mapping(data)
    except InvalidParamsError as err:
        raise InvalidParamsError(f"{p}: {err}") from None
