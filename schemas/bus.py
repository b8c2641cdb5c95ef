"""A small typed bus over zenoh: the only place where the codec and zenoh meet.

* :class:`TypedPublisher` puts a :class:`~schemas.messages.Message` on one key.
* :class:`Inbox` keeps the **newest** sample per key (like ``RingChannel(1)``) for
  any number of subscriptions and wakes one consumer thread on any of them.
  Zenoh callbacks only copy bytes into a slot; decoding, validation and the
  counting of rejects happen in the consumer thread, never in zenoh's.
* Latched keys (goals, e-stops) use zenoh-ext's advanced publisher with a
  cache and the advanced subscriber with history, so late joiners get the
  last value.
* Liveliness tokens and join/leave watching.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from collections import Counter, deque
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Generic, TypeVar

import zenoh
import zenoh.ext

from .codec import decode, encode
from .errors import DecodeError
from .keys import KeySpace
from .messages import Message

__all__ = [
    "Bus",
    "Inbox",
    "LivelinessEvent",
    "RateLimitedLog",
    "Received",
    "TypedPublisher",
    "open_bus",
]

M = TypeVar("M", bound=Message)
_log = logging.getLogger("insetnav.bus")


class RateLimitedLog:
    """Log a message at most once per ``interval_s`` for each reason."""

    def __init__(self, logger: logging.Logger, interval_s: float = 5.0) -> None:
        self._logger = logger
        self._interval = interval_s
        self._last: dict[str, float] = {}
        self._suppressed: Counter[str] = Counter()

    def warning(self, reason: str, message: str) -> None:
        now = time.monotonic()
        last = self._last.get(reason)
        if last is not None and now - last < self._interval:
            self._suppressed[reason] += 1
            return
        extra = self._suppressed.pop(reason, 0)
        suffix = f" ({extra} more since last report)" if extra else ""
        self._last[reason] = now
        self._logger.warning("%s%s", message, suffix)


class TypedPublisher(Generic[M]):
    """Publishes messages of one type on one key."""

    def __init__(self, handle: Any, key: str, model: type[M]) -> None:
        self._handle = handle
        self.key = key
        self.model = model

    def put(self, msg: M) -> None:
        if not isinstance(msg, self.model):
            raise TypeError(f"{self.key} carries {self.model.__name__}, got {type(msg).__name__}")
        self._handle.put(encode(msg))

    @property
    def matching(self) -> bool:
        """Whether any subscriber matches this key now (zenoh's matching status, which a
        client learns from its router): a message nobody reads need not be built."""
        return bool(self._handle.matching_status.matching)

    def undeclare(self) -> None:
        self._handle.undeclare()


@dataclass(frozen=True)
class Received:
    """One newest sample taken from an :class:`Inbox`: a message or the reason it was rejected."""

    name: str
    key: str
    msg: Message | None
    error: DecodeError | None


@dataclass
class _Slot:
    name: str
    model: type[Message]
    payload: bytes | None = None
    seq: int = 0
    backlog: deque[tuple[int, bytes]] | None = None   # only for keep-every subscriptions


class Inbox:
    """Newest-only mailboxes for several subscriptions, drained by one consumer thread.

    A slot exists per *actual* key, so a wildcard subscription
    (``NS/robot/*/cmd_vel``) keeps the newest sample of every robot.
    ``rejected`` counts decode failures as ``"<name>/<reason>"``.
    """

    def __init__(self, log_interval_s: float = 5.0) -> None:
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._slots: dict[str, _Slot] = {}
        self._routes: dict[str, tuple[str, type[Message]]] = {}
        self._seq = 0
        self._unread = 0  # samples filed since the last drain
        self._want = 1  # wake the consumer once this many are unread
        self.rejected: Counter[str] = Counter()
        self.received: Counter[str] = Counter()
        self._log = RateLimitedLog(_log, log_interval_s)

    def _callback(self, name: str, model: type[Message],
                  keep_every: int = 0) -> Callable[[zenoh.Sample], None]:
        def on_sample(sample: zenoh.Sample) -> None:
            if sample.kind != zenoh.SampleKind.PUT:
                return
            key = str(sample.key_expr)
            payload = sample.payload.to_bytes()
            with self._lock:
                slot = self._slots.get(key)
                if slot is None:
                    backlog = deque(maxlen=keep_every) if keep_every else None
                    slot = self._slots[key] = _Slot(name, model, backlog=backlog)
                self._seq += 1
                if slot.backlog is not None:
                    slot.backlog.append((self._seq, payload))
                else:
                    slot.payload = payload
                    slot.seq = self._seq
                self._unread += 1
                wake = self._unread >= self._want
            if wake:
                self._wake.set()

        return on_sample

    def _decode(self, name: str, key: str, model: type[Message], payload: bytes) -> Received:
        try:
            msg = decode(payload, model)
        except DecodeError as err:
            reason = f"{name}/{err.reason}"
            self.rejected[reason] += 1
            self._log.warning(reason, f"rejected {key}: {err}")
            return Received(name, key, None, err)
        self.received[name] += 1
        return Received(name, key, msg, None)

    def wait(self, timeout_s: float | None, at_least: int = 1) -> bool:
        """Block until a new sample arrived (True) or the timeout passed (False).

        ``at_least=N``: until N samples are unread (or :meth:`notify`), for a consumer that
        knows how many answers it waits for: one wake-up instead of N."""
        with self._lock:
            if at_least > 1 and self._unread >= at_least:
                return True
            self._want = max(1, at_least)
        try:
            woke = self._wake.wait(timeout_s)
        finally:
            with self._lock:
                self._want = 1
        self._wake.clear()
        return woke

    def notify(self) -> None:
        """Wake the consumer (e.g. from a timer or a liveliness callback)."""
        self._wake.set()

    def drain(self) -> list[Received]:
        """Decode and return the newest unseen sample of every key, oldest arrival first."""
        with self._lock:
            taken: list[tuple[int, str, str, type[Message], bytes]] = []
            for key, slot in self._slots.items():
                if slot.backlog:
                    taken.extend((seq, key, slot.name, slot.model, data)
                                 for seq, data in slot.backlog)
                    slot.backlog.clear()
                elif slot.payload is not None:
                    taken.append((slot.seq, key, slot.name, slot.model, slot.payload))
                    slot.payload = None
            self._unread = 0
        taken.sort(key=lambda item: item[0])
        return [self._decode(name, key, model, payload)
                for _, key, name, model, payload in taken]


@dataclass(frozen=True)
class LivelinessEvent:
    key: str
    alive: bool


class Bus:
    """Typed publish/subscribe over one zenoh session; owns what it declares."""

    def __init__(self, session: zenoh.Session, keys: KeySpace, *,
                 inline_callbacks: bool = False) -> None:
        """``inline_callbacks``: file samples from zenoh's network thread instead of a Python
        thread per subscriber (see :meth:`subscribe`). That network thread then waits for
        this process's GIL for every sample, and while it waits it reads nothing, so a busy
        process that takes many samples (sim_world: every robot's commands) would hold up
        the router's queue to it and, since control traffic blocks rather than drops, the
        senders behind it: only an agent (~105 samples/s, ordered inputs) uses it, and never
        a router's session, whose network threads forward everyone's traffic."""
        self.session = session
        self.keys = keys
        self.inline_callbacks = inline_callbacks
        self._declared: list[Any] = []

    # -- publishing -------------------------------------------------------------------
    def publisher(self, key: str, model: type[M], *, express: bool = False,
                  drop_when_congested: bool = False) -> TypedPublisher[M]:
        """A typed publisher. Control traffic (scans, poses, commands, plans) blocks rather
        than being dropped under congestion: lockstep matches every answer, and a dropped
        command leaves a robot on its previous one until the timeout. Observation streams
        (state, clock, status) pass ``drop_when_congested=True``."""
        congestion = (zenoh.CongestionControl.DROP if drop_when_congested
                      else zenoh.CongestionControl.BLOCK)
        handle = self.session.declare_publisher(
            key, congestion_control=congestion, express=express,
            priority=zenoh.Priority.REAL_TIME if express else zenoh.Priority.DATA,
        )
        self._declared.append(handle)
        return TypedPublisher(handle, key, model)

    def latched_publisher(self, key: str, model: type[M]) -> TypedPublisher[M]:
        """A publisher whose last sample late joiners receive (advanced pub, cache of 1)."""
        handle = zenoh.ext.declare_advanced_publisher(
            self.session, key, cache=zenoh.ext.CacheConfig(1), publisher_detection=True,
        )
        self._declared.append(handle)
        return TypedPublisher(handle, key, model)

    # -- subscribing ------------------------------------------------------------------
    def subscribe(self, inbox: Inbox, key: str, model: type[Message], name: str,
                  *, latched: bool = False, keep_every: int = 0) -> None:
        """Route the newest samples of ``key`` (may be a wildcard) into ``inbox``.

        ``keep_every=N`` keeps up to N unread samples per key instead of the newest
        only (events, plans for statistics); older ones are dropped past N.
        """
        # Inline callbacks run in zenoh's network thread, not in zenoh-python's default
        # Python thread per subscriber: samples that arrive on one link in one order then
        # enter the inbox in that order whatever their key (lockstep relies on it:
        # sim_world.node.SimNode._deliver_lockstep), and each costs one thread wake-up less.
        # The callback only files the bytes, so the network thread is not held for long.
        callback = inbox._callback(name, model, keep_every)
        if latched:
            handle = zenoh.ext.declare_advanced_subscriber(
                self.session, key, callback,
                history=zenoh.ext.HistoryConfig(detect_late_publishers=True, max_samples=1),
            )
        else:
            handle = self.session.declare_subscriber(
                key, zenoh.handlers.Callback(callback, indirect=not self.inline_callbacks))
        self._declared.append(handle)

    # -- liveliness -------------------------------------------------------------------
    def liveliness_token(self, key: str) -> None:
        self._declared.append(self.session.liveliness().declare_token(key))

    def watch_liveliness(self, key_expr: str,
                         on_event: Callable[[LivelinessEvent], None]) -> None:
        """Call ``on_event`` (from a zenoh thread: keep it cheap) on every join and leave."""

        def callback(sample: zenoh.Sample) -> None:
            on_event(LivelinessEvent(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

        handle = self.session.liveliness().declare_subscriber(key_expr, callback, history=True)
        self._declared.append(handle)

    def alive(self, key_expr: str, timeout_s: float = 1.0) -> list[str]:
        """Keys of the liveliness tokens alive now."""
        replies = self.session.liveliness().get(key_expr, timeout=timeout_s)
        return [str(reply.ok.key_expr) for reply in replies if reply.ok is not None]

    def close(self) -> None:
        """Undeclare everything, newest first (advanced subscribers must go before close)."""
        while self._declared:
            handle = self._declared.pop()
            try:
                handle.undeclare()
            except zenoh.ZError as err:  # already gone with a closing session
                _log.debug("undeclare failed: %s", err)


@contextmanager
def open_bus(config: zenoh.Config, keys: KeySpace, *,
             inline_callbacks: bool = False) -> Iterator[Bus]:
    """Open a session and a bus on it; both are closed on exit. ``inline_callbacks``
    (:class:`Bus`; never on a router's session) is for a process that needs its inputs in
    link order and takes few of them: an agent."""
    inline = inline_callbacks and json.loads(config.get_json("mode") or "null") != "router"
    with zenoh.open(config) as session:
        bus = Bus(session, keys, inline_callbacks=inline)
        try:
            yield bus
        finally:
            bus.close()
