"""Where mocap frames come from.

A source yields :class:`~schemas.messages.MocapFrame` objects in arrival order.
``sim`` reads ``NS/mocap/frame`` from sim_world, ``vicon-udp[:[HOST:]PORT]`` receives
Vicon Tracker's UDP object stream (:mod:`mocap_bridge.vicon`) and ``replay:FILE``
plays recorded frames back (:mod:`mocap_bridge.replay`); all implement
:class:`FrameSource`.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from schemas.bus import Bus, Inbox
from schemas.messages import MocapFrame

from .errors import MocapError

__all__ = ["SOURCE_KINDS", "FrameSource", "SimSource", "SourceSpec", "make_source",
           "parse_source_spec"]

SOURCE_KINDS = ("sim", "vicon-udp[:[HOST:]PORT]", "replay:FILE")


class FrameSource(Protocol):
    def poll(self, timeout_s: float) -> list[MocapFrame]:
        """Frames received since the last poll (oldest first); waits up to ``timeout_s``."""
        ...

    @property
    def rejected(self) -> dict[str, int]:
        """Frames the source could not decode, by reason."""
        ...

    @property
    def finished(self) -> bool:
        """True when no frame will ever come again (the end of a replay)."""
        ...

    def close(self) -> None:
        """Release sockets or files."""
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

    @property
    def finished(self) -> bool:
        return False

    def close(self) -> None:
        """Nothing to release: the bus owns the subscription."""


@dataclass(frozen=True)
class SourceSpec:
    """A parsed ``--source``: kind, UDP address (vicon-udp) or file (replay)."""

    kind: str
    host: str = "0.0.0.0"
    port: int = 0
    path: Path | None = None


def parse_source_spec(spec: str) -> SourceSpec:
    """Validate ``--source`` without opening anything; raise :class:`MocapError`."""
    kind, _, rest = spec.partition(":")
    if kind == "sim" and not rest:
        return SourceSpec("sim")
    if kind == "vicon-udp":
        from .vicon import DEFAULT_PORT

        host, _, port_text = rest.rpartition(":") if rest else ("", "", str(DEFAULT_PORT))
        try:
            port = int(port_text)
        except ValueError:
            port = -1
        if not 0 < port < 65536:
            raise MocapError(f"--source {spec!r}: the port must be 1-65535")
        return SourceSpec("vicon-udp", host=host or "0.0.0.0", port=port)
    if kind == "replay" and rest:
        path = Path(rest)
        if not path.is_file():
            raise MocapError(f"--source {spec!r}: no such file {path}")
        return SourceSpec("replay", path=path)
    raise MocapError(f"--source {spec!r}: unknown source (available: {', '.join(SOURCE_KINDS)})")


def make_source(spec: str, bus: Bus, replay_speed: float = 1.0) -> FrameSource:
    """Open the source named by ``spec`` (see :func:`parse_source_spec`)."""
    parsed = parse_source_spec(spec)
    if parsed.kind == "sim":
        return SimSource(bus)
    if parsed.kind == "vicon-udp":
        from .vicon import ViconSource

        try:
            return ViconSource(parsed.host, parsed.port)
        except OSError as err:
            raise MocapError(f"--source {spec!r}: cannot listen: {err}") from err
    from .replay import ReplaySource, load_frames

    if parsed.path is None:
        raise MocapError(f"--source {spec!r}: replay needs a file")
    return ReplaySource(load_frames(parsed.path), speed=replay_speed)
