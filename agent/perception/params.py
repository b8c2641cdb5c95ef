"""Perception parameters: one frozen, validated model (SI units), defaults for an LDS-02
LiDAR at 5 Hz on a TurtleBot3 among robots and people.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from agent.perception.errors import InvalidPerceptionParamsError

__all__ = ["PerceptionParams", "perception_params_from_mapping"]

_Pos = Field(gt=0.0, allow_inf_nan=False)


class PerceptionParams(BaseModel):
    """Thresholds of segmentation, body fitting and tracking.

    Segmentation (adaptive breakpoint detector, Borges & Aldon 2004): two neighbouring
    returns belong to one cluster when their range difference is at most
    ``rho * sin(dphi) / sin(break_lambda_deg - dphi) + 3 * range_noise_std``, i.e. a
    surface seen at an incidence of at least ``break_lambda_deg`` stays connected.

    Static structure: straight runs (iterative end-point fit within ``line_tol_m``) of
    at least ``line_min_length_m`` and ``line_min_beams`` are walls; 0.5 m is twice the
    longest chord of a body of radius <= ``body_radius_max`` that is straight within
    5 cm (0.37 m), so no body is ever taken for a wall; 5 cm is 5 sigma of the range
    noise, so noise rarely splits a wall.

    Bodies are discs: centre and radius from a Gauss-Newton circle fit with a prior
    ``body_radius_prior`` of weight ``radius_prior_weight`` = (range noise / prior
    1-sigma)^2, i.e. 0.01 for 1 cm noise and a 10 cm prior spread: the prior decides
    only when the visible arc is too short to show its curvature. Radii are clamped to
    ``[body_radius_min, body_radius_max]``.
    A partially occluded body keeps its track's radius, so the fitted centre is the
    body centre, not the centroid of what is visible.

    Tracking: constant-velocity Kalman filter per track in the world frame, white
    acceleration noise ``accel_noise`` (m/s^2, 1-sigma over one second), centre
    measurement noise ``centre_std_m`` (``occluded_centre_std_m`` for partial views),
    association by the Hungarian method on Mahalanobis distances gated at
    ``gate_chi2`` (2 dof) and at ``gate_max_m``. A track is confirmed after
    ``confirm_hits`` updates, deleted after ``tentative_max_misses`` /
    ``confirmed_max_age_s`` without an update. A confirmed track is moving when its
    speed is at least ``static_speed_mps``: 0.1 m/s sweeps 2.5 cm over the 0.25 s
    planning horizon, inside the planner's 3 cm margin, so calling a slower body
    static is safe.
    Estimates faster than ``max_speed_mps`` are not trusted (conservative rule).
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    enabled: bool = True
    # segmentation
    range_noise_std: float = Field(0.01, ge=0.0, allow_inf_nan=False)
    break_lambda_deg: float = Field(10.0, gt=0.0, lt=90.0, allow_inf_nan=False)
    break_min_m: float = Field(0.05, ge=0.0, allow_inf_nan=False)
    # static structure
    line_tol_m: float = Field(0.05, gt=0.0, allow_inf_nan=False)
    line_min_length_m: float = Field(0.5, gt=0.0, allow_inf_nan=False)
    line_min_beams: int = Field(5, ge=2)
    # body model
    body_radius_prior: float = Field(0.15, gt=0.0, allow_inf_nan=False)
    body_radius_min: float = Field(0.05, gt=0.0, allow_inf_nan=False)
    body_radius_max: float = Field(0.35, gt=0.0, allow_inf_nan=False)
    radius_prior_weight: float = Field(0.01, ge=0.0, allow_inf_nan=False)
    max_fit_rms_m: float = Field(0.03, gt=0.0, allow_inf_nan=False)
    fit_iterations: int = Field(2, ge=1, le=50)
    # filter
    accel_noise: float = Field(0.5, gt=0.0, allow_inf_nan=False)
    centre_std_m: float = Field(0.03, gt=0.0, allow_inf_nan=False)
    occluded_centre_std_m: float = Field(0.08, gt=0.0, allow_inf_nan=False)
    init_speed_std: float = Field(0.75, gt=0.0, allow_inf_nan=False)
    gate_chi2: float = Field(13.8, gt=0.0, allow_inf_nan=False)
    gate_max_m: float = Field(0.6, gt=0.0, allow_inf_nan=False)
    # track life cycle and classification
    confirm_hits: int = Field(3, ge=1)
    tentative_max_misses: int = Field(1, ge=0)
    confirmed_max_age_s: float = Field(1.0, gt=0.0, allow_inf_nan=False)
    static_speed_mps: float = Field(0.1, ge=0.0, allow_inf_nan=False)
    max_speed_mps: float = Field(1.5, gt=0.0, allow_inf_nan=False)
    max_dt_s: float = Field(1.0, gt=0.0, allow_inf_nan=False)

    @model_validator(mode="after")
    def _check(self) -> PerceptionParams:
        if not self.body_radius_min <= self.body_radius_prior <= self.body_radius_max:
            raise ValueError(
                f"need body_radius_min ({self.body_radius_min}) <= body_radius_prior "
                f"({self.body_radius_prior}) <= body_radius_max ({self.body_radius_max})"
            )
        if self.occluded_centre_std_m < self.centre_std_m:
            raise ValueError("occluded_centre_std_m must be >= centre_std_m")
        return self

    @property
    def break_lambda(self) -> float:
        """break_lambda_deg in rad."""
        return math.radians(self.break_lambda_deg)


def perception_params_from_mapping(data: Mapping[str, object]) -> PerceptionParams:
    """Validate a mapping; :class:`InvalidPerceptionParamsError` names the bad key."""
    try:
        return PerceptionParams.model_validate(dict(data))
    except ValidationError as err:
        parts = []
        for item in err.errors():
            key = ".".join(str(p) for p in item["loc"]) or "<root>"
            parts.append(f"unknown key '{key}'" if item["type"] == "extra_forbidden"
                         else f"'{key}': {item['msg']}")
        raise InvalidPerceptionParamsError(
            "invalid perception parameters: " + "; ".join(parts)) from None
