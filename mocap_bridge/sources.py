"""Where mocap frames come from.

A source yields :class:`~schemas.messages.MocapFrame` objects in arrival order.
``sim`` reads ``NS/mocap/frame`` from sim_world; the Vicon UDP object stream and
replay of recorded frames implement the same :class:`FrameSource` protocol.
"""

from __future__ import annotations

from typing import Protocol

from schemas.bus import Bus, Inbox
from schemas.messages import MocapFrame

__all__ = ["FrameSource", "SimSource", "make_source"]


class FrameSource(Protocol):
    def poll(self, timeout_s: float) -> list[MocapFrame]:
        """Frames received since the last poll (oldest first); waits up to ``timeout_s``."""
        ...

    @property
    def rejected(self) -> dict[str, int]:
        """Frames the source could not decode, by reason."""
        ...


class SimSource:
    """Frames published by sim_world on ``NS/mocap/frame``; none are dropped while we keep up."""

    def __init__(self, bus: Bus) -> None:
        self._inbox = Inbox()
        bus.subscribe(self._inbox, bus.keys.mocap_frame(), MocapFrame, "frame", keep_every=256)

    def poll(self, timeout_s: float) -> list[MocapFrame]:
        self._inbox.wait(timeout_s)
        return [item.msg for item in self._inbox.drain() if isinstance(item.msg, MocapFrame)]

    @property
    def rejected(self) -> dict[str, int]:
        return dict(self._inbox.rejected)


def make_source(spec: str, bus: Bus) -> FrameSource:
    """``sim`` now; ``vicon-udp[:PORT]`` and ``replay:FILE`` come with the lab issue."""
    kind = spec.split(":", 1)[0]
    if kind == "sim":
        return SimSource(bus)
    raise ValueError(f"--source {spec!r}: unknown source (available: sim)")
