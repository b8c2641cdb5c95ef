"""People joining and leaving a running session (teleoperated or scripted humans).

A liveliness token ``NS/alive/human/ID`` appearing adds a human body at the pose its
process answers on ``NS/human/ID/spawn`` (else the scenario's teleop slot, else a free
spot near the edge); the token going away (quit or killed) removes it. An id already
used by a body or a live agent is refused (SimEvent ``left`` with a ``refused:``
detail), never added twice. Zenoh's liveliness callback only records events; the sim's
loop acts on them through :meth:`People.sync`.

A sim that loses its router sees every token go at once: that says nothing about the
people, so their bodies stay (standing, by the command timeout). A leave is therefore never
decided on the spot: it waits :data:`LEAVE_CONFIRM_S` (zenoh reports a token's end from the
same link loss that it reports the router's, in either order, so a leave that arrives just
before the link looks lost must not be taken at its word), and then until the sim has been
linked to a router without a break for :data:`RECONNECT_GRACE_S`, so that the people had
that long to reconnect too; a token back in time is the same person, in place, never
removed and re-added (which would teleport them). Only then is the token looked up once
more, and the body removed if it is still gone.

Events (``joined``, ``left``) are published once, when decided, and are not replayed: a
subscriber that is not linked at that moment misses them. ``NS/sim/state`` always lists
who is in the world now.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections import deque
from collections.abc import Callable

import numpy as np

from schemas.bus import Bus, Inbox, LivelinessEvent, TypedPublisher
from schemas.codec import decode
from schemas.errors import DecodeError
from schemas.keys import KeySpace
from schemas.messages import SimEvent, WorldState
from schemas.scenario import HumanConfig, Scenario
from sim_world.build import HUMAN_W_MAX
from sim_world.errors import SimError
from sim_world.people.teleop import DEFAULT_HUMAN_RADIUS_M, read_spawn_request, spawn_key
from sim_world.world import BodySpec, World

__all__ = ["LEAVE_CONFIRM_S", "RECONNECT_GRACE_S", "Liveness", "People"]

_log = logging.getLogger("insetnav.sim")

#: s a person's process has, after the sim's router is back, to be seen again (clients
#: retry every 1 s at most, see schemas.connect.RETRY)
RECONNECT_GRACE_S = 3.0
#: s a token's end waits before it is believed (a lost link shows within milliseconds)
LEAVE_CONFIRM_S = 0.5
#: s between two looks at the sim's links while a leave is pending (a zenoh call each)
_LINK_POLL_S = 0.1


class Liveness:
    """Agents alive now, and human joins/leaves in arrival order, from zenoh's liveliness
    callback (which only records them: the loop acts on them)."""

    def __init__(self, keys: KeySpace, inbox: Inbox) -> None:
        self._keys = keys
        self._inbox = inbox
        self._lock = threading.Lock()
        self.agents: set[str] = set()
        self._human_events: deque[tuple[str, bool]] = deque()

    def on_event(self, event: LivelinessEvent) -> None:
        parsed = self._keys.parse_alive(event.key)
        if parsed is None or parsed[0] not in ("agent", "human"):
            return
        with self._lock:
            if parsed[0] == "agent":
                (self.agents.add if event.alive else self.agents.discard)(parsed[1])
            else:
                self._human_events.append((parsed[1], event.alive))
        self._inbox.notify()

    def snapshot(self) -> set[str]:
        with self._lock:
            return set(self.agents)

    def take_human_events(self) -> list[tuple[str, bool]]:
        with self._lock:
            out = list(self._human_events)
            self._human_events.clear()
        return out


class People:
    """The teleoperated humans of one sim: who joined, and the join/leave protocol."""

    def __init__(self, bus: Bus, scenario: Scenario, world: World, live: Liveness,
                 event_pub: TypedPublisher[SimEvent],
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.bus = bus
        self.keys = bus.keys
        self.scenario = scenario
        self.world = world
        self.live = live
        self.event_pub = event_pub
        self.robot_ids = [r.id for r in scenario.robots]
        self.joined: set[str] = set()
        self._slots: dict[str, HumanConfig] = {h.id: h for h in scenario.humans
                                               if h.mode == "teleop"}
        self._spawn_rng = np.random.default_rng([scenario.seed, 7])  # joins don't shift noise
        self._clock = clock
        # when the sim's link to a router came (back); -inf: opened linked, never lost
        self._linked_since: float | None = -math.inf
        self._link_polled_at = -math.inf
        #: the leaves not decided yet: human id -> when its token's end was seen (s)
        self._pending_leaves: dict[str, float] = {}

    def sync(self) -> None:
        """Act on the joins and leaves seen since the last call (from the sim's loop)."""
        now = self._clock()
        for human_id, alive in self.live.take_human_events():
            if alive and human_id in self._pending_leaves:
                del self._pending_leaves[human_id]
                _log.info("human %s is back after a lost connection", human_id)
            elif alive:
                self._join(human_id)
            elif human_id in self.joined:
                self._pending_leaves.setdefault(human_id, now)
        if not self._pending_leaves:
            return
        linked_for = self._linked_for(now)
        if linked_for < RECONNECT_GRACE_S:
            return
        for human_id, seen_at in sorted(self._pending_leaves.items()):
            if now - seen_at >= LEAVE_CONFIRM_S:
                del self._pending_leaves[human_id]
                self._leave_if_gone(human_id)

    def _linked_for(self, now: float) -> float:
        """s the sim has been linked to a router (or peers) without a break seen; 0 if not
        linked now. Looked at every :data:`_LINK_POLL_S` at most: it is a zenoh call."""
        if now - self._link_polled_at >= _LINK_POLL_S:
            self._link_polled_at = now
            info = self.bus.session.info
            if not (list(info.routers_zid()) or list(info.peers_zid())):
                self._linked_since = None
            elif self._linked_since is None:
                self._linked_since = now
        return 0.0 if self._linked_since is None else now - self._linked_since

    def _leave_if_gone(self, human_id: str) -> None:
        # the check covers a refused duplicate's token going while the first stays
        if self.bus.alive(self.keys.alive("human", human_id)):
            return
        self.world.remove_body(human_id)
        self.joined.discard(human_id)
        _log.info("human %s left", human_id)
        self.event_pub.put(SimEvent(stamp=self.world.t, kind="left", a=human_id))

    def _refuse(self, human_id: str, why: str) -> None:
        _log.warning("refused human %s: %s", human_id, why)
        self.event_pub.put(SimEvent(stamp=self.world.t, kind="left", a=human_id,
                                    detail=f"refused: {why}"))

    def _join(self, human_id: str) -> None:
        if human_id in self.joined:
            _log.warning("a second token for human %s: ignored", human_id)
            return
        if human_id in self.world.ids:
            kind = self.world.spec(human_id).kind
            self._refuse(human_id, f"id {human_id!r} is already a {kind} in the world")
            return
        if human_id in self.live.snapshot() or human_id in self.robot_ids:
            self._refuse(human_id, f"id {human_id!r} is a robot of this session")
            return
        try:
            pose, radius = self._spawn_request(human_id)
            if pose is None:
                pose = self.world.free_spawn(radius, self._spawn_rng)
            self.world.add_body(BodySpec(human_id, "human", radius, pose,
                                         v_max=self.scenario.sim.human_v_max,
                                         w_max=HUMAN_W_MAX))
        except (SimError, DecodeError) as err:
            self._refuse(human_id, str(err))
            return
        self.joined.add(human_id)
        x, y, yaw = pose
        _log.info("human %s joined at (%.2f, %.2f, %.2f)", human_id, x, y, yaw)
        self.event_pub.put(SimEvent(stamp=self.world.t, kind="joined", a=human_id,
                                    detail=f"at ({x:.3f}, {y:.3f}, {yaw:.3f}) r={radius}"))

    def _spawn_request(self, human_id: str) -> tuple[tuple[float, float, float] | None, float]:
        """(pose or None for a free spot, radius m) from the human's queryable, else the
        scenario's teleop slot, else defaults."""
        slot = self._slots.get(human_id)
        pose = slot.initial_pose() if slot is not None else None
        radius = slot.radius if slot is not None else DEFAULT_HUMAN_RADIUS_M
        for reply in self.bus.session.get(spawn_key(self.keys, human_id), timeout=1.0):
            if reply.ok is not None:
                asked, radius = read_spawn_request(
                    decode(reply.ok.payload.to_bytes(), WorldState), human_id)
                return (asked if asked is not None else pose), radius
        return pose, radius
