"""``insetnav human --id ID``: a teleoperated person joins a running session.

Join protocol (sim_world's side is in :mod:`sim_world.node`):

1. Refuse before declaring anything visible if the id is taken: a liveliness token
   ``NS/alive/*/ID`` (an agent or another human) or a body ``ID`` in the sim state.
2. Declare a queryable on ``NS/human/ID/spawn`` answering the spawn request (a WorldState
   with one BodyState: pose and radius; frame_id ``free_spawn`` lets the sim choose a free
   spot near the edge), then the token ``NS/alive/human/ID``.
3. Wait for the sim's SimEvent ``joined`` (or ``left`` with a ``refused:`` detail).
4. Publish ``NS/human/ID/cmd_vel`` at a steady rate until q, a signal, or the end of the
   script (``--leave-when-done``). Quitting or being killed drops the token: the sim removes
   the body.

Script times are seconds since joining on the sim clock (``NS/sim/clock``, so a lockstep run
that is faster than real time replays the same walk), or on the wall clock with no sim clock.
"""

from __future__ import annotations

import argparse
import logging
import math
import os
import select
import signal
import sys
import termios
import threading
import time
import tty
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import zenoh

from schemas.bus import Bus, Inbox, RateLimitedLog, open_bus
from schemas.codec import encode
from schemas.connect import add_connect_args, options_from_args, zenoh_config
from schemas.errors import SchemaError, UsageError
from schemas.keys import KeySpace, validate_id
from schemas.lifecycle import stop_on_signals
from schemas.messages import Clock, SimEvent, Twist2D, WorldState
from sim_world.build import HUMAN_W_MAX
from sim_world.errors import SimError
from sim_world.people.teleop import (
    HELP,
    KeyTeleop,
    Script,
    parse_script,
    script_command,
    spawn_key,
    spawn_request,
    split_keys,
)

__all__ = ["main", "register", "run"]

_log = logging.getLogger("insetnav.human")

#: m/s: the teleop speed cap shown to the user; the sim enforces its own human_v_max
_V_MAX = 1.2


class _Human:
    """The process's view of the session: sim clock, own pose, events about itself."""

    def __init__(self, bus: Bus, human_id: str) -> None:
        self.bus = bus
        self.id = human_id
        self.inbox = Inbox()
        keys = bus.keys
        bus.subscribe(self.inbox, keys.sim_state(), WorldState, "state")
        bus.subscribe(self.inbox, keys.sim_clock(), Clock, "clock")
        bus.subscribe(self.inbox, keys.sim_events(), SimEvent, "events", keep_every=256)
        self.sim_t: float | None = None
        self.pose: tuple[float, float, float] | None = None
        self.bodies: dict[str, str] = {}  # id -> kind, from the newest sim state
        self.joined_at: float | None = None
        self.refused: str | None = None
        self.left = False
        self._log = RateLimitedLog(_log, 5.0)

    def _advance(self, stamp: float) -> bool:
        """Sim time only moves forward: a clock or state stamped before it is refused
        (a stale or forged message would rewind the script)."""
        if self.sim_t is not None and stamp < self.sim_t:
            self.inbox.rejected["clock/went_back"] += 1
            self._log.warning("clock/went_back", f"rejected clock/went_back: {stamp:.3f} s "
                              f"after {self.sim_t:.3f} s")
            return False
        self.sim_t = stamp
        return True

    def poll(self, timeout_s: float) -> None:
        self.inbox.wait(timeout_s)
        for item in self.inbox.drain():
            msg = item.msg
            if isinstance(msg, (Clock, WorldState)) and not self._advance(msg.stamp):
                continue
            if isinstance(msg, WorldState):
                self.bodies = {b.id: b.kind for b in msg.bodies}
                mine = [b for b in msg.bodies if b.id == self.id and b.kind == "human"]
                self.pose = (mine[0].x, mine[0].y, mine[0].yaw) if mine else self.pose
            elif isinstance(msg, SimEvent) and msg.a == self.id:
                if msg.kind == "joined" and self.joined_at is None:
                    self.joined_at = msg.stamp
                elif msg.kind == "left" and msg.detail.startswith("refused"):
                    self.refused = msg.detail
                elif msg.kind == "left":
                    self.left = True


def _taken(bus: Bus, human: _Human, wait_s: float) -> str | None:
    """Why this process cannot join (id taken, no sim within ``wait_s``), or None."""
    keys = bus.keys
    deadline = time.monotonic() + wait_s
    while not bus.alive(keys.alive("sim", "*")):
        if time.monotonic() >= deadline:
            return f"no sim_world is running in namespace {keys.ns!r}"
        human.poll(0.2)
    owners = [keys.parse_alive(k) for k in bus.alive(keys.alive_all())]
    roles = sorted({o[0] for o in owners if o is not None and o[1] == human.id})
    if roles:
        return (f"id {human.id!r} is already taken by a running {' and '.join(roles)}; "
                "choose another --id")
    state_deadline = time.monotonic() + 2.0
    while not human.bodies and time.monotonic() < state_deadline:
        human.poll(0.1)
    if human.id in human.bodies:
        return (f"id {human.id!r} is already a {human.bodies[human.id]} in the world; "
                "choose another --id")
    return None


def _answer_spawn(queryable: zenoh.Queryable, request: WorldState) -> None:
    """Answer pending spawn queries (non-blocking; replies from this thread, not a callback)."""
    while True:
        query = queryable.try_recv()
        if query is None:
            return
        query.reply(query.key_expr, encode(request))


@contextmanager
def _terminal(fd: int) -> Iterator[None]:
    """cbreak mode without echo on ``fd``; restored on exit, on SIGINT/SIGTERM/SIGHUP too."""
    saved = termios.tcgetattr(fd)
    restored = threading.Event()

    def restore() -> None:
        if not restored.is_set():
            restored.set()
            termios.tcsetattr(fd, termios.TCSADRAIN, saved)

    previous = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM,
                                                       signal.SIGHUP)}

    def on_signal(sig: int, frame: object) -> None:
        restore()  # at once: the loop may take a tick to notice the stop
        handler = previous.get(sig)
        if callable(handler):
            handler(sig, frame)

    for sig in previous:
        signal.signal(sig, on_signal)
    try:
        tty.setcbreak(fd)
        yield
    finally:
        restore()
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def main(config: zenoh.Config, keys: KeySpace, human_id: str, radius: float,
         spawn: tuple[float, float, float] | None, script: Script | None, *,
         rate_hz: float, wait_s: float, leave_when_done: bool, stop: threading.Event) -> int:
    with open_bus(config, keys) as bus:
        human = _Human(bus, human_id)
        problem = _taken(bus, human, wait_s)
        if problem is not None:
            print(f"insetnav human: {problem}", file=sys.stderr)
            return 1
        request = spawn_request(human_id, radius, spawn)
        queryable = bus.session.declare_queryable(spawn_key(keys, human_id))
        try:
            bus.liveliness_token(keys.alive("human", human_id))
            deadline = time.monotonic() + wait_s
            while (human.joined_at is None and human.refused is None and not stop.is_set()
                   and time.monotonic() < deadline):
                _answer_spawn(queryable, request)
                human.poll(0.02)
            if human.refused is not None:
                print(f"insetnav human: sim_world {human.refused}", file=sys.stderr)
                return 1
            if human.joined_at is None:
                if not stop.is_set():
                    print(f"insetnav human: sim_world did not confirm the join within "
                          f"{wait_s} s", file=sys.stderr)
                return 1
            _log.info("%s joined at sim t=%.2f", human_id, human.joined_at)
            pub = bus.publisher(keys.human_cmd_vel(human_id), Twist2D, express=True)
            drive = _keyboard_loop if script is None else _script_loop
            code = drive(bus, human, pub, script, rate_hz, leave_when_done, stop)
            pub.put(Twist2D(stamp=human.sim_t or 0.0, v=0.0, omega=0.0))
            return code
        finally:
            queryable.undeclare()


def _script_loop(bus: Bus, human: _Human, pub, script: Script | None, rate_hz: float,
                 leave_when_done: bool, stop: threading.Event) -> int:
    if script is None:
        raise SimError("script loop without a script")
    wall0 = time.monotonic()
    joined = human.joined_at or 0.0
    index = 0
    while not stop.is_set() and not human.left:
        t = (human.sim_t - joined) if human.sim_t is not None else time.monotonic() - wall0
        v, omega, index, done = script_command(script, t, human.pose, index)
        pub.put(Twist2D(stamp=human.sim_t or 0.0, v=v, omega=omega))
        if done and leave_when_done:
            return 0
        human.poll(1.0 / rate_hz)
    return 0


def _keyboard_loop(bus: Bus, human: _Human, pub, script: Script | None, rate_hz: float,
                   leave_when_done: bool, stop: threading.Event) -> int:
    fd = sys.stdin.fileno()
    teleop = KeyTeleop(v_max=_V_MAX, w_max=HUMAN_W_MAX)
    state = teleop.initial()
    out = sys.stdout
    out.write(f"{HELP}\r\n")
    with _terminal(fd):
        shown = ""
        period = 1.0 / rate_hz
        next_put = time.monotonic()
        while not stop.is_set() and not state.quit and not human.left:
            ready, _, _ = select.select([fd], [], [], max(0.0, next_put - time.monotonic()))
            if ready:
                data = os.read(fd, 64).decode(errors="ignore")
                if not data:  # end of input: the terminal went away
                    break
                for key in split_keys(data):
                    state = teleop.press(state, key)
            if time.monotonic() >= next_put:
                v, omega = state.command
                pub.put(Twist2D(stamp=human.sim_t or 0.0, v=v, omega=omega))
                human.poll(0.0)
                next_put += period
            line = state.status(human.id)
            if line != shown:
                out.write(f"\r\x1b[K{line}")
                out.flush()
                shown = line
        out.write("\r\n")
        out.flush()
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("human", help="join a running session as a teleoperated person")
    parser.add_argument("--id", required=True, help="the person's id (must not be taken)")
    parser.add_argument("--spawn", type=float, nargs=3, metavar=("X", "Y", "YAW"),
                        help="spawn pose (m, m, rad); default: a free spot near the edge")
    parser.add_argument("--radius", type=float, default=0.25, help="body radius (m)")
    how = parser.add_mutually_exclusive_group(required=True)
    how.add_argument("--keyboard", action="store_true", help="drive from this terminal")
    how.add_argument("--script", type=Path, metavar="FILE",
                     help="timed commands ('t v omega' lines) or 'waypoint x y [speed]' lines")
    parser.add_argument("--rate", type=float, default=20.0, help="command rate (Hz)")
    parser.add_argument("--wait", type=float, default=10.0,
                        help="how long to wait for the sim to confirm the join (s)")
    parser.add_argument("--leave-when-done", action="store_true",
                        help="with --script: leave the world when the script ends")
    parser.add_argument("--log-level", default="WARNING")
    add_connect_args(parser)
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=args.log_level, format="%(asctime)s %(name)s %(message)s")
    try:
        human_id = validate_id(args.id)
        options = options_from_args(args)
        keys = KeySpace(options.namespace)
    except SchemaError as err:
        raise UsageError(str(err)) from err
    spawn = tuple(args.spawn) if args.spawn is not None else None
    if spawn is not None and not all(math.isfinite(v) for v in spawn):
        raise UsageError("--spawn needs 3 finite numbers")
    for name, value in (("--radius", args.radius), ("--rate", args.rate),
                        ("--wait", args.wait)):
        if not (math.isfinite(value) and value > 0.0):
            raise UsageError(f"{name} must be > 0")
    script = None
    if args.script is not None:
        try:
            script = parse_script(args.script.read_text(), str(args.script))
        except (OSError, SimError) as err:
            raise UsageError(str(err)) from err
    elif not sys.stdin.isatty():
        raise UsageError("--keyboard needs a terminal on stdin")
    stop = threading.Event()
    stop_on_signals(stop)
    signal.signal(signal.SIGHUP, lambda *_: stop.set())
    return main(zenoh_config(options), keys, human_id, args.radius, spawn, script,
                rate_hz=args.rate, wait_s=args.wait, leave_when_done=args.leave_when_done,
                stop=stop)
