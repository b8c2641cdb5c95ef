"""Route parameters: the static map (segments, circles, a map file) and the route's rules."""

from __future__ import annotations

import math
from typing import Annotated

from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ValidationInfo,
    field_validator,
)
from pydantic_core import PydanticCustomError

from agent.errors import InvalidParamsError
from agent.route.grid import load_map_file
from agent.route.lanes import LaneRule
from agent.route.weights import ClearanceRule

__all__ = ["OBSERVE_MAX_CELLS", "RouteParams"]

#: cells of the observed window at most (memory and the distance field's cost: 4 MB of
#: evidence, about 0.3 s per field on one core)
OBSERVE_MAX_CELLS = 1_000_000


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

    Without a map (no segments, circles or map file) and with ``observe`` on, the route
    runs over what the robot's own scans showed to be static (agent/route/observed.py): a
    square window ``observe_window_m`` wide of ``observe_resolution_m`` cells. A scan adds
    ``observe_hit_gain`` to the evidence of every cell holding a static return and takes 1
    from every cell it sees through (no return there, a return beyond it), within
    ``[0, observe_evidence_max]``; a cell with evidence is occupied. Beams with no return
    see through up to ``observe_clear_range_m`` (None: ``range_max``). The route takes a
    changed grid at most every ``observe_replan_period_s``. With a map these keys do
    nothing but the last two: with a map, a body standing in the same cells for
    ``observe_parked_s`` (a robot parked on its goal) is put on the map's route until a scan
    sees through where it stood (None: never; agent/route/parked.py), at most every
    ``observe_replan_period_s``.

    Lanes (agent/route/lanes.py): within ``lane_reach_m`` of the inflated map's obstacles
    a route step with the nearest obstacle on its left (in a door: left of the middle, or
    less than ``lane_offset_m`` right of it; None: the robot's ``r_inflated``, so that two
    robots in opposite lanes keep their clearance discs apart) costs ``1 + lane_cost``
    times its length: robots keep right in doors and corridors, keep walls on their right
    and go round pillars the same way. Only with a map, and the map's own (parked robots
    make no lanes). ``lane_cost = 0`` (the default): the shortest path; 2 is the value
    measured (off by default: deploy/docs/comparison.md, "Lanes").

    Clearance (agent/route/weights.py): a route step costs ``1 + clearance_cost (1 - g /
    clearance_m)`` times its length where its cell is ``g < clearance_m`` beyond the
    inflated map's edge: the route keeps off walls, posts and pillars where there is room,
    so that the planner's discs (which cannot be wider than the robot's gap to them) are
    not cut short. Only with a map, the map's own. ``clearance_cost = 2``, ``clearance_m =
    0.3`` (the defaults) were measured against 0 on 14 scenes x 10 seeds
    (deploy/docs/comparison.md, "Clearance on the map route"); 0: the shortest path.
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
    observe: bool = True
    observe_resolution_m: float = Field(0.05, gt=0.0, le=1.0, allow_inf_nan=False)
    observe_window_m: float = Field(12.0, gt=0.0, allow_inf_nan=False)
    observe_hit_gain: int = Field(10, ge=1, le=1000)
    observe_evidence_max: int = Field(20, ge=1, le=1000)
    observe_clear_range_m: float | None = Field(None, gt=0.0, allow_inf_nan=False)
    observe_replan_period_s: float = Field(1.0, gt=0.0, allow_inf_nan=False)
    observe_parked_s: float | None = Field(5.0, gt=0.0, allow_inf_nan=False)
    lane_cost: float = Field(0.0, ge=0.0, allow_inf_nan=False)
    lane_offset_m: float | None = Field(None, gt=0.0, allow_inf_nan=False)
    lane_reach_m: float = Field(0.6, gt=0.0, allow_inf_nan=False)
    clearance_cost: float = Field(2.0, ge=0.0, allow_inf_nan=False)
    clearance_m: float = Field(0.3, gt=0.0, allow_inf_nan=False)

    def lane_rule(self, r_inflated: float) -> LaneRule | None:
        """The lanes of a robot kept ``r_inflated`` m from obstacles (None: lanes off)."""
        if self.lane_cost == 0.0:
            return None
        offset = r_inflated if self.lane_offset_m is None else self.lane_offset_m
        return LaneRule(self.lane_cost, offset, self.lane_reach_m)

    def clearance_rule(self) -> ClearanceRule | None:
        """The route's cost of passing close to the map's obstacles (None: off)."""
        if self.clearance_cost == 0.0:
            return None
        return ClearanceRule(self.clearance_cost, self.clearance_m)

    def clear_range(self, range_max: float) -> float:
        """m: how far a beam with no return sees through (``observe_clear_range_m``, else
        ``range_max``)."""
        return range_max if self.observe_clear_range_m is None else self.observe_clear_range_m

    def replan_due(self, checked_at: float | None, stamp: float) -> bool:
        """True when a grid built from scans may be handed to the route at ``stamp`` (s):
        the first time, after time went back, or ``observe_replan_period_s`` after
        ``checked_at``."""
        return (checked_at is None or stamp < checked_at
                or stamp - checked_at >= self.observe_replan_period_s)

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

    @field_validator("observe_window_m")
    @classmethod
    def _window_bounded(cls, value: float, info: ValidationInfo) -> float:
        resolution = info.data.get("observe_resolution_m")
        if resolution is not None and (value / resolution) ** 2 > OBSERVE_MAX_CELLS:
            raise ValueError(f"a window {value} m wide of {resolution} m cells has more than "
                             f"{OBSERVE_MAX_CELLS} cells")
        return value

    @field_validator("observe_evidence_max")
    @classmethod
    def _evidence_holds_a_hit(cls, value: int, info: ValidationInfo) -> int:
        gain = info.data.get("observe_hit_gain")
        if gain is not None and value < gain:
            raise ValueError(f"{value} is below observe_hit_gain ({gain})")
        return value

    @property
    def has_map(self) -> bool:
        """True when there is anything to plan around."""
        return bool(self.segments or self.circles or self.map_file)

    @property
    def observes(self) -> bool:
        """True when the route runs over what the scans show (no map, route and observe on)."""
        return self.enabled and self.observe and not self.has_map
