"""Seeded bad payloads for a wire message type: random bytes, mutated and truncated valid
encodings, other message types, empty, huge and deeply nested ones, and a local verdict on
whether a payload decodes (so a test knows which ones the runtime must drop and count).

Valid samples are built from the type's own fields (:func:`sample_message`), so a new message
type gets fuzzed without a hand-written example.
"""

from __future__ import annotations

import inspect
from collections.abc import Iterator
from typing import Any, NamedTuple

import msgspec
import numpy as np

from moka_rt import msgs
from moka_rt.dataset import messages as recorder_msgs

HUGE_BYTES = 1_000_000
"""The largest payload sent (1 MB)."""
DEEP = 3000
"""Nesting depth of the deepest payload: beyond the interpreter's recursion limit."""


class Payload(NamedTuple):
    kind: str
    """random | mutated | truncated | wrong_type | empty | huge | deep | wrapped"""
    data: bytes


def _value(info: Any, depth: int = 0) -> Any:
    mi = msgspec.inspect
    if isinstance(info, mi.StructType):
        return info.cls(**{f.name: _value(f.type, depth + 1) for f in info.fields})
    if isinstance(info, mi.UnionType):
        choices = [t for t in info.types if not isinstance(t, mi.NoneType)]
        return _value(choices[0], depth) if choices and depth < 4 else None
    if isinstance(info, mi.LiteralType):
        return info.values[0]
    if isinstance(info, mi.ListType):
        return [_value(info.item_type, depth + 1) for _ in range(2)] if depth < 4 else []
    if isinstance(info, mi.DictType):
        return {_value(info.key_type, depth + 1): _value(info.value_type, depth + 1)}
    simple = {
        mi.IntType: 3,
        mi.FloatType: 0.5,
        mi.StrType: "top",
        mi.BytesType: b"\x01\x02\x03\x04",
        mi.BoolType: True,
        mi.NoneType: None,
        mi.AnyType: 1,
    }
    return simple.get(type(info))


def sample_message(message_type: type) -> Any:
    """A valid instance of ``message_type`` with every field set (lists of two items)."""
    return _value(msgspec.inspect.type_info(message_type))


def wire_types() -> list[type]:
    """Every wire message Struct (the schema file and the recorder's requests)."""
    found = []
    for module in (msgs, recorder_msgs):
        for _, obj in inspect.getmembers(module, inspect.isclass):
            if issubclass(obj, msgs.Msg) and obj is not msgs.Msg and obj not in found:
                found.append(obj)
    return found


def decodes(data: bytes, message_type: type, *, goal: bool = False) -> bool:
    """Whether ``data`` decodes as ``message_type`` (a goal's: as a GoalRequest whose payload
    does). Any exception means it does not: the runtime has to drop it."""
    try:
        if goal:
            data = msgs.decode(data, msgs.GoalRequest).payload
        msgs.decode(data, message_type)
    except Exception:  # a verdict on arbitrary bytes: every failure means "does not decode"
        return False
    return True


def _mutate(data: bytes, rng: np.random.Generator) -> bytes:
    buf = bytearray(data)
    for _ in range(int(rng.integers(1, 5))):
        op = int(rng.integers(0, 5))
        at = int(rng.integers(0, max(1, len(buf))))
        if op == 0 and buf:
            buf[at] ^= 1 << int(rng.integers(0, 8))
        elif op == 1:
            buf[at:at] = rng.bytes(int(rng.integers(1, 9)))
        elif op == 2 and buf:
            del buf[at : at + int(rng.integers(1, 9))]
        elif op == 3 and buf:
            # msgpack markers: never-used 0xc1, huge map/array/str/bin headers.
            buf[at] = int(rng.choice([0xC1, 0xDF, 0xDD, 0xDB, 0xC6, 0xCB, 0xFF]))
        else:
            buf[at:at] = buf[at : at + int(rng.integers(1, 17))]
    return bytes(buf)


def _plain_values() -> list[bytes]:
    enc = msgspec.msgpack.encode
    values: list[Any] = [0, -1, 2**63, 1.5, float("nan"), "text", b"bytes", [], [1, 2], None, True]
    values += [{"stamp_ns": "now"}, {1: 2}, {"": None}]
    return [enc(v) for v in values] + [b"\xc1", b"\xff" * 8, b"\x81"]


def deep_payload(depth: int = DEEP) -> bytes:
    # A map whose one (unknown) field nests arrays ``depth`` levels deep: about 3 KB.
    return b"\x81\xa1z" + b"\x91" * depth + b"\xc0"


def bad_payloads(
    message_type: type, rng: np.random.Generator, n: int, *, huge: int = 1
) -> Iterator[Payload]:
    """``n`` payloads aimed at ``message_type``; most do not decode as it (use
    :func:`decodes` for the verdict on each)."""
    valid = msgs.encode(sample_message(message_type))
    others = [msgs.encode(sample_message(t)) for t in wire_types() if t is not message_type]
    fixed = [
        Payload("empty", b""),
        Payload("deep", deep_payload()),
        Payload("deep", b"\x91" * DEEP),
    ]
    fixed += [Payload("huge", rng.bytes(HUGE_BYTES)) for _ in range(huge)]
    fixed += [Payload("wrong_type", p) for p in _plain_values() + others]
    yield from fixed[:n]
    for _ in range(n - min(n, len(fixed))):
        roll = rng.random()
        if roll < 0.3:
            yield Payload("random", rng.bytes(int(rng.integers(1, 256))))
        elif roll < 0.45:
            yield Payload("truncated", valid[: int(rng.integers(0, len(valid)))])
        else:
            yield Payload("mutated", _mutate(valid, rng))


def bad_goal_payloads(
    request_type: type, rng: np.random.Generator, n: int, *, huge: int = 1
) -> Iterator[Payload]:
    """Payloads for a goal method: half bad as a GoalRequest, half a GoalRequest whose own
    payload is bad as ``request_type``."""
    raw = bad_payloads(msgs.GoalRequest, rng, n - n // 2, huge=huge)
    inner = bad_payloads(request_type, rng, n // 2, huge=0)
    yield from raw
    for i, payload in enumerate(inner):
        wrapped = msgs.GoalRequest(goal_id=f"fuzz{i:06d}", payload=payload.data)
        yield Payload("wrapped", msgs.encode(wrapped))
