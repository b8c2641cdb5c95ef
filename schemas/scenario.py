"""Scenario files: strict TOML -> frozen, validated models (deploy/docs/contract.md,
"Scenario files").

Unknown keys anywhere are errors, and every error names the source and the key path, e.g.
``swap8.toml: [world].obstcles: unknown key`` or ``robots[2].start: expected 3 numbers``.
A ``[generate]`` table is expanded into ``robots`` during validation (deterministically from
``seed``), so consumers only ever read ``scenario.robots``.

Sensor ``dropout`` is the probability that a beam reads NaN (REP-117 "invalid"), not +inf:
a dropped beam says nothing about free space, so it must not look like "no return".
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Annotated, Any, Final, Literal

import numpy as np
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    ModelWrapValidatorHandler,
    ValidationError,
    model_validator,
)
from pydantic_core import PydanticCustomError

from schemas.errors import ScenarioError
from schemas.faults import FaultConfig
from schemas.generate import circle_swap_positions, obstacle_clearance, random_positions

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib

__all__ = [
    "CircleObstacle",
    "GenerateConfig",
    "HumanConfig",
    "RobotConfig",
    "RobotDefaults",
    "Scenario",
    "ScenarioError",
    "SegmentObstacle",
    "SensorConfig",
    "SimConfig",
    "WorldConfig",
    "circle_swap_scenario",
    "load_scenario",
    "scenario_from_mapping",
]


def _numbers(n: int, what: str) -> BeforeValidator:
    """Accept a list/tuple of exactly n real numbers (not bools) as a tuple of floats."""

    def check(value: object) -> tuple[float, ...]:
        ok = isinstance(value, (list, tuple)) and len(value) == n and all(
            isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
            for v in value
        )
        if not ok:
            raise PydanticCustomError("numbers", f"expected {n} numbers {what}")
        return tuple(float(v) for v in value)

    return BeforeValidator(check)


XY = Annotated[tuple[float, float], _numbers(2, "[x, y]")]
XYYaw = Annotated[tuple[float, float, float], _numbers(3, "[x, y, yaw]")]
Bounds = Annotated[tuple[float, float, float, float], _numbers(4, "[xmin, ymin, xmax, ymax]")]
Finite = Annotated[float, Field(allow_inf_nan=False)]
NonNeg = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
EntityId = Annotated[str, Field(pattern=r"^[A-Za-z0-9_-]{1,64}$")]


class _Config(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", strict=True)


class CircleObstacle(_Config):
    """A static disc: centre (m), radius r (m)."""

    kind: Literal["circle"]
    x: Finite
    y: Finite
    r: Positive


class SegmentObstacle(_Config):
    """A static thin wall from (x1, y1) to (x2, y2) (m)."""

    kind: Literal["segment"]
    x1: Finite
    y1: Finite
    x2: Finite
    y2: Finite

    @model_validator(mode="after")
    def _not_a_point(self) -> SegmentObstacle:
        if self.x1 == self.x2 and self.y1 == self.y2:
            raise ValueError("segment endpoints coincide")
        return self


Obstacle = Annotated[CircleObstacle | SegmentObstacle, Field(discriminator="kind")]


class WorldConfig(_Config):
    """The room: bounds (m), walls on the bounds, static obstacles."""

    bounds: Bounds
    walls: bool = True
    obstacles: list[Obstacle] = []

    @model_validator(mode="after")
    def _ordered(self) -> WorldConfig:
        xmin, ymin, xmax, ymax = self.bounds
        if not (xmin < xmax and ymin < ymax):
            raise ValueError("bounds must satisfy xmin < xmax and ymin < ymax")
        return self

    def circles(self) -> np.ndarray:
        """(m, 3) ``[x, y, r]`` of the circle obstacles."""
        rows = [(o.x, o.y, o.r) for o in self.obstacles if isinstance(o, CircleObstacle)]
        return np.asarray(rows, dtype=np.float64).reshape(-1, 3)

    def segments(self) -> np.ndarray:
        """(s, 4) ``[x1, y1, x2, y2]`` of the segment obstacles."""
        rows = [(o.x1, o.y1, o.x2, o.y2) for o in self.obstacles if isinstance(o, SegmentObstacle)]
        return np.asarray(rows, dtype=np.float64).reshape(-1, 4)


class SensorConfig(_Config):
    """LiDAR of every robot (defaults: LDS-02). ``dropout``: P(beam reads NaN).

    ``rotating``: the beams are measured one after the other over one scan period
    (``time_increment = 1 / (rate_hz * beams)``; the scan's stamp is its last beam's time), as a
    turning LiDAR does; false: every beam at the stamp (``time_increment = 0``). ``spin``:
    the way a rotating LiDAR turns; its beams are listed counter-clockwise either way, so
    "ccw" measures them in list order and "cw" against it (``time_increment < 0``, the
    first beam the newest, as the TurtleBot3's LDS-02 does).
    """

    beams: Annotated[int, Field(ge=8, le=4096)] = 360
    range_min: NonNeg = 0.16
    range_max: Positive = 8.0
    rate_hz: Positive = 5.0
    noise_std: NonNeg = 0.0
    dropout: Annotated[float, Field(ge=0.0, le=1.0)] = 0.0
    fov_deg: Annotated[float, Field(gt=0.0, le=360.0)] = 360.0
    rotating: bool = True
    spin: Literal["ccw", "cw"] = "ccw"

    @model_validator(mode="after")
    def _ranges(self) -> SensorConfig:
        if self.range_max <= self.range_min:
            raise ValueError("range_max must exceed range_min")
        return self


class RobotDefaults(_Config):
    """Per-robot parameters unless a robot overrides them (TurtleBot3 Burger).

    ``a_max`` (m/s^2): the largest change of forward speed the drive makes per second, up or
    down; 2.5 is Nav2's default velocity-smoother and DWB limit (acc_lim_x / decel_lim_x)
    that TurtleBot3 setups run with, so a commanded stop takes up to v_max / a_max = 88 ms.
    """

    radius: Positive = 0.105
    v_max: Positive = 0.22
    w_max: Positive = 2.84
    goal_tolerance: Positive = 0.05
    a_max: Positive = 2.5


class SimConfig(_Config):
    """Simulator rates (Hz) and timeouts (s); ``human_v_max`` (m/s) caps every human.

    ``mocap_hz`` is the pose (and so control) rate in real time, as a Vicon system
    delivers it; lockstep runs use ``lockstep_mocap_hz`` instead, with every scan taken
    on a mocap frame, since each frame there costs a round trip through every agent.

    ``patrol``: the run never "finishes": each time a robot reaches its goal, the launcher
    publishes its other end (start, then goal again, ...) as the new goal, so every robot
    keeps driving until ``duration_s`` or a stop (soaks, ``insetnav bench soak``). The
    goal switch is asynchronous to the sim, so a patrolled lockstep run is not bit-exact.
    """

    physics_hz: Positive = 100.0
    mocap_hz: Positive = 100.0
    lockstep_mocap_hz: Positive = 20.0
    command_timeout_s: Positive = 0.5
    lockstep_timeout_s: Positive = 2.0
    state_hz: Positive = 20.0
    human_v_max: Positive = 1.2
    #: m: the runtime contract monitor reports violations deeper than this (sim_world/monitor)
    contract_tolerance_m: NonNeg = 0.02
    #: s: robots near each other with no progress to their goals for this long are reported
    #: as a deadlock (sim_world/monitor/deadlock.py)
    deadlock_s: Positive = 20.0
    patrol: bool = False


class RobotConfig(_Config):
    """One robot: start pose, goal, optional overrides of ``[robot_defaults]``."""

    id: EntityId
    start: XYYaw
    goal: XY
    radius: Positive | None = None
    v_max: Positive | None = None
    w_max: Positive | None = None
    goal_tolerance: Positive | None = None
    a_max: Positive | None = None

    def resolved(self, defaults: RobotDefaults) -> RobotConfig:
        """A copy with every unset override filled from ``defaults`` (no None left)."""
        fill = {k: getattr(defaults, k) for k in RobotDefaults.model_fields
                if getattr(self, k) is None}
        return self.model_copy(update=fill)


class HumanConfig(_Config):
    """A human: scripted along ``waypoints`` (at ``speed`` m/s), social, or a teleop slot.

    ``waypoints`` needs >= 2 points for waypoints/social; the walk starts at the first one
    unless ``start`` is given. A teleop slot is filled by a joining ``insetnav human``.
    """

    id: EntityId
    radius: Positive = 0.25
    mode: Literal["waypoints", "social", "teleop"] = "waypoints"
    speed: Positive = 0.5
    waypoints: list[XY] = []
    loop: bool = True
    start: XYYaw | None = None

    @model_validator(mode="after")
    def _enough_waypoints(self) -> HumanConfig:
        if self.mode != "teleop" and len(self.waypoints) < 2:
            raise ValueError(f"mode {self.mode!r} needs at least 2 waypoints")
        return self

    def initial_pose(self) -> tuple[float, float, float] | None:
        """``start``, else the first waypoint facing the second; None for a bare teleop slot."""
        if self.start is not None:
            return self.start
        if len(self.waypoints) >= 2:
            (x0, y0), (x1, y1) = self.waypoints[0], self.waypoints[1]
            return (x0, y0, math.atan2(y1 - y0, x1 - x0))
        return None


class GenerateConfig(_Config):
    """Robots placed by a generator instead of ``[[robots]]``; ids r1..rN.

    ``circle_swap``: on a circle of ``radius`` m about ``center`` (default: bounds centre).
    ``random``: uniform in bounds shrunk by ``margin`` m, ``min_separation`` m apart
    (default 4 robot radii) among starts and among goals, and as far from obstacles.
    """

    kind: Literal["circle_swap", "random"]
    n: Annotated[int, Field(ge=1, le=256)]
    radius: Positive | None = None
    center: XY | None = None
    min_separation: Positive | None = None
    margin: NonNeg = 0.3

    @model_validator(mode="after")
    def _radius_for_circle(self) -> GenerateConfig:
        if self.kind == "circle_swap" and self.radius is None:
            raise ValueError("circle_swap needs radius")
        return self


_NAME: Final = r"^[A-Za-z0-9_.-]{1,64}$"


class Scenario(_Config):
    """A whole run: world, sensing, robots, humans, and parameters for every process."""

    name: Annotated[str, Field(pattern=_NAME)]
    seed: Annotated[int, Field(ge=0)] = 0
    duration_s: Positive = 120.0
    lockstep: bool = False
    world: WorldConfig
    sensor: SensorConfig = SensorConfig()
    robot_defaults: RobotDefaults = RobotDefaults()
    agent: dict[str, Any] = {}
    sim: SimConfig = SimConfig()
    robots: list[RobotConfig] = []
    humans: list[HumanConfig] = []
    generate: GenerateConfig | None = None
    faults: FaultConfig = FaultConfig()

    @model_validator(mode="wrap")
    @classmethod
    def _expand_and_check(cls, data: Any, handler: ModelWrapValidatorHandler[Scenario]) -> Scenario:
        scenario = handler(data)
        if scenario.generate is not None:
            generated = _generate(scenario, scenario.generate)
            if not scenario.robots:
                scenario = scenario.model_copy(update={"robots": generated})
            elif scenario.robots != generated:  # a dumped, already expanded scenario is fine
                raise ValueError("[generate] and [[robots]] are exclusive")
        _check(scenario)
        return scenario

    def resolved_robots(self) -> list[RobotConfig]:
        """Every robot with its overrides filled from ``robot_defaults``."""
        return [r.resolved(self.robot_defaults) for r in self.robots]


def _generate(s: Scenario, g: GenerateConfig) -> list[RobotConfig]:
    xmin, ymin, xmax, ymax = s.world.bounds
    r = s.robot_defaults.radius
    center = g.center if g.center is not None else ((xmin + xmax) / 2, (ymin + ymax) / 2)
    if g.kind == "circle_swap":
        if g.radius is None:
            raise ValueError("[generate].radius: circle_swap needs radius")
        starts, goals = circle_swap_positions(g.n, g.radius, center)
    else:
        box = (xmin + g.margin, ymin + g.margin, xmax - g.margin, ymax - g.margin)
        if box[0] >= box[2] or box[1] >= box[3]:
            raise ValueError("[generate].margin leaves no room inside [world].bounds")
        sep = g.min_separation if g.min_separation is not None else 4.0 * r
        placed = random_positions(np.random.default_rng(s.seed), g.n, box, sep, sep,
                                  s.world.circles(), s.world.segments())
        if placed is None:
            raise ValueError(f"[generate]: cannot place {g.n} robots {sep} m apart in the room")
        starts, goals = placed
    return [
        RobotConfig(id=f"r{i + 1}", start=tuple(starts[i].tolist()), goal=tuple(goals[i].tolist()))
        for i in range(g.n)
    ]


def _check(s: Scenario) -> None:
    """Cross-field checks; ValueError messages carry their own key path."""
    ids = [r.id for r in s.robots] + [h.id for h in s.humans]
    dup = sorted({i for i in ids if ids.count(i) > 1})
    if dup:
        raise ValueError(f"duplicate ids across robots and humans: {', '.join(dup)}")
    xmin, ymin, xmax, ymax = s.world.bounds
    circles, segments = s.world.circles(), s.world.segments()
    robots = s.resolved_robots()
    for key in ("start", "goal"):
        pts = np.array([r.start[:2] if key == "start" else r.goal for r in robots]).reshape(-1, 2)
        rad = np.array([r.radius for r in robots], dtype=np.float64)
        inside = ((pts[:, 0] - rad >= xmin) & (pts[:, 0] + rad <= xmax)
                  & (pts[:, 1] - rad >= ymin) & (pts[:, 1] + rad <= ymax))
        clear = obstacle_clearance(pts, circles, segments) > rad
        for i in range(len(robots)):
            if not inside[i]:
                raise ValueError(f"robots[{i}].{key}: robot {robots[i].id} is outside the bounds")
            if not clear[i]:
                raise ValueError(f"robots[{i}].{key}: robot {robots[i].id} touches an obstacle")
            for j in range(i):
                if np.linalg.norm(pts[i] - pts[j]) < rad[i] + rad[j]:
                    raise ValueError(f"robots[{i}].{key}: robot {robots[i].id} overlaps "
                                     f"{robots[j].id}")
    for i, r in enumerate(robots):
        if s.sim.patrol and math.dist(r.start[:2], r.goal) <= r.goal_tolerance:
            raise ValueError(f"robots[{i}].goal: [sim].patrol needs start and goal of {r.id} "
                             "farther apart than its goal_tolerance")
    for i, h in enumerate(s.humans):
        if h.speed > s.sim.human_v_max:
            raise ValueError(f"humans[{i}].speed: {h.speed} exceeds [sim].human_v_max")
        for k, (x, y) in enumerate(h.waypoints):
            if not (xmin <= x <= xmax and ymin <= y <= ymax):
                raise ValueError(f"humans[{i}].waypoints[{k}]: outside the bounds")


_TABLES: Final = frozenset({"world", "sensor", "robot_defaults", "agent", "sim", "generate",
                            "faults"})
_TAGS: Final = frozenset({"circle", "segment"})


def _key_path(loc: tuple[int | str, ...]) -> str:
    out = ""
    for i, part in enumerate(loc):
        if isinstance(part, int) or (i == 0 and part in _TABLES):
            out += f"[{part}]"
        elif part in _TAGS and i > 0 and isinstance(loc[i - 1], int):
            continue  # pydantic's discriminated-union tag, not a key
        else:
            out += f".{part}" if out else part
    return out


def _problem(err: Mapping[str, Any]) -> str:
    kind = err["type"]
    if kind == "extra_forbidden":
        return "unknown key"
    if kind == "missing":
        return "missing required key"
    if kind == "value_error":
        return str(err["ctx"]["error"])
    return str(err["msg"])


def scenario_from_mapping(data: Mapping[str, Any], *, source: str = "<mapping>") -> Scenario:
    """Validate a parsed scenario (e.g. TOML tables) or raise :class:`ScenarioError`."""
    if not isinstance(data, Mapping):
        raise ScenarioError(source, "", f"expected a table, got {type(data).__name__}")
    try:
        return Scenario.model_validate(dict(data))
    except ValidationError as err:
        first = err.errors(include_url=False)[0]
        more = err.error_count() - 1
        problem = _problem(first) + (f" (and {more} more problems)" if more else "")
        raise ScenarioError(source, _key_path(tuple(first["loc"])), problem) from None


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file or raise :class:`ScenarioError`."""
    source = str(path)
    try:
        text = Path(path).read_bytes().decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(source, "", f"cannot read: {exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(source, "", f"TOML syntax error: {exc}") from None
    return scenario_from_mapping(data, source=source)


#: spacing (m) between neighbours along the circle of :func:`circle_swap_scenario`
SWAP_ARC_SPACING: Final = 1.0


def circle_swap_scenario(n: int, *, seed: int = 0) -> Scenario:
    """n robots on a circle swapping to antipodal goals, in a room sized to fit them.

    Circle radius ``R = max(2.0, n * 1.0 / (2 pi))`` m, i.e. at least 1 m of arc between
    neighbours, as in the ready ``swap8``/``swap16`` (at 0.6 m the swaps jam or take
    minutes: see deploy/docs/comparison.md); square room of half side ``R + 1`` m with
    walls; duration ``6 * 2R / 0.22 + 60`` s (six times the straight-line time at the
    TurtleBot3 top speed, plus a minute: the navigator slows near every waypoint).
    """
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= 256:
        raise ScenarioError("circle_swap_scenario", "n", f"expected 1..256 robots, got {n!r}")
    radius = max(2.0, n * SWAP_ARC_SPACING / (2.0 * math.pi))
    half = radius + 1.0
    data: dict[str, Any] = {
        "name": f"swap{n}",
        "seed": seed,
        "duration_s": float(math.ceil(6.0 * 2.0 * radius / 0.22 + 60.0)),
        "world": {"bounds": [-half, -half, half, half]},
        "generate": {"kind": "circle_swap", "n": n, "radius": radius},
    }
    return scenario_from_mapping(data, source="circle_swap_scenario")
