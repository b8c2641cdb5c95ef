"""Route parameters: the static map (segments, circles, a map file) and the route's rules."""

from __future__ import annotations

import math
from typing import Annotated

from pydantic import BaseModel, BeforeValidator, ConfigDict, Field, field_validator
from pydantic_core import PydanticCustomError

from agent.errors import InvalidParamsError
from agent.route.grid import load_map_file

__all__ = ["RouteParams"]


def _numbers(n: int, what: str) -> BeforeValidator:
    """Accept a list/tuple of exactly n finite real numbers (not bools) as a tuple of floats."""

    def check(value: object) -> tuple[float, ...]:
        ok = isinstance(value, (list, tuple)) and len(value) == n and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            for v in value
        )
        if not ok:
            raise PydanticCustomError("numbers", f"expected {n} finite numbers {what}")
        return tuple(float(v) for v in value)

    return BeforeValidator(check)


Segment = Annotated[tuple[float, float, float, float], _numbers(4, "[x1, y1, x2, y2]")]
Circle = Annotated[tuple[float, float, float], _numbers(3, "[x, y, r]")]


class RouteParams(BaseModel):
    """The static map of one robot and how its route picks the planner's goal (SI units).

    The map (world frame, m) is ``segments`` ``[x1, y1, x2, y2]`` and ``circles``
    ``[x, y, r]``, and/or ``map_file``: a Nav2 map_server YAML (its image: PGM, or any
    format Pillow reads). With a map file the grid is the file's (its resolution and
    extent) and the segments and circles are drawn onto it; without one it is
    ``resolution_m`` over the geometry's bounding box grown by ``margin_m``. Empty map
    (or ``enabled = false``): the planner gets the real goal, exactly as without a route.

    Obstacles are grown by ``r_body + r_margin + extra_clearance_m`` so that every
    straight line the route hands the planner keeps that clearance from the map.
    ``advance_m``: the route goal is kept until the robot is that close to it or a point
    that much shorter to go becomes visible (a goal that moves every scan would keep
    resetting the planner's stall detector). ``allow_unknown``: unknown map-file cells
    are free (Nav2's ``allow_unknown``); by default they are obstacles.
    ``map_obstacles``: the map's segments and circles join every scan as static obstacles
    of the planner (agent/route/known.py), so that a wall the LiDAR misses (seen edge-on)
    still bounds the waypoint; turn it off for a map known to be wrong.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    enabled: bool = True
    segments: list[Segment] = []
    circles: list[Circle] = []
    map_file: str | None = None
    resolution_m: float = Field(0.05, gt=0.0, le=1.0, allow_inf_nan=False)
    extra_clearance_m: float = Field(0.05, ge=0.0, allow_inf_nan=False)
    margin_m: float = Field(1.0, ge=0.0, allow_inf_nan=False)
    advance_m: float = Field(0.5, gt=0.0, allow_inf_nan=False)
    allow_unknown: bool = False
    map_obstacles: bool = True

    @field_validator("segments")
    @classmethod
    def _segments_have_length(cls, value: list[Segment]) -> list[Segment]:
        for i, (x1, y1, x2, y2) in enumerate(value):
            if x1 == x2 and y1 == y2:
                raise ValueError(f"segment {i} has coinciding endpoints ({x1}, {y1})")
        return value

    @field_validator("circles")
    @classmethod
    def _radii_positive(cls, value: list[Circle]) -> list[Circle]:
        for i, (_, _, r) in enumerate(value):
            if not r > 0.0:
                raise ValueError(f"circle {i} has radius {r}: expected > 0")
        return value

    @field_validator("map_file")
    @classmethod
    def _map_file_reads(cls, value: str | None) -> str | None:
        # read once here, so that a bad file fails where the parameters are loaded (the
        # launcher, `insetnav agent --params`), not when the first goal arrives
        if value is not None:
            try:
                load_map_file(value)
            except InvalidParamsError as err:
                raise ValueError(str(err)) from None
        return value

    @property
    def has_map(self) -> bool:
        """True when there is anything to plan around."""
        return bool(self.segments or self.circles or self.map_file)
