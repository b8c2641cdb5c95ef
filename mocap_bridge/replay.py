"""Replay of recorded mocap frames from CSV or MCAP, at recorded speed or as fast as possible.

CSV: one row per body and frame, with a header naming the columns. ``stamp`` (or ``t``),
``name`` (or ``id``), ``x``, ``y``, ``yaw`` are required; ``frame_number``, ``z`` and
``occluded`` (0/1, true/false) are optional. Rows with equal frame numbers (or, without
that column, equal stamps) form one frame, so sim_world's ``trajectories.csv`` replays too.

MCAP: every message on a topic ending in ``mocap/frame``; ``json`` message encoding holds
MocapFrame fields as JSON, any other encoding our msgpack wire format.

Frames keep their recorded stamps. :func:`load_frames` is pure (a path in, frames out);
:class:`ReplaySource` paces them with an injected monotonic clock.
"""

from __future__ import annotations

import csv
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Final

from pydantic import ValidationError

from schemas.codec import decode
from schemas.errors import DecodeError
from schemas.messages import MocapBody, MocapFrame

from .errors import MocapError

__all__ = ["ReplayError", "ReplaySource", "load_frames"]

_TRUE: Final = {"1", "true", "yes"}
_FALSE: Final = {"0", "false", "no", ""}


class ReplayError(MocapError):
    """A replay file that cannot be read; names the file and, for CSV, the line."""


def _column(header: list[str], *names: str, required: bool = True) -> int | None:
    for name in names:
        if name in header:
            return header.index(name)
    if required:
        raise ReplayError(f"missing column {' or '.join(names)!r} in header {header}")
    return None


def _csv_rows(path: Path) -> Iterator[tuple[int, float, int | None, MocapBody]]:
    with path.open(newline="") as f:
        reader = csv.reader(f)
        header = [h.strip() for h in next(reader, [])]
        if not header:
            raise ReplayError(f"{path}: empty file")
        i_stamp = _column(header, "stamp", "t")
        i_name = _column(header, "name", "id")
        i_x, i_y, i_yaw = (_column(header, c) for c in ("x", "y", "yaw"))
        i_frame = _column(header, "frame_number", required=False)
        i_z = _column(header, "z", required=False)
        i_occ = _column(header, "occluded", required=False)
        for row in reader:
            line = reader.line_num
            if not row:
                continue
            try:
                occluded_text = row[i_occ].strip().lower() if i_occ is not None else ""
                if occluded_text not in _TRUE | _FALSE:
                    raise ValueError(f"occluded must be 0/1 or true/false, got {occluded_text!r}")
                body = MocapBody(
                    name=row[i_name], x=float(row[i_x]), y=float(row[i_y]),  # type: ignore[index]
                    z=float(row[i_z]) if i_z is not None else 0.0,
                    yaw=float(row[i_yaw]), occluded=occluded_text in _TRUE)  # type: ignore[index]
                stamp = float(row[i_stamp])  # type: ignore[index]
                frame = int(row[i_frame]) if i_frame is not None else None
            except (ValueError, IndexError, ValidationError) as err:
                raise ReplayError(f"{path}:{line}: {err}") from None
            yield line, stamp, frame, body


def _load_csv(path: Path) -> list[MocapFrame]:
    # (group key, stamp, frame number or None, bodies); a group is one frame
    groups: list[tuple[float, float, int | None, list[MocapBody]]] = []
    for _line, stamp, number, body in _csv_rows(path):
        group = float(number) if number is not None else stamp
        if groups and groups[-1][0] == group:
            groups[-1][3].append(body)
        else:
            groups.append((group, stamp, number, [body]))
    frames: list[MocapFrame] = []
    for index, (_, stamp, number, bodies) in enumerate(groups, start=1):
        try:
            frames.append(MocapFrame(stamp=stamp, frame_number=index if number is None
                                     else number, bodies=bodies))
        except ValidationError as err:
            raise ReplayError(f"{path}: frame at t={stamp}: {err}") from None
    return frames


def _load_mcap(path: Path) -> list[MocapFrame]:
    try:
        from mcap.exceptions import McapError
        from mcap.reader import make_reader
    except ModuleNotFoundError as err:  # pragma: no cover - mcap is a dependency
        raise ReplayError(f"{path}: reading MCAP needs the 'mcap' package") from err
    frames: list[MocapFrame] = []
    try:
        with path.open("rb") as f:
            for _schema, channel, message in make_reader(f).iter_messages(log_time_order=True):
                if not channel.topic.rstrip("/").endswith("mocap/frame"):
                    continue
                if channel.message_encoding == "json":
                    frames.append(MocapFrame.model_validate_json(message.data, strict=False))
                else:
                    frames.append(decode(message.data, MocapFrame))
    except (McapError, DecodeError, ValidationError, ValueError) as err:
        raise ReplayError(f"{path}: {err}") from None
    return frames


def load_frames(path: Path) -> list[MocapFrame]:
    """Every frame of a recording, in file order (``.mcap`` by suffix, else CSV)."""
    if not path.is_file():
        raise ReplayError(f"{path}: no such file")
    return _load_mcap(path) if path.suffix.lower() == ".mcap" else _load_csv(path)


class ReplaySource:
    """Hands out recorded frames when they are due.

    ``speed`` 1.0 replays at recorded speed (frame k is due ``(stamp_k - stamp_0) / speed``
    after the first poll), 0 as fast as possible (everything due at once, in order).
    """

    def __init__(self, frames: list[MocapFrame], speed: float = 1.0,
                 clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        if not speed >= 0.0:
            raise ReplayError(f"replay speed must be >= 0, got {speed}")
        self._frames = frames
        self._speed = speed
        self._clock = clock
        self._sleep = sleep
        self._next = 0
        self._started: float | None = None

    def _due(self, frame: MocapFrame) -> float:
        if self._speed == 0.0 or self._started is None:
            return float("-inf")
        return self._started + (frame.stamp - self._frames[0].stamp) / self._speed

    def poll(self, timeout_s: float) -> list[MocapFrame]:
        if self._started is None:
            self._started = self._clock()
        if self.finished:
            return []
        wait = self._due(self._frames[self._next]) - self._clock()
        if wait > 0.0:
            self._sleep(min(wait, timeout_s))
        now = self._clock()
        out: list[MocapFrame] = []
        while self._next < len(self._frames) and self._due(self._frames[self._next]) <= now:
            out.append(self._frames[self._next])
            self._next += 1
        return out

    @property
    def rejected(self) -> dict[str, int]:
        return {}

    @property
    def finished(self) -> bool:
        return self._next >= len(self._frames)
