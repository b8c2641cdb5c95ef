"""Vicon Tracker's UDP object stream: packets to :class:`~schemas.messages.MocapFrame`.

Packet layout (little-endian), one datagram per camera frame::

    u32 FrameNumber, u8 ItemsInBlock, then ItemsInBlock times:
    u8 ItemID (0 = object), u16 ItemDataSize (72), char[24] name (NUL padded),
    f64 x3 translation (mm, world), f64 x3 rotation (rad, Euler XYZ)

Rotation "Euler XYZ" is intrinsic X, then Y', then Z'': ``R = Rx(a) @ Ry(b) @ Rz(c)``.
Yaw is the heading of the body's x axis projected on the floor, ``atan2(R10, R00)``, so a
tilted robot still gets the right heading. An object Tracker cannot see is sent as all
zeros (or left out): it becomes an occluded body, never a pose at the origin.

:func:`parse_packet` is pure; :class:`ViconSource` owns the socket.
"""

from __future__ import annotations

import logging
import math
import socket
import struct
import time
from collections import Counter
from collections.abc import Callable
from typing import Final

from schemas.messages import MAX_BODIES, MocapBody, MocapFrame

from .errors import MocapError

__all__ = ["DEFAULT_PORT", "ITEM_SIZE", "MAX_PACKET_BYTES", "ViconPacketError", "ViconSource",
           "parse_packet", "yaw_from_euler_xyz"]

DEFAULT_PORT: Final = 51001
_HEADER: Final = struct.Struct("<IB")
_ITEM_HEADER: Final = struct.Struct("<BH")
_OBJECT: Final = struct.Struct("<24s6d")
#: ItemDataSize of an object item: name + 6 doubles
ITEM_SIZE: Final = _OBJECT.size
#: the largest packet a Tracker can send (255 object items); anything larger is refused
MAX_PACKET_BYTES: Final = _HEADER.size + 255 * (_ITEM_HEADER.size + ITEM_SIZE)
#: a frame number this far behind the last one means Tracker was restarted
RESTART_GAP: Final = 1000

_log = logging.getLogger("insetnav.mocap.vicon")


class ViconPacketError(MocapError):
    """A Tracker datagram that cannot be used; ``reason`` is what gets counted."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


def yaw_from_euler_xyz(a: float, b: float, c: float) -> float:
    """Heading (rad, (-pi, pi]) of the x axis of ``Rx(a) Ry(b) Rz(c)`` seen from above."""
    r00 = math.cos(b) * math.cos(c)
    r10 = math.cos(a) * math.sin(c) + math.sin(a) * math.sin(b) * math.cos(c)
    return math.atan2(r10, r00)


def _body(raw: bytes) -> MocapBody | None:
    name_bytes, x, y, z, a, b, c = _OBJECT.unpack(raw[:ITEM_SIZE])
    try:
        name = name_bytes.split(b"\0", 1)[0].decode("utf-8")
    except UnicodeDecodeError as err:
        raise ViconPacketError("bad_name", f"object name is not UTF-8: {err}") from None
    if not name:
        raise ViconPacketError("bad_name", "empty object name")
    values = (x, y, z, a, b, c)
    if not all(math.isfinite(v) for v in values):
        # a corrupt sample is as unusable as an occluded one
        return MocapBody(name=name, x=0.0, y=0.0, z=0.0, yaw=0.0, occluded=True)
    if all(v == 0.0 for v in values):
        return MocapBody(name=name, x=0.0, y=0.0, z=0.0, yaw=0.0, occluded=True)
    return MocapBody(name=name, x=x / 1000.0, y=y / 1000.0, z=z / 1000.0,
                     yaw=yaw_from_euler_xyz(a, b, c))


def parse_packet(data: bytes, stamp: float) -> MocapFrame:
    """One Tracker datagram as a frame stamped ``stamp`` (s); raise :class:`ViconPacketError`.

    Items other than objects (ItemID != 0) are skipped; an object item longer than 72 bytes
    has its extra bytes ignored (a newer Tracker may append fields), a shorter one is an
    error, as are a packet shorter than its items say, bytes after the last item and a
    packet longer than :data:`MAX_PACKET_BYTES`. A name seen twice keeps its first item.
    """
    if len(data) > MAX_PACKET_BYTES:
        raise ViconPacketError("oversized", f"{len(data)} bytes > {MAX_PACKET_BYTES}")
    if len(data) < _HEADER.size:
        raise ViconPacketError("truncated", f"{len(data)} bytes, header needs {_HEADER.size}")
    frame_number, n_items = _HEADER.unpack_from(data, 0)
    offset = _HEADER.size
    bodies: dict[str, MocapBody] = {}
    for index in range(n_items):
        if offset + _ITEM_HEADER.size > len(data):
            raise ViconPacketError("truncated", f"item {index} of {n_items} header missing")
        item_id, size = _ITEM_HEADER.unpack_from(data, offset)
        offset += _ITEM_HEADER.size
        if offset + size > len(data):
            raise ViconPacketError("truncated",
                                   f"item {index} needs {size} bytes, {len(data) - offset} left")
        raw = data[offset:offset + size]
        offset += size
        if item_id != 0:
            continue
        if size < ITEM_SIZE:
            raise ViconPacketError("bad_item_size", f"object item of {size} bytes < {ITEM_SIZE}")
        body = _body(raw)
        if body is not None and body.name not in bodies:
            bodies[body.name] = body
    if offset != len(data):
        raise ViconPacketError("trailing_bytes", f"{len(data) - offset} bytes after the items")
    if len(bodies) > MAX_BODIES:  # pragma: no cover - 255 items cannot exceed 1024
        raise ViconPacketError("too_many_bodies", f"{len(bodies)} bodies")
    return MocapFrame(stamp=stamp, frame_number=frame_number, bodies=list(bodies.values()))


class ViconSource:
    """Receives Tracker datagrams on ``host:port`` (UDP) and parses them.

    Frames are stamped with the receiving host's wall clock (the stream carries no time;
    keep the mocap PC and the Pis on one chrony server). A Tracker restart (frame numbers
    jumping back by more than :data:`RESTART_GAP`) continues the numbering instead of
    having every later frame dropped as out of order.
    """

    def __init__(self, host: str, port: int,
                 clock: Callable[[], float] = time.time) -> None:
        self._clock = clock
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._sock.bind((host, port))
        self.address = self._sock.getsockname()
        self._rejected: Counter[str] = Counter()
        self._offset = 0
        self._last_raw: int | None = None

    def _renumbered(self, frame: MocapFrame) -> MocapFrame:
        raw = frame.frame_number
        if self._last_raw is not None and raw + RESTART_GAP < self._last_raw:
            _log.warning("Tracker frame numbers restarted (%d after %d)", raw, self._last_raw)
            self._offset += self._last_raw + 1
        self._last_raw = raw
        if not self._offset:
            return frame
        return MocapFrame(stamp=frame.stamp, frame_number=self._offset + raw,
                          bodies=frame.bodies)

    def _read(self, timeout_s: float | None) -> bytes | None:
        self._sock.settimeout(timeout_s)
        try:
            # one byte more than the largest valid packet, so an oversized one shows as such
            return self._sock.recv(MAX_PACKET_BYTES + 1)
        except (TimeoutError, BlockingIOError):
            return None

    def poll(self, timeout_s: float) -> list[MocapFrame]:
        """Frames of every datagram waiting now, or of the first within ``timeout_s``."""
        frames: list[MocapFrame] = []
        data = self._read(timeout_s)
        while data is not None:
            try:
                frames.append(self._renumbered(parse_packet(data, self._clock())))
            except ViconPacketError as err:
                self._rejected[err.reason] += 1
                _log.debug("dropped a Tracker packet: %s", err)
            data = self._read(0.0)
        return frames

    @property
    def rejected(self) -> dict[str, int]:
        return dict(self._rejected)

    @property
    def finished(self) -> bool:
        return False

    def close(self) -> None:
        self._sock.close()
