"""Message models: the data half of the wire contract (see :mod:`schemas.codec` for bytes).

Every message is a frozen pydantic v2 model with ``extra="forbid"`` and strict types (no
"1.0"-string-to-float coercion at the trust boundary), a ``TYPE_TAG`` and a
``SCHEMA_VERSION``, a ``stamp`` (s, finite, 0 <= stamp <= :data:`MAX_STAMP`; sim time or
sender wall time) and a ``frame_id``. Physical floats are finite unless a docstring says
otherwise. Units are SI, frames REP-103 (x forward, y left, yaw counter-clockwise from +x).

Array fields (:class:`F32Array`) hold read-only, C-contiguous, little-endian float32 1-D
arrays. They are converted with one vectorised numpy call, never element by element, and
their buffer is an immutable ``bytes`` object, so a message cannot change after validation.
Models compare with NaN == NaN at equal positions, so decode(encode(m)) == m holds for scans
with invalid (NaN) beams.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Annotated, Any, ClassVar, Final, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, GetCoreSchemaHandler, model_validator
from pydantic_core import PydanticCustomError, core_schema

__all__ = [
    "MAX_BEAMS",
    "MAX_BODIES",
    "MAX_STAMP",
    "MESSAGE_TYPES",
    "WIRE_FLOAT32",
    "WORLD_LIMIT_M",
    "AgentStatus",
    "BodyState",
    "Clock",
    "EStop",
    "F32Array",
    "Goal",
    "LaserScan",
    "Message",
    "MocapBody",
    "MocapFrame",
    "PlanInfo",
    "Pose2D",
    "ProcessStatus",
    "SimEvent",
    "Twist2D",
    "WorldState",
    "message_type",
]

#: most beams a LaserScan (and most directions a PlanInfo) may carry
MAX_BEAMS: Final = 4096
#: most bodies in a MocapFrame or WorldState
MAX_BODIES: Final = 1024
#: latest stamp (s) any message may carry: the int32 seconds of a ROS 2 Time (January 2038
#: as wall time), so every stamp also fits the ROS 2 bridge's headers, a Foxglove Timestamp
#: and an MCAP log time; a larger stamp is a corrupt clock, not a time
MAX_STAMP: Final = float(2**31 - 1)
#: largest |x| or |y| (m) a consumer takes for a place rather than garbage (no lab or
#: simulated world here is 10 km across); checked by the consumers, not by decoding
WORLD_LIMIT_M: Final = 1e4
#: dtype of every array field, and of its bytes on the wire
WIRE_FLOAT32: Final = np.dtype("<f4")

_ID_PATTERN: Final = r"^[A-Za-z0-9_-]{1,64}$"


def _immutable_buffer(arr: np.ndarray) -> bool:
    """True if ``arr``'s memory ultimately belongs to a ``bytes`` object (cannot change)."""
    base: object = arr
    while isinstance(base, np.ndarray):
        base = base.base
    if isinstance(base, memoryview):
        return base.readonly and isinstance(base.obj, bytes)
    return isinstance(base, bytes)


@dataclass(frozen=True)
class F32Array:
    """Pydantic marker for a 1-D float32 array field of at most ``max_len`` elements.

    Accepts an ndarray or a list/tuple of numbers. A read-only little-endian float32 array
    backed by ``bytes`` (what the decoder makes with ``np.frombuffer``) is kept as is, with
    no copy; anything else is copied once into such an array. ``finite`` rejects NaN/inf;
    ``nonneg`` rejects negative values.
    """

    max_len: int
    finite: bool = False
    nonneg: bool = False

    def __get_pydantic_core_schema__(
        self, source: Any, handler: GetCoreSchemaHandler
    ) -> core_schema.CoreSchema:
        return core_schema.no_info_plain_validator_function(
            self.validate,
            serialization=core_schema.plain_serializer_function_ser_schema(
                _array_to_list, when_used="json"
            ),
        )

    def validate(self, value: object) -> np.ndarray:
        """Return ``value`` as a read-only float32 array or raise a pydantic error."""
        if isinstance(value, np.ndarray):
            arr = value
        elif isinstance(value, (list, tuple)):
            arr = np.asarray(value)
        else:
            raise PydanticCustomError("array_type", "expected a numpy array or a list of numbers")
        if arr.dtype.kind not in "fiu":
            raise PydanticCustomError("array_type", "array must hold real numbers, not {kind}",
                                      {"kind": str(arr.dtype)})
        if arr.ndim != 1:
            raise PydanticCustomError("array_shape", "array must be 1-D, got shape {shape}",
                                      {"shape": str(arr.shape)})
        if arr.shape[0] > self.max_len:
            raise PydanticCustomError(
                "too_long", "array has {n} elements, at most {max_len} allowed",
                {"n": arr.shape[0], "max_len": self.max_len})
        if not (arr.dtype == WIRE_FLOAT32 and arr.flags.c_contiguous and _immutable_buffer(arr)):
            if arr.dtype == WIRE_FLOAT32:
                data = arr.tobytes()
            else:
                with np.errstate(over="ignore"):  # float64 beyond float32 range becomes +-inf
                    data = arr.astype(WIRE_FLOAT32, copy=False).tobytes()
            arr = np.frombuffer(data, dtype=WIRE_FLOAT32)
        # count_nonzero rather than .all()/.any(): every scan and plan passes here
        if self.finite and np.count_nonzero(np.isfinite(arr)) != arr.shape[0]:
            raise PydanticCustomError("array_finite", "array values must be finite")
        if self.nonneg and np.count_nonzero(arr < 0):
            raise PydanticCustomError("array_nonneg", "array values must be >= 0")
        return arr


def _array_to_list(arr: np.ndarray) -> list[float]:
    return [float(x) for x in arr.tolist()]


Stamp = Annotated[float, Field(ge=0.0, le=MAX_STAMP, allow_inf_nan=False)]
Finite = Annotated[float, Field(allow_inf_nan=False)]
NonNeg = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
Count = Annotated[int, Field(ge=0)]
FrameId = Annotated[str, Field(max_length=256)]
EntityId = Annotated[str, Field(pattern=_ID_PATTERN)]
Text = Annotated[str, Field(max_length=1024)]

_MODEL_CONFIG: Final = ConfigDict(frozen=True, extra="forbid", strict=True)


class Message(BaseModel):
    """Common base: a stamped, tagged, versioned, immutable message."""

    model_config = _MODEL_CONFIG

    TYPE_TAG: ClassVar[str] = ""
    SCHEMA_VERSION: ClassVar[int] = 1

    stamp: Stamp

    def __eq__(self, other: object) -> bool:
        # pydantic's default compares ndarrays with ==, which is ambiguous; NaN == NaN here.
        if type(other) is not type(self):
            return NotImplemented
        theirs = other.__dict__
        for name in type(self).model_fields:
            a, b = self.__dict__[name], theirs[name]
            if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
                if not (isinstance(a, np.ndarray) and isinstance(b, np.ndarray)
                        and a.shape == b.shape and np.array_equal(a, b, equal_nan=True)):
                    return False
            elif a != b:
                return False
        return True

    __hash__ = None  # type: ignore[assignment]  # array fields make hashing meaningless


class LaserScan(Message):
    """A planar LiDAR scan, field for field ``sensor_msgs/LaserScan`` without intensities.

    Angles in rad in ``frame_id`` (counter-clockwise, 0 = forward), times in s, ranges in m.
    ``stamp`` is the time of the NEWEST beam, the instant the sweep completes (when the scan
    exists). ``time_increment`` (s) is signed, so that either spin direction can be told:
    ``>= 0``, the beam times run with the beam order and beam b (0-based, of B) was measured
    at ``stamp - (B - 1 - b) * time_increment`` (the last beam is the newest; 0: every beam
    at the stamp); ``< 0``, they run against it (a LiDAR spinning clockwise under
    counter-clockwise angles) and beam b was measured at ``stamp - b * |time_increment|``
    (the first beam is the newest). ``scan_time`` is the period between scans. The stamp is
    so the newest instant the scan describes: the agent plans as of the stamp with the pose
    at the stamp, after de-skewing every beam (agent/deskew.py). ``sensor_msgs/LaserScan``
    stamps the FIRST beam (beam i at ``stamp + i * time_increment``, either sign); the ROS 2
    bridge converts (ours = ros + (B - 1) * max(time_increment, 0), the increment unchanged).
    ``ranges`` follows REP-117: ``+inf`` no return, ``-inf`` too close, NaN invalid; other
    values are kept as measured (even outside [range_min, range_max]). Consistency:
    ``len(ranges) - 1`` equals ``(angle_max - angle_min) / angle_increment`` within 1e-3 of a
    step, 1 <= len <= MAX_BEAMS, and the span is at most one turn plus one increment.
    """

    TYPE_TAG: ClassVar[str] = "insetnav/LaserScan"

    frame_id: FrameId = "base_scan"
    angle_min: Finite
    angle_max: Finite
    angle_increment: Positive
    time_increment: Finite  # s, signed (see above)
    scan_time: NonNeg
    range_min: NonNeg
    range_max: Finite
    ranges: Annotated[np.ndarray, F32Array(MAX_BEAMS)]

    @model_validator(mode="after")
    def _consistent(self) -> LaserScan:
        if self.range_max <= self.range_min:
            raise ValueError(f"range_max {self.range_max} must exceed range_min {self.range_min}")
        span = self.angle_max - self.angle_min
        if span < 0.0:
            raise ValueError("angle_max must be >= angle_min")
        if span > 2.0 * math.pi + self.angle_increment:
            raise ValueError(f"angular span {span:.6g} rad exceeds one turn plus one increment")
        n = self.ranges.shape[0]
        if n < 1:
            raise ValueError("ranges must not be empty")
        steps = span / self.angle_increment
        if abs(steps - (n - 1)) > 1e-3:
            raise ValueError(f"{n} ranges do not match the angles ({steps + 1:.4f} beams)")
        return self

    def angles(self) -> np.ndarray:
        """Beam angles (n,) float64 rad in ``frame_id``: angle_min + i * angle_increment."""
        return self.angle_min + self.angle_increment * np.arange(self.ranges.shape[0])


class Pose2D(Message):
    """Planar pose of a body in ``frame_id``: position (m), heading yaw (rad)."""

    TYPE_TAG: ClassVar[str] = "insetnav/Pose2D"

    frame_id: FrameId = "world"
    x: Finite
    y: Finite
    yaw: Finite

    def as_array(self) -> np.ndarray:
        """(3,) float64 ``[x, y, yaw]``."""
        return np.array([self.x, self.y, self.yaw], dtype=np.float64)


class Twist2D(Message):
    """Unicycle command in ``frame_id``: forward speed v (m/s), yaw rate omega (rad/s).

    ``answers_stamp`` is the stamp of the Pose2D this command answers (lockstep matching).
    ``plan_stamp`` is the stamp of the LaserScan whose plan this command executes, so a
    receiver can time a scan end to end (sim_world's scan answers); None when the sender has
    no plan of a scan to execute (no plan yet, holding, stopped, e-stopped, a person's
    command). ``stop_by`` (the scans' clock) is when the plan's certificate ends: the
    receiver keeps ``|v|`` within what it can brake from by then at its own deceleration
    limit and stands from then on, whatever the command says, so a command that arrives
    late or is not followed by another never drives the robot past its certificate; None:
    no deadline (a person's command, a stop). Version 3: version 2 had no ``stop_by``,
    version 1 no ``plan_stamp``.
    """

    TYPE_TAG: ClassVar[str] = "insetnav/Twist2D"
    # 2: plan_stamp added; 3: stop_by added. Every field is on the wire, so an older peer
    # would refuse the new key as "invalid"; the version makes the mismatch say what it is
    # (wrong_version) both ways, rather than a new decoder taking an old agent's commands
    # as having no deadline.
    SCHEMA_VERSION: ClassVar[int] = 3

    frame_id: FrameId = "base_link"
    v: Finite
    omega: Finite
    answers_stamp: Stamp | None = None
    plan_stamp: Stamp | None = None
    stop_by: Stamp | None = None


class Goal(Message):
    """Navigation target (m, ``frame_id``); arrived within ``tolerance`` m of it."""

    TYPE_TAG: ClassVar[str] = "insetnav/Goal"

    frame_id: FrameId = "world"
    x: Finite
    y: Finite
    tolerance: Positive = 0.05


class PlanInfo(Message):
    """One planning instance: the adopted waypoint W, invariant-set radius, D profile.

    ``stamp`` is the stamp of the scan it answers. ``directions`` (rad, scan frame) and
    ``D`` (m, the largest safe waypoint distance along each direction) have equal length.
    """

    TYPE_TAG: ClassVar[str] = "insetnav/PlanInfo"

    frame_id: FrameId = "world"
    seq: Count
    pose_x: Finite
    pose_y: Finite
    pose_yaw: Finite
    waypoint_x: Finite
    waypoint_y: Finite
    radius: NonNeg
    mode: Literal["forward", "reverse"]
    status: Literal["ok", "latched", "holding", "margin_relaxed", "stalled", "escape", "dodge"]
    directions: Annotated[np.ndarray, F32Array(MAX_BEAMS, finite=True)]
    D: Annotated[np.ndarray, F32Array(MAX_BEAMS, finite=True, nonneg=True)]
    compute_ms: NonNeg
    n_moving: Count = 0

    @model_validator(mode="after")
    def _same_length(self) -> PlanInfo:
        if self.directions.shape != self.D.shape:
            n_dir, n_d = self.directions.shape[0], self.D.shape[0]
            raise ValueError(f"{n_dir} directions but {n_d} D values")
        return self


#: counts by name or reason (status messages): at most 64 names of at most 64 characters
Counts = Annotated[dict[Annotated[str, Field(max_length=64)], Count], Field(max_length=64)]

AgentState = Literal["waiting", "navigating", "holding", "arrived", "stale", "estop"]


class AgentStatus(Message):
    """Periodic (1 Hz) health of one agent. Timings in ms, 0 when unknown.

    ``rejected`` counts dropped inputs by decode reason (or other agent-defined reasons).
    ``outside_disc_at_adoption``: plans whose disc the robot was already outside (by more
    than the margin allows) at its first pose after the plan: the margin did not cover
    the robot's motion since the scan. ``braking_commands``: commands slowed because their
    plan's certificate was running out (no new plan in time). ``stops_towards_people``:
    commands whose speed was set to 0 because they drove towards a person who could reach
    the robot within one certificate (0 for policies without that rule).
    """

    TYPE_TAG: ClassVar[str] = "insetnav/AgentStatus"

    frame_id: FrameId = "world"
    robot_id: EntityId
    state: AgentState
    goal_x: Finite | None
    goal_y: Finite | None
    distance_to_goal: NonNeg | None
    speed: NonNeg
    plans: Count
    compute_ms_median: NonNeg
    compute_ms_p99: NonNeg
    latency_ms_median: NonNeg
    latency_ms_p99: NonNeg
    deadline_misses: Count
    rejected: Counts
    outside_disc_at_adoption: Count = 0
    braking_commands: Count = 0
    stops_towards_people: Count = 0


class ProcessStatus(Message):
    """Periodic (1 Hz) health of a process that is not an agent (sim_world, mocap_bridge).

    ``process`` names it (``sim``, ``mocap``); ``uptime_s`` is wall time since it started.
    ``received`` counts accepted inputs by subscription name, ``rejected`` dropped ones as
    ``"<input>/<reason>"`` (decode reasons, or the process's own, e.g. ``cmd_vel/unknown_body``,
    ``frame/out_of_order``), ``published`` what it sent by output name. Counts are totals since
    start, so a reader sees rejections as increases.
    """

    TYPE_TAG: ClassVar[str] = "insetnav/ProcessStatus"

    frame_id: FrameId = "world"
    process: EntityId
    uptime_s: NonNeg
    received: Counts
    rejected: Counts
    published: Counts


class MocapBody(BaseModel):
    """One rigid body of a mocap frame (not a message): position (m), yaw (rad)."""

    model_config = _MODEL_CONFIG

    name: Annotated[str, Field(min_length=1, max_length=128)]
    x: Finite
    y: Finite
    z: Finite = 0.0
    yaw: Finite
    occluded: bool = False


class MocapFrame(Message):
    """All tracked bodies at one mocap instant."""

    TYPE_TAG: ClassVar[str] = "insetnav/MocapFrame"

    frame_id: FrameId = "world"
    frame_number: Count
    bodies: Annotated[list[MocapBody], Field(max_length=MAX_BODIES)]


class BodyState(BaseModel):
    """Ground-truth state of one simulated body (not a message), world frame.

    Position (m), yaw (rad), unicycle speeds v (m/s) and omega (rad/s), and the same motion
    as a world-frame velocity vx, vy (m/s); radius (m).
    """

    model_config = _MODEL_CONFIG

    id: EntityId
    kind: Literal["robot", "human"]
    x: Finite
    y: Finite
    yaw: Finite
    v: Finite
    omega: Finite
    vx: Finite
    vy: Finite
    radius: Positive


class WorldState(Message):
    """Snapshot of every body in the simulation at physics step ``step``."""

    TYPE_TAG: ClassVar[str] = "insetnav/WorldState"

    frame_id: FrameId = "world"
    step: Count
    bodies: Annotated[list[BodyState], Field(max_length=MAX_BODIES)]


class SimEvent(Message):
    """Something notable happened in the simulation.

    For ``collision``: ``a`` and ``b`` are the two ids (``b`` may name a wall or obstacle),
    ``value`` the relative speed (m/s). ``arrived``/``joined``/``left``: ``a`` is the body.
    ``deadlock``: ``a`` is the first robot of the group, ``detail`` every robot of it
    (comma-separated), ``value`` how long they have made no progress (s).
    """

    TYPE_TAG: ClassVar[str] = "insetnav/SimEvent"

    frame_id: FrameId = "world"
    kind: Literal["collision", "arrived", "joined", "left", "finished", "timeout", "deadlock"]
    a: Annotated[str, Field(max_length=128)]
    b: Annotated[str, Field(max_length=128)] | None = None
    value: Finite | None = None
    detail: Text = ""


class Clock(Message):
    """Simulation time tick; ``lockstep`` tells whether the world waits for agents."""

    TYPE_TAG: ClassVar[str] = "insetnav/Clock"

    frame_id: FrameId = "world"
    step: Count
    lockstep: bool


class EStop(Message):
    """Emergency stop, latched: robots stay stopped while ``engaged`` is true."""

    TYPE_TAG: ClassVar[str] = "insetnav/EStop"

    frame_id: FrameId = "world"
    engaged: bool
    reason: Text = ""


MESSAGE_TYPES: Final[tuple[type[Message], ...]] = (
    LaserScan, Pose2D, Twist2D, Goal, PlanInfo, AgentStatus, ProcessStatus,
    MocapFrame, WorldState, SimEvent, Clock, EStop,
)

_BY_TAG: Final[dict[str, type[Message]]] = {cls.TYPE_TAG: cls for cls in MESSAGE_TYPES}


def message_type(tag: str) -> type[Message] | None:
    """The message class with ``TYPE_TAG == tag``, or None."""
    return _BY_TAG.get(tag)
