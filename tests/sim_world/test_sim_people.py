"""People's join/leave protocol against a scripted link: a lost router never removes a person.

The bus is a stand-in that answers the three zenoh calls :class:`sim_world.people.membership.People`
makes (the session's routers, a liveliness lookup, the spawn query); the world is real.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pytest

from schemas.bus import LivelinessEvent
from schemas.keys import KeySpace
from schemas.messages import SimEvent
from schemas.scenario import circle_swap_scenario
from sim_world.build import world_from_scenario
from sim_world.people.membership import LEAVE_CONFIRM_S, RECONNECT_GRACE_S, Liveness, People


class _Inbox:
    def notify(self) -> None:
        pass


@dataclass
class _Info:
    linked: bool = True

    def routers_zid(self) -> list[str]:
        return ["router"] if self.linked else []

    def peers_zid(self) -> list[str]:
        return []


@dataclass
class _Session:
    info: _Info = field(default_factory=_Info)

    def get(self, _key: str, timeout: float) -> list[object]:
        return []  # no spawn queryable: the sim picks a free spot


@dataclass
class _Bus:
    keys: KeySpace
    session: _Session = field(default_factory=_Session)
    tokens: set[str] = field(default_factory=set)

    def alive(self, key_expr: str, timeout_s: float = 1.0) -> list[str]:
        # a lookup needs a route: without a router nobody answers
        if not self.session.info.linked:
            return []
        return [key_expr] if key_expr in self.tokens else []


@dataclass
class _Events:
    sent: list[SimEvent] = field(default_factory=list)

    def put(self, msg: SimEvent) -> None:
        self.sent.append(msg)


class _Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _people() -> tuple[People, _Bus, Liveness, _Events, _Clock]:
    keys = KeySpace("tp")
    scenario = circle_swap_scenario(2, seed=1)
    world = world_from_scenario(scenario, np.random.default_rng(0))
    bus = _Bus(keys)
    live = Liveness(keys, _Inbox())  # type: ignore[arg-type]
    events = _Events()
    clock = _Clock()
    people = People(bus, scenario, world, live, events, clock)  # type: ignore[arg-type]
    return people, bus, live, events, clock


def _token(bus: _Bus, live: Liveness, human_id: str, alive: bool) -> None:
    key = bus.keys.alive("human", human_id)
    (bus.tokens.add if alive else bus.tokens.discard)(key)
    live.on_event(LivelinessEvent(key, alive))


def _run(people: People, clock: _Clock, seconds: float, dt: float = 0.01) -> None:
    end = clock.t + seconds
    while clock.t < end:
        clock.t += dt
        people.sync()


def test_a_leave_reported_before_the_link_looks_lost_does_not_remove_the_person() -> None:
    # the failure seen in CI: zenoh reported the token's end while the session still listed
    # the router; the old rule removed h1 at once and re-added it when the token came back
    people, bus, live, events, clock = _people()
    _token(bus, live, "h1", True)
    people.sync()
    assert [e.kind for e in events.sent] == ["joined"]
    pose = people.world.snapshot().poses[people.world.ids.index("h1")].copy()
    _token(bus, live, "h1", False)  # the router died: the end comes first ...
    people.sync()
    bus.session.info.linked = False  # ... the lost link shows right after
    _run(people, clock, 3.0)
    bus.session.info.linked = True  # the router is back; h1 reconnects 0.8 s later
    _run(people, clock, 0.8)
    _token(bus, live, "h1", True)
    _run(people, clock, 2 * RECONNECT_GRACE_S)
    assert [e.kind for e in events.sent] == ["joined"]
    assert "h1" in people.world.ids
    assert people.world.snapshot().poses[people.world.ids.index("h1")] == \
        pytest.approx(pose)


def test_a_person_who_quits_is_removed_once_after_the_confirmation_time() -> None:
    people, bus, live, events, clock = _people()
    _token(bus, live, "h1", True)
    people.sync()
    _token(bus, live, "h1", False)
    people.sync()
    _run(people, clock, LEAVE_CONFIRM_S - 0.05)
    assert "h1" in people.world.ids  # not yet: the end could be a lost link
    _run(people, clock, 0.1)
    assert "h1" not in people.world.ids
    _run(people, clock, 1.0)
    assert [e.kind for e in events.sent] == ["joined", "left"]


def test_a_person_who_quits_during_an_outage_is_removed_after_the_grace() -> None:
    people, bus, live, events, clock = _people()
    for hid in ("h1", "h2"):
        _token(bus, live, hid, True)
    people.sync()
    bus.session.info.linked = False
    for hid in ("h1", "h2"):
        _token(bus, live, hid, False)
    _run(people, clock, 2.0)
    bus.tokens.add(bus.keys.alive("human", "h1"))  # h1's process lives on; h2 quit
    bus.session.info.linked = True
    _run(people, clock, 0.5)
    live.on_event(LivelinessEvent(bus.keys.alive("human", "h1"), True))
    _run(people, clock, RECONNECT_GRACE_S - 0.7)
    assert {"h1", "h2"} <= set(people.world.ids)  # the people still have time to return
    _run(people, clock, 0.5)
    assert "h2" not in people.world.ids and "h1" in people.world.ids
    assert [(e.kind, e.a) for e in events.sent] == [
        ("joined", "h1"), ("joined", "h2"), ("left", "h2")]
