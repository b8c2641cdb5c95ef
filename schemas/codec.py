"""Bytes for messages: the wire contract.

Wire format (version 1, every message type)
-------------------------------------------
One msgpack map (msgpack spec 2.0 with the bin/str distinction), nothing before or after it:

* ``"t"``: str, the message's ``TYPE_TAG`` (e.g. ``"insetnav/LaserScan"``), first key;
* ``"v"``: int, the message's ``SCHEMA_VERSION``, second key;
* then every model field by name, in model field order (for LaserScan: ``stamp``,
  ``frame_id``, ``angle_min``, ...), all present, including defaults and ``None`` (nil).
  A top-level field whose name is a header key travels with a trailing underscore, so
  Twist2D's forward speed ``v`` is the wire key ``"v_"`` (``"v"`` is the schema version).

Values: floats are msgpack float64, ints msgpack ints, bools, str (UTF-8), nil for None.
Nested models (MocapBody, BodyState) are maps of their fields, in field order, without
``t``/``v``; lists are arrays; the ``rejected`` dict of AgentStatus is a map with keys sorted.
Numpy array fields (LaserScan.ranges, PlanInfo.directions, PlanInfo.D) are msgpack ``bin``
holding the raw little-endian IEEE-754 float32 values (4 bytes per element), never lists.

Encoding is deterministic: the same message always gives the same bytes. A payload is at
most :data:`MAX_PAYLOAD` bytes. Decoding is the trust boundary: it either returns a fully
validated message or raises :class:`~schemas.errors.DecodeError` with a ``reason``:
``size`` (payload or an array/list over its limit), ``malformed`` (not a single msgpack
map), ``wrong_type`` (``t`` is not the expected tag), ``wrong_version`` (``v`` differs), or
``invalid`` (fields fail validation: NaN pose, scan length vs angles, missing/extra field).
Arrays are decoded with ``np.frombuffer`` over the unpacked ``bin`` (one copy, by msgpack).
"""

from __future__ import annotations

from functools import cache
from typing import Any, Final, TypeVar

import msgpack
import numpy as np
from pydantic import BaseModel, ValidationError

from schemas.errors import DecodeError, SchemaError
from schemas.messages import WIRE_FLOAT32, F32Array, Message

__all__ = ["MAX_PAYLOAD", "decode", "encode", "peek_type"]

#: largest payload (bytes) encode produces and decode accepts
MAX_PAYLOAD: Final = 1 << 20

M = TypeVar("M", bound=Message)

#: header keys; a field with one of these names is sent as name + "_"
_HEADER: Final = frozenset({"t", "v"})

_UNPACK_ERRORS: Final = (msgpack.exceptions.UnpackException, ValueError, TypeError)


def _wire_name(name: str) -> str:
    return name + "_" if name in _HEADER else name


#: values msgpack takes as they are (checked first: most fields are scalars)
_SCALARS: Final = frozenset({float, int, str, bool, type(None)})


@cache
def _field_names(cls: type[BaseModel]) -> tuple[str, ...]:
    # pydantic builds ``model_fields`` anew on every access (~2 us); the fields of a class
    # never change, so encode looks them up once per class
    return tuple(cls.model_fields)


@cache
def _wire_fields(cls: type[Message]) -> tuple[tuple[str, str], ...]:
    """(wire key, field name) of every field of ``cls``, in field order."""
    return tuple((_wire_name(n), n) for n in cls.model_fields)


def _wire_value(value: object) -> object:
    if type(value) in _SCALARS:
        return value
    if isinstance(value, np.ndarray):
        return np.ascontiguousarray(value, dtype=WIRE_FLOAT32).tobytes()
    if isinstance(value, BaseModel):
        fields = value.__dict__
        return {name: _wire_value(fields[name]) for name in _field_names(type(value))}
    if isinstance(value, list):
        return [_wire_value(item) for item in value]
    if isinstance(value, dict):
        return {key: _wire_value(value[key]) for key in sorted(value)}
    return value


def encode(msg: Message) -> bytes:
    """Serialise ``msg`` to its wire bytes (format in the module docstring)."""
    wire: dict[str, object] = {"t": msg.TYPE_TAG, "v": msg.SCHEMA_VERSION}
    fields = msg.__dict__
    for wire_key, name in _wire_fields(type(msg)):
        wire[wire_key] = _wire_value(fields[name])
    data: bytes = msgpack.packb(wire, use_bin_type=True)
    if len(data) > MAX_PAYLOAD:
        raise SchemaError(f"{msg.TYPE_TAG} encodes to {len(data)} bytes > {MAX_PAYLOAD}")
    return data


@cache
def _renamed_fields(cls: type[Message]) -> tuple[tuple[str, str], ...]:
    """(wire key, field name) of the fields of ``cls`` whose wire key differs."""
    return tuple((_wire_name(n), n) for n in cls.model_fields if _wire_name(n) != n)


@cache
def _array_fields(cls: type[Message]) -> tuple[tuple[str, int], ...]:
    """(field name, max elements) of every F32Array field of ``cls``."""
    out = []
    for name, info in cls.model_fields.items():
        for meta in info.metadata:
            if isinstance(meta, F32Array):
                out.append((name, meta.max_len))
    return tuple(out)


def _short(err: ValidationError) -> str:
    first = err.errors(include_url=False)[0]
    loc = ".".join(str(part) for part in first["loc"]) or "<message>"
    more = f" (+{err.error_count() - 1} more)" if err.error_count() > 1 else ""
    return f"{loc}: {first['msg']}{more}"


def decode(data: bytes | bytearray | memoryview, expected: type[M]) -> M:
    """Parse and validate wire bytes as an ``expected`` message.

    Raises :class:`DecodeError` (and nothing else) when the payload is not a valid
    ``expected`` message; its ``reason`` says why.
    """
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise DecodeError("malformed", f"payload must be bytes, not {type(data).__name__}")
    size = data.nbytes if isinstance(data, memoryview) else len(data)
    if size > MAX_PAYLOAD:
        raise DecodeError("size", f"payload of {size} bytes exceeds {MAX_PAYLOAD}")
    try:
        obj = msgpack.unpackb(data, raw=False, strict_map_key=True, use_list=True)
    except _UNPACK_ERRORS as exc:
        raise DecodeError("malformed", f"not a msgpack value: {type(exc).__name__}") from None
    if not isinstance(obj, dict):
        raise DecodeError("malformed", f"top level is {type(obj).__name__}, not a map")
    tag = obj.pop("t", None)
    if tag != expected.TYPE_TAG:
        raise DecodeError("wrong_type", f"expected {expected.TYPE_TAG!r}, got {tag!r}")
    version = obj.pop("v", None)
    if type(version) is not int or version != expected.SCHEMA_VERSION:
        raise DecodeError(
            "wrong_version", f"{tag} version {version!r}, expected {expected.SCHEMA_VERSION}")
    for wire_key, name in _renamed_fields(expected):
        if wire_key in obj:
            obj[name] = obj.pop(wire_key)
    for name, max_len in _array_fields(expected):
        if name not in obj:
            continue  # reported as missing by validation
        raw = obj[name]
        if not isinstance(raw, bytes):
            raise DecodeError("invalid", f"{name}: array must be bin, not {type(raw).__name__}")
        if len(raw) > 4 * max_len:
            raise DecodeError("size", f"{name}: {len(raw) // 4} elements exceed {max_len}")
        if len(raw) % 4:
            raise DecodeError("invalid", f"{name}: {len(raw)} bytes is not whole float32s")
        obj[name] = np.frombuffer(raw, dtype=WIRE_FLOAT32)
    try:
        return expected.model_validate(obj)
    except ValidationError as err:
        too_long = any(e["type"] == "too_long" for e in err.errors(include_url=False))
        raise DecodeError("size" if too_long else "invalid", _short(err)) from None


def peek_type(data: bytes | bytearray | memoryview) -> str | None:
    """The ``t`` tag of a payload without decoding the rest; None if there is none."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        return None
    unpacker = msgpack.Unpacker(raw=False, strict_map_key=True, max_buffer_size=MAX_PAYLOAD)
    try:
        unpacker.feed(data)
        for _ in range(unpacker.read_map_header()):
            key: Any = unpacker.unpack()
            if key == "t":
                tag = unpacker.unpack()
                return tag if isinstance(tag, str) else None
            unpacker.skip()
    except (*_UNPACK_ERRORS, msgpack.exceptions.BufferFull):
        return None
    return None
