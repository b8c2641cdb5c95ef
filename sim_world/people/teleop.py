"""What a teleoperated human does, without any I/O: keys to commands, and script playback.

* :class:`KeyTeleop`: terminal keys in the habit of ROS ``teleop_twist_keyboard``: a drive key
  latches a direction until another one (or space) replaces it; speed keys scale it.
* :func:`parse_script`: a script file's text, either timed commands (``t v omega`` per line,
  held from t until the next line; t in s since joining) or waypoints (``waypoint x y
  [speed]`` per line, walked in order, then stop). ``#`` starts a comment.
* :func:`script_command`: the command a script gives at time t and pose.
* :func:`spawn_request` / :func:`read_spawn_request`: the join request a human process
  answers the sim's query on ``NS/human/ID/spawn`` with (a WorldState holding one BodyState).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

from schemas.angles import wrap_angle
from schemas.keys import KeySpace
from schemas.messages import BodyState, WorldState
from sim_world.errors import WorldConfigError

__all__ = [
    "ARRIVE_M",
    "DEFAULT_HUMAN_RADIUS_M",
    "FREE_SPAWN_FRAME",
    "HELP",
    "KeyTeleop",
    "Script",
    "TeleopState",
    "parse_script",
    "read_spawn_request",
    "script_command",
    "spawn_key",
    "spawn_request",
    "split_keys",
]

#: frame_id of a spawn request that leaves the pose to the sim
FREE_SPAWN_FRAME = "free_spawn"
#: m: radius of a joining person who sent no spawn request
DEFAULT_HUMAN_RADIUS_M = 0.25
#: m: a scripted waypoint counts as reached within this distance
ARRIVE_M = 0.1
#: rad/s per rad of heading error: how hard a scripted walker turns toward its waypoint
_TURN_GAIN = 3.0

HELP = ("w/up forward  s/down back  a/left turn left  d/right turn right  space/k stop  "
        "+/- speed  ]/[ turn rate  q quit")

# direction (forward, turn) latched by each drive key; escape sequences are the arrows
_DRIVE: dict[str, tuple[float, float]] = {
    "w": (1.0, 0.0), "\x1b[A": (1.0, 0.0),
    "s": (-1.0, 0.0), "\x1b[B": (-1.0, 0.0),
    "a": (0.0, 1.0), "\x1b[D": (0.0, 1.0),
    "d": (0.0, -1.0), "\x1b[C": (0.0, -1.0),
    " ": (0.0, 0.0), "k": (0.0, 0.0),
}
_SPEED_STEP = 1.1  # x per key press, as teleop_twist_keyboard


@dataclass(frozen=True)
class TeleopState:
    """The latched direction (forward in {-1, 0, 1}, turn in {-1, 0, 1}), the speed m/s and
    turn rate rad/s it is scaled by, and whether the user asked to quit."""

    forward: float = 0.0
    turn: float = 0.0
    speed: float = 0.5
    turn_rate: float = 1.0
    quit: bool = False

    @property
    def command(self) -> tuple[float, float]:
        """(v m/s, omega rad/s)."""
        return self.forward * self.speed, self.turn * self.turn_rate

    def status(self, human_id: str) -> str:
        v, w = self.command
        return (f"{human_id}: v {v:+.2f} m/s  omega {w:+.2f} rad/s  "
                f"(speed {self.speed:.2f} m/s, turn {self.turn_rate:.2f} rad/s)")


@dataclass(frozen=True)
class KeyTeleop:
    """Key handling with limits: speed in (0, v_max] m/s, turn rate in (0, w_max] rad/s."""

    v_max: float
    w_max: float

    def __post_init__(self) -> None:
        for name, val in (("v_max", self.v_max), ("w_max", self.w_max)):
            if not (math.isfinite(val) and val > 0.0):
                raise WorldConfigError(f"teleop {name} must be > 0, got {val}")

    def initial(self, speed: float = 0.5, turn_rate: float = 1.0) -> TeleopState:
        return TeleopState(speed=min(speed, self.v_max), turn_rate=min(turn_rate, self.w_max))

    def press(self, state: TeleopState, key: str) -> TeleopState:
        """The state after one key (a single character or an arrow's escape sequence)."""
        if key in ("q", "Q", "\x03", "\x04"):  # q, Ctrl-C, Ctrl-D
            return replace(state, forward=0.0, turn=0.0, quit=True)
        if key in _DRIVE:
            forward, turn = _DRIVE[key]
            return replace(state, forward=forward, turn=turn)
        if key in ("+", "="):
            return replace(state, speed=min(self.v_max, state.speed * _SPEED_STEP))
        if key == "-":
            return replace(state, speed=state.speed / _SPEED_STEP)
        if key == "]":
            return replace(state, turn_rate=min(self.w_max, state.turn_rate * _SPEED_STEP))
        if key == "[":
            return replace(state, turn_rate=state.turn_rate / _SPEED_STEP)
        return state  # anything else is ignored, as teleop_twist_keyboard does


def spawn_key(keys: KeySpace, human_id: str) -> str:
    """``NS/human/ID/spawn``: the human's queryable answering the sim's spawn request."""
    return keys.human_cmd_vel(human_id).rsplit("/", 1)[0] + "/spawn"


def spawn_request(human_id: str, radius: float,
                  spawn: tuple[float, float, float] | None) -> WorldState:
    """The spawn request (pose m, m, rad and radius m of one human); without a pose it is
    tagged :data:`FREE_SPAWN_FRAME` and the sim picks a free spot."""
    x, y, yaw = spawn if spawn is not None else (0.0, 0.0, 0.0)
    body = BodyState(id=human_id, kind="human", x=x, y=y, yaw=yaw, v=0.0, omega=0.0, vx=0.0,
                     vy=0.0, radius=radius)
    return WorldState(stamp=0.0, frame_id="world" if spawn is not None else FREE_SPAWN_FRAME,
                      step=0, bodies=[body])


def read_spawn_request(request: WorldState, human_id: str
                       ) -> tuple[tuple[float, float, float] | None, float]:
    """(pose or None for a free spot, radius m) of a spawn request for ``human_id``."""
    if len(request.bodies) != 1 or request.bodies[0].id != human_id:
        raise WorldConfigError(f"a spawn request must describe human {human_id!r} alone")
    body = request.bodies[0]
    pose = None if request.frame_id == FREE_SPAWN_FRAME else (body.x, body.y, body.yaw)
    return pose, body.radius


def split_keys(data: str) -> list[str]:
    """Split terminal input into keys: arrow escape sequences stay whole."""
    keys, i = [], 0
    while i < len(data):
        if data.startswith("\x1b[", i) and i + 2 < len(data):
            keys.append(data[i:i + 3])
            i += 3
        else:
            keys.append(data[i])
            i += 1
    return keys


@dataclass(frozen=True)
class Script:
    """Either ``timed`` rows (t s, v m/s, omega rad/s), sorted by t, or ``waypoints`` rows
    (x m, y m, speed m/s)."""

    timed: tuple[tuple[float, float, float], ...] = ()
    waypoints: tuple[tuple[float, float, float], ...] = field(default=())


def parse_script(text: str, source: str = "<script>", default_speed: float = 0.8) -> Script:
    """Parse a script file's text; raises WorldConfigError naming the line on any problem."""
    timed: list[tuple[float, float, float]] = []
    wps: list[tuple[float, float, float]] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].strip()
        if not line:
            continue
        words = line.split()
        where = f"{source}:{number}"
        try:
            if words[0] in ("waypoint", "wp"):
                if len(words) not in (3, 4):
                    raise WorldConfigError(f"{where}: expected 'waypoint x y [speed]'")
                x, y = float(words[1]), float(words[2])
                speed = float(words[3]) if len(words) == 4 else default_speed
                row = (x, y, speed)
                if speed <= 0.0:
                    raise WorldConfigError(f"{where}: waypoint speed must be > 0")
                wps.append(row)
            else:
                if len(words) != 3:
                    raise WorldConfigError(f"{where}: expected 't v omega'")
                row = (float(words[0]), float(words[1]), float(words[2]))
                if row[0] < 0.0 or (timed and row[0] < timed[-1][0]):
                    raise WorldConfigError(f"{where}: times must be >= 0 and non-decreasing")
                timed.append(row)
        except ValueError:
            raise WorldConfigError(f"{where}: not a number in {line!r}") from None
        if not all(math.isfinite(v) for v in row):
            raise WorldConfigError(f"{where}: values must be finite")
    if timed and wps:
        raise WorldConfigError(f"{source}: mixes timed commands and waypoints; use one kind")
    if not (timed or wps):
        raise WorldConfigError(f"{source}: no commands")
    return Script(timed=tuple(timed), waypoints=tuple(wps))


def script_command(script: Script, t: float, pose: tuple[float, float, float] | None,
                   index: int) -> tuple[float, float, int, bool]:
    """(v m/s, omega rad/s, next waypoint index, done) at t s since joining.

    Timed: the last row with time <= t (nothing yet: stand); done after the last row's time.
    Waypoints: turn toward ``waypoints[index]`` and walk at its speed, slowed while facing
    away (v scaled by the cosine of the heading error, never backward); needs ``pose``
    (x m, y m, yaw rad), else stands; done once the last waypoint is reached.
    """
    if script.timed:
        rows = [r for r in script.timed if r[0] <= t]
        if not rows:
            return 0.0, 0.0, index, False
        _, v, w = rows[-1]
        return v, w, index, t >= script.timed[-1][0]
    wps = script.waypoints
    if index >= len(wps) or pose is None:
        return 0.0, 0.0, index, index >= len(wps)
    x, y, yaw = pose
    gx, gy, speed = wps[index]
    if math.hypot(gx - x, gy - y) <= ARRIVE_M:
        return script_command(script, t, pose, index + 1)
    err = math.atan2(gy - y, gx - x) - yaw
    err = wrap_angle(err)
    return speed * max(0.0, math.cos(err)), _TURN_GAIN * err, index, False
