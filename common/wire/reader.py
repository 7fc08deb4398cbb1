"""Bounded msgpack reading: rejecting a hostile payload costs a few MB at most.

``msgpack.unpackb`` builds the whole object tree before anyone can look at it,
and it preallocates every list its header announces. One byte on the wire
(``0x90``, an empty list) becomes a 56-byte list plus an 8-byte slot, so 16 MB of
empty lists took a learner from 380 MB to 1.7 GB, for a payload that was
rejected anyway. This reader walks a payload value by value with
:class:`msgpack.Unpacker`'s header reads, grows every container itself and
counts values against a budget and nesting against a depth, so it rejects a
payload (reason ``structure``) as soon as it holds more than any message could::

    >>> read_message(msgpack.packb({"a": [1, 2]}), WireLimits(max_bytes=100, max_depth=2))
    {'a': [1, 2]}
    >>> read_message(msgpack.packb({"a": [[]] * 70_000}), WireLimits(max_bytes=10**6, max_depth=2))
    Traceback (most recent call last):
    ...
    scenaug.common.wire.messages.MessageError: a: a list of 70000 values would pass the 65536 values a message may hold
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from typing import Any

import msgpack

from scenaug.common.wire.messages import MessageError, Reason

MAX_WIRE_VALUES = 1 << 16
"""Most msgpack values (containers, keys and scalars) one message may hold. Arrays
travel as one bin each, so a TransitionBatch holds ~80 values whatever its size,
and a large Stats, Control or EvalResult a few thousand; past 65,536 a payload is
no message, and stopping there bounds what decoding it can allocate (~5 MB)."""

_MAP_HEADS = frozenset(range(0x80, 0x90)) | {0xDE, 0xDF}
_ARRAY_HEADS = frozenset(range(0x90, 0xA0)) | {0xDC, 0xDD}
_READ_SIZE = 64 * 1024


@dataclass(frozen=True)
class WireLimits:
    """What one payload may hold; the codec derives these from the message classes."""

    max_bytes: int
    """Payload size; it also bounds any one str or bin (those cannot amplify)."""
    max_depth: int
    """Nested containers, the top-level map counting as 1."""
    max_values: int = MAX_WIRE_VALUES
    """Containers, keys and scalars together; bounds every array and map length too."""


def read_message(data: bytes, limits: WireLimits) -> dict[Any, Any]:
    """Decode one msgpack map within ``limits``; raise MessageError on anything else.

    Reasons: ``truncated`` (the payload ends mid-value), ``structure`` (over a
    limit), ``garbage`` (not msgpack, not a map, a non-string key, extra bytes).
    """
    if not data:
        raise MessageError(Reason.TRUNCATED, "truncated: 0 bytes end mid-message")
    if data[0] not in _MAP_HEADS:
        raise MessageError(Reason.GARBAGE, f"garbage: not a msgpack message (expected a map, got type byte {data[0]:#04x})")
    fast = _fast_read(data, limits)
    if fast is not None:
        return fast
    walk = _Walk(data, limits)
    try:
        body = walk.value(0)
    except MessageError:
        raise  # a SchemaError is a ValueError too
    except (msgpack.OutOfData, msgpack.BufferFull) as exc:
        # The unpacker's buffer may hold the whole payload (max_buffer_size=len(data)), so
        # it is full only when a header announces more bytes than the payload has: b"\xde"
        # alone (a map16 head missing its length) raised BufferFull, which was `internal`.
        raise MessageError(Reason.TRUNCATED, f"truncated: {len(data)} bytes end mid-message") from exc
    except ValueError as exc:  # msgpack's FormatError, StackError, str limits; UnicodeDecodeError
        if "exceeds max_" in str(exc):
            raise MessageError(Reason.STRUCTURE, f"{walk.field}: {exc}") from exc
        raise MessageError(Reason.GARBAGE, f"garbage: not a msgpack message ({exc or type(exc).__name__})") from exc
    except TypeError as exc:
        raise MessageError(Reason.GARBAGE, f"garbage: not a msgpack message ({exc})") from exc
    if walk.unpacker.tell() != len(data):
        raise MessageError(Reason.GARBAGE, "garbage: not a msgpack message (unpack(b) received extra data.)")
    assert isinstance(body, dict)
    return body


class _Budget(Exception):
    """Raised inside msgpack's hooks to abandon the fast path."""


def _fast_read(data: bytes, limits: WireLimits) -> dict[Any, Any] | None:
    """The common case at C speed: msgpack's own unpacker, with hooks that count every
    container and its elements (containers twice, so never fewer than :class:`_Walk`
    counts) and abandon past the budget, then a depth walk of the small result.

    Anything it does not accept, for whatever reason, returns None and is read again
    by :class:`_Walk`, which alone words the rejection; so this path changes speed,
    never what is accepted or how a rejection reads."""
    left = [limits.max_values]

    def spend(container: Any, n: int) -> Any:
        left[0] -= n + 1
        if left[0] < 0:
            raise _Budget
        return container

    try:
        body = msgpack.unpackb(
            data, raw=False, strict_map_key=True, use_list=True,
            max_str_len=limits.max_bytes, max_bin_len=limits.max_bytes, max_ext_len=limits.max_bytes,
            max_array_len=limits.max_values, max_map_len=limits.max_values,
            list_hook=lambda x: spend(x, len(x)), object_hook=lambda x: spend(x, 2 * len(x)),
        )  # fmt: skip
    except (_Budget, ValueError, TypeError, msgpack.OutOfData, RecursionError):
        return None
    if not isinstance(body, dict) or _too_deep(body, limits.max_depth):
        return None
    return body


def _too_deep(value: Any, levels: int) -> bool:
    """Whether containers nest deeper than ``levels`` (a flat map is one level)."""
    if levels <= 0:
        return True
    children = value.values() if isinstance(value, dict) else value
    return any(isinstance(v, (dict, list)) and _too_deep(v, levels - 1) for v in children)


class _Walk:
    """One pass over one payload; ``field`` is the top-level key being read, for errors."""

    def __init__(self, data: bytes, limits: WireLimits):
        self.data = data
        self.limits = limits
        self.left = limits.max_values
        self.field = "message"
        # Each container is grown here, so these limits only matter for str, bin and ext.
        # Reading through BytesIO (which shares ``data``) keeps msgpack from copying the
        # whole payload into its buffer: it holds one chunk, or the one bin being read.
        self.unpacker = msgpack.Unpacker(
            io.BytesIO(data),
            read_size=min(_READ_SIZE, len(data)),
            raw=False,
            max_buffer_size=len(data),
            max_str_len=limits.max_bytes,
            max_bin_len=limits.max_bytes,
            max_ext_len=limits.max_bytes,
            max_array_len=limits.max_values,
            max_map_len=limits.max_values,
        )

    def value(self, depth: int) -> Any:
        """Read the next value; containers one element at a time, scalars whole."""
        self.left -= 1
        if self.left < 0:
            raise MessageError(
                Reason.STRUCTURE, f"{self.field}: more than the {self.limits.max_values} values a message may hold"
            )
        pos = self.unpacker.tell()
        if pos >= len(self.data):
            raise msgpack.OutOfData("No more data to unpack.")
        head = self.data[pos]
        if head in _MAP_HEADS:
            return self._map(depth + 1)
        if head in _ARRAY_HEADS:
            return self._array(depth + 1)
        return self.unpacker.unpack()

    def _array(self, depth: int) -> list[Any]:
        self._enter(depth)
        n = self.unpacker.read_array_header()
        self._room(n, "a list")
        return [self.value(depth) for _ in range(n)]

    def _map(self, depth: int) -> dict[Any, Any]:
        self._enter(depth)
        n = self.unpacker.read_map_header()
        self._room(2 * n, "a map")
        out: dict[Any, Any] = {}
        for _ in range(n):
            key = self.value(depth)
            if not isinstance(key, (str, bytes)):
                raise MessageError(Reason.GARBAGE, f"garbage: {type(key).__name__} is not allowed as a map key")
            if depth == 1:
                self.field = _shown(key)
            out[key] = self.value(depth)
        if depth == 1:
            self.field = "message"
        return out

    def _enter(self, depth: int) -> None:
        if depth > self.limits.max_depth:
            raise MessageError(
                Reason.STRUCTURE, f"{self.field}: nested deeper than the {self.limits.max_depth} levels of any message"
            )

    def _room(self, n: int, what: str) -> None:
        """Refuse a container before reading it if it cannot fit the budget or the bytes left."""
        if n > self.left:
            raise MessageError(
                Reason.STRUCTURE,
                f"{self.field}: {what} of {n} values would pass the {self.limits.max_values} values a message may hold",
            )
        if n > len(self.data) - self.unpacker.tell():
            raise msgpack.OutOfData(f"{n} values announced, fewer bytes left")


def _shown(key: str | bytes) -> str:
    """A key as it can appear in a one-line error: short, printable."""
    text = key if isinstance(key, str) else repr(key)
    return text if text.isprintable() and len(text) <= 40 else repr(text[:40])
