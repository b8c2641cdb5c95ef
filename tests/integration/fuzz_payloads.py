"""Hypothesis strategies of bad payloads for one key, and helpers to drive a running process.

A payload strategy yields ``(bytes, reason)``: the bytes to put on the key and the reason the
receiving process is expected to count (``malformed``, ``invalid``, ... from our own decoder,
run here as the oracle, or a process's semantic reason such as ``out_of_range``). Examples
are drawn once per test with a fixed seed (:func:`draw`) and sent to the one running
process, never one process per example.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import msgpack
from hypothesis import HealthCheck, Phase, given, seed, settings
from hypothesis import strategies as st

from schemas.codec import MAX_PAYLOAD, decode, encode
from schemas.errors import DecodeError
from schemas.messages import MAX_BEAMS, MAX_STAMP, Message

__all__ = ["bad_numbers", "decode_reason", "draw", "extreme", "garbage", "rejection_lines",
           "wire", "with_fields"]

Payload = tuple[bytes, str]

#: numbers no field of any message may hold, and finite ones no sane world holds
bad_numbers = st.sampled_from([math.nan, math.inf, -math.inf, -1.0, -1e300, 1e300,
                               MAX_STAMP * 1.5, 1e12, -5e-324])


def wire(msg: Message) -> dict:
    """The wire map of ``msg`` (what ``encode`` packs)."""
    return msgpack.unpackb(encode(msg), raw=False)


def pack(obj: object) -> bytes:
    return msgpack.packb(obj, use_bin_type=True)


def decode_reason(data: bytes, model: type[Message]) -> str | None:
    """Why our decoder refuses ``data`` as ``model`` (None: it decodes)."""
    try:
        decode(data, model)
    except DecodeError as err:
        return err.reason
    return None


_scalars = (st.none() | st.booleans() | st.integers(-(2**63), 2**64 - 1) | st.floats()
            | st.text(max_size=12) | st.binary(max_size=12))
_values = st.recursive(_scalars, lambda inner: st.lists(inner, max_size=4)
                       | st.dictionaries(st.text(max_size=6), inner, max_size=4), max_leaves=8)


def garbage(valid: Message, other: Message) -> st.SearchStrategy[Payload]:
    """Payloads that fail decoding as ``type(valid)``, with the reason decoding gives.

    Random bytes, truncations of a valid encoding, oversized payloads and arrays, msgpack of
    the wrong shape, a valid map with one field replaced (wrong type, NaN, inf, negative,
    absurd, or a stamp beyond MAX_STAMP), missing and extra fields, the wrong type tag
    (``other``, a valid message of another type) and wrong schema versions.
    """
    model = type(valid)
    good = encode(valid)
    fields = [k for k in wire(valid) if k not in ("t", "v")]
    tag = model.TYPE_TAG

    def replaced(field: str, value: object) -> bytes:
        return pack({**wire(valid), field: value})

    def without(field: str) -> bytes:
        m = wire(valid)
        del m[field]
        return pack(m)

    raw = st.one_of(
        st.binary(max_size=300),
        st.integers(0, len(good) - 1).map(lambda k: good[:k]),
        st.just(good + b"\x00"),
        st.just(b"\x00" * (MAX_PAYLOAD + 1)),
        st.just(pack({"t": tag, "v": 1, "pad": b"\x00" * MAX_PAYLOAD})),
        _values.map(pack),
        st.dictionaries(st.text(max_size=8), _values, max_size=6).map(
            lambda d: pack({"t": tag, "v": 1, **d})),
        st.tuples(st.sampled_from(fields), _values | bad_numbers).map(lambda fv: replaced(*fv)),
        st.tuples(st.sampled_from(fields), bad_numbers).map(lambda fv: replaced(*fv)),
        st.just(replaced("stamp", MAX_STAMP * 10)),
        st.sampled_from(fields).map(without),
        st.just(pack({**wire(valid), "extra": 1})),
        st.just(encode(other)),
        st.sampled_from([0, model.SCHEMA_VERSION - 1, model.SCHEMA_VERSION + 1, 99, -1, "1",
                         1.0, None, True]).map(lambda v: pack({**wire(valid), "v": v})),
    )
    if any(isinstance(v, bytes) for v in wire(valid).values()):
        arrays = [k for k, v in wire(valid).items() if isinstance(v, bytes)]
        raw = raw | st.one_of(
            st.tuples(st.sampled_from(arrays), st.integers(0, 64)).map(
                lambda an: replaced(an[0], b"\x00\x00\x80\x7f" * an[1])),  # +inf, wrong length
            st.sampled_from(arrays).map(lambda a: replaced(a, b"\x00" * (4 * MAX_BEAMS + 4))),
            st.sampled_from(arrays).map(lambda a: replaced(a, b"\x00" * 7)),
            st.sampled_from(arrays).map(lambda a: replaced(a, [1.0, 2.0])),
        )
    tagged = raw.map(lambda data: (data, decode_reason(data, model)))
    return tagged.filter(lambda p: p[1] is not None)  # type: ignore[return-value]


def with_fields(valid: Message, changes: st.SearchStrategy[dict[str, object]],
                reason: str) -> st.SearchStrategy[Payload]:
    """Messages that decode (valid shape) but that the process must refuse as ``reason``."""
    model = type(valid)

    def build(change: dict[str, object]) -> Payload | None:
        try:
            msg = model.model_validate({**valid.__dict__, **change})
        except ValueError:
            return None
        return encode(msg), reason

    return changes.map(build).filter(lambda p: p is not None)  # type: ignore[return-value]


def extreme(valid: Message) -> st.SearchStrategy[Payload]:
    """Messages that decode but carry extreme values: a float field at +-1e300 or 0, the
    stamp at MAX_STAMP; what an observer must survive (reason ``accepted``)."""
    fixed = ("stamp", "angle_min", "angle_max", "angle_increment")  # a scan's must agree
    floats = [k for k, v in valid.__dict__.items() if isinstance(v, float) and k not in fixed]
    values = st.sampled_from([1e300, -1e300, 0.0, 5e-324])
    changes = st.builds(lambda stamp, rest: {"stamp": stamp, **rest},
                        st.sampled_from([MAX_STAMP, 0.0, 1.0]),
                        st.dictionaries(st.sampled_from(floats), values) if floats else st.just({}))
    return with_fields(valid, changes, "accepted")


def draw(strategy: st.SearchStrategy[Payload], n: int, seed_value: int = 8) -> list[Payload]:
    """A list of ``n`` examples of ``strategy``, the same on every run (derandomized).

    One hypothesis example holding the whole list: the process under test is started once
    and gets them all, which costs far less than a hypothesis run of ``n`` examples.
    """
    out: list[Payload] = []

    # The first example hypothesis tries is the simplest one (all empty payloads); the
    # later, random ones (seeded) are what a fuzzer wants: keep the last.
    @seed(seed_value)
    @settings(max_examples=3, deadline=None, database=None, phases=[Phase.generate],
              suppress_health_check=list(HealthCheck))
    @given(st.lists(strategy, min_size=n, max_size=n))
    def collect(payloads: list[Payload]) -> None:
        out[:] = payloads

    collect()
    return out


def rejection_lines(log: Path | str, pattern: str = r"rejected") -> int:
    """Lines of a process log that report a rejection."""
    text = log.read_text(errors="replace") if isinstance(log, Path) else log
    return sum(1 for line in text.splitlines() if re.search(pattern, line))
