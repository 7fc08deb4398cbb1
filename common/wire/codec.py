"""The validating msgpack codec for :mod:`scenaug.common.wire.messages`, and rejection counting.

On the wire a message is one msgpack map ``{"schema_version": 1, "type":
"<ClassName>", <fields>}``; arrays travel as ``[dtype, shape, raw
little-endian bytes]`` and come back as read-only ``np.frombuffer`` views.
:meth:`Codec.decode` checks size, msgpack framing (read within the bounds of
:mod:`~scenaug.common.wire.reader`), version, type and the field
set before a message class validates its own contents, so a payload is either
returned whole or rejected with a :class:`~scenaug.common.wire.messages.MessageError`::

    >>> codec = Codec(obs_dim=34, act_dim=2)
    >>> msg = Stats(role="actor", sender_id="a0", metrics={"actor/steps": 10})
    >>> codec.decode(codec.encode(msg), Stats).metrics["actor/steps"]
    10
    >>> codec.decode(b"\\x93garbage")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    scenaug.common.wire.messages.MessageError: garbage: not a msgpack message (...)
"""

from __future__ import annotations

import logging
import threading
from collections import Counter
from dataclasses import fields
from typing import Any, TypeVar, overload

import msgpack
import numpy as np

from scenaug.common.errors import SchemaError
from scenaug.common.wire.columns import ACTION_DIM
from scenaug.common.wire.messages import (
    SCHEMA_VERSION,
    ConfigJoin,
    Control,
    EvalResult,
    JoinVerdict,
    Message,
    MessageError,
    PolicyWeights,
    Reason,
    RunConfig,
    Stats,
    TransitionBatch,
)
from scenaug.common.wire.reader import WireLimits, read_message

log = logging.getLogger(__name__)

M = TypeVar("M", bound=Message)

DEFAULT_MAX_BYTES = 16 * 1024 * 1024
"""Same default as RuntimeConfig.max_message_bytes."""

_TYPES: dict[str, type[Message]] = {
    cls.__name__: cls
    for cls in (TransitionBatch, PolicyWeights, Control, Stats, EvalResult, RunConfig, ConfigJoin, JoinVerdict)
}

_KIND_DEPTH = {"scalar": 1, "array": 2, "array_dict": 3, "str_tuple": 1, "credit": 2}
"""Containers nested inside one field of each wire kind ("scalar": Stats.metrics is a map;
"array": [dtype, [shape], bytes]; "array_dict": a map of those)."""
_MAX_DEPTH = 1 + max(_KIND_DEPTH[k] for cls in _TYPES.values() for k in cls.WIRE_KINDS.values())
"""The deepest any message nests, the top-level map being 1; deeper payloads are refused."""


def _check_wire_tables() -> None:
    """Every array field names exactly one wire dtype (checked at import: a schema edit
    that forgets one fails loudly here instead of opening the codec to any dtype)."""
    for cls in _TYPES.values():
        arrays = {name for name, kind in cls.WIRE_KINDS.items() if kind in ("array", "array_dict")}
        if arrays != cls.WIRE_DTYPES.keys():
            raise TypeError(f"{cls.__name__}: WIRE_DTYPES {sorted(cls.WIRE_DTYPES)} != array fields {sorted(arrays)}")


_check_wire_tables()


def _pack_array(arr: np.ndarray) -> list[Any]:
    little = arr.astype(arr.dtype.newbyteorder("<"), copy=False)
    return [little.dtype.str, list(little.shape), little.tobytes()]


def _to_wire(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return _pack_array(value)
    if isinstance(value, dict):
        return {k: _to_wire(v) for k, v in value.items()}
    if isinstance(value, tuple):
        return [_to_wire(v) for v in value]
    return value


def _shown_dtype(dtype_str: str) -> str:
    """A received dtype string as it can appear in a one-line error."""
    return dtype_str if dtype_str.isprintable() and len(dtype_str) <= 16 else repr(dtype_str[:16])


def _unpack_array(name: str, raw: Any, allowed: np.dtype[Any], max_bytes: int) -> np.ndarray:
    """Rebuild one array from ``[dtype, shape, bytes]``, checking dtype and byte count first.

    numpy never sees a dtype string other than the field's one ``allowed`` dtype
    (``|V0``, ``<U0``, ``|S0`` made frombuffer raise), nor a shape whose extent
    overflows (``[0, 2**31-1, 2**31-1, 2**31-1]`` made reshape raise); sizes are
    Python ints, so nothing wraps."""
    if not (isinstance(raw, list) and len(raw) == 3):
        raise MessageError(Reason.FIELD, f"{name}: expected [dtype, shape, bytes]")
    dtype_str, shape, data = raw
    if not isinstance(dtype_str, str) or not isinstance(data, bytes):
        raise MessageError(Reason.FIELD, f"{name}: expected [dtype, shape, bytes]")
    if not isinstance(shape, list) or not all(
        isinstance(d, int) and not isinstance(d, bool) and d >= 0 for d in shape
    ):
        raise MessageError(Reason.SHAPE, f"{name}: shape must be a list of ints >= 0, got {shape!r}")
    if len(shape) > 8:
        raise MessageError(Reason.SHAPE, f"{name}: {len(shape)} dimensions is too many")
    if any(d >= 2**31 for d in shape):
        # numpy refuses such dims in reshape even when their product is 0
        raise MessageError(Reason.SHAPE, f"{name}: dimension {max(shape)} is too large")
    if dtype_str != allowed.str:
        raise MessageError(Reason.DTYPE, f"{name}: dtype {_shown_dtype(dtype_str)}, expected {allowed.str}")
    dtype = allowed
    count = extent = 1
    for d in shape:
        count *= d
        extent *= max(d, 1)  # numpy's strides span this even when a 0 makes the array empty
    if extent * dtype.itemsize > max_bytes:
        raise MessageError(Reason.SHAPE, f"{name}: shape {tuple(shape)} of {dtype_str} exceeds max_bytes={max_bytes}")
    if count * dtype.itemsize != len(data):
        raise MessageError(
            Reason.SHAPE,
            f"{name}: shape {tuple(shape)} of {dtype_str} needs {count * dtype.itemsize} bytes, "
            f"got {len(data)}",
        )
    return np.frombuffer(data, dtype=dtype).reshape(shape)


def _decode_field(cls: type[Message], name: str, raw: Any, max_bytes: int) -> Any:
    kind = cls.WIRE_KINDS[name]
    if kind == "array":
        return _unpack_array(name, raw, cls.WIRE_DTYPES[name], max_bytes)
    if kind == "array_dict":
        if not isinstance(raw, dict):
            raise MessageError(Reason.FIELD, f"{name}: expected a map of arrays")
        dtype = cls.WIRE_DTYPES[name]
        return {k: _unpack_array(f"{name}[{k!r}]", v, dtype, max_bytes) for k, v in raw.items()}
    if kind == "str_tuple":
        if not isinstance(raw, list):
            raise MessageError(Reason.FIELD, f"{name}: expected a list")
        return tuple(raw)
    if kind == "credit":
        if not isinstance(raw, dict):
            raise MessageError(Reason.FIELD, f"{name}: expected a map")
        return dict(raw)
    return raw


class Codec:
    """Encode messages and decode + validate received payloads.

    Configure it once with what this receiver expects; the dimensions are the
    receiver's, never the sender's, so a mis-configured actor is rejected
    instead of silently corrupting replay::

        codec = Codec(obs_dim=layout.dim, act_dim=ACTION_DIM, max_bytes=cfg.runtime.max_message_bytes)
        payload = codec.encode(batch)                  # actor side
        batch = codec.decode(payload, TransitionBatch)  # learner side; raises MessageError
    """

    def __init__(self, obs_dim: int = 34, act_dim: int = ACTION_DIM, max_bytes: int = DEFAULT_MAX_BYTES):
        if obs_dim <= 0 or act_dim <= 0 or max_bytes <= 0:
            raise ValueError("obs_dim, act_dim and max_bytes must be > 0")
        self.obs_dim = obs_dim
        self.act_dim = act_dim
        self.max_bytes = max_bytes
        self._limits = WireLimits(max_bytes=max_bytes, max_depth=_MAX_DEPTH)

    def encode(self, msg: Message) -> bytes:
        """Serialise a message (already validated by its constructor)."""
        if type(msg).__name__ not in _TYPES:
            raise MessageError(Reason.TYPE, f"type: {type(msg).__name__} is not a wire message")
        body: dict[str, Any] = {"schema_version": msg.schema_version, "type": type(msg).__name__}
        for f in fields(msg):
            if f.name != "schema_version":
                body[f.name] = _to_wire(getattr(msg, f.name))
        data: bytes = msgpack.packb(body, use_bin_type=True)
        if len(data) > self.max_bytes:
            raise MessageError(
                Reason.OVERSIZED, f"size: {len(data)} bytes exceeds max_bytes={self.max_bytes}"
            )
        return data

    @overload
    def decode(self, data: bytes, expected: type[M]) -> M: ...

    @overload
    def decode(self, data: bytes, expected: None = None) -> Message: ...

    def decode(self, data: bytes, expected: type[Message] | None = None) -> Message:
        """Decode and validate a payload; raise MessageError on any problem, never anything else.

        Anything else that numpy, msgpack or a validator raises is a gap in the checks;
        it becomes a rejection with reason ``internal`` so that no payload can end a
        receiver (every caller catches SchemaError, and only that)."""
        try:
            return self._decode(data, expected)
        except MessageError:
            raise
        except Exception as exc:  # noqa: BLE001 - see the docstring
            raise _internal("message", exc) from exc

    def _decode(self, data: bytes, expected: type[Message] | None) -> Message:
        if len(data) > self.max_bytes:
            raise MessageError(
                Reason.OVERSIZED, f"size: {len(data)} bytes exceeds max_bytes={self.max_bytes}"
            )
        body = read_message(data, self._limits)
        version = body.pop("schema_version", None)
        if type(version) is not int or version != SCHEMA_VERSION:  # 5.0 == 5 passed the bare comparison
            raise MessageError(
                Reason.VERSION, f"schema_version: got {version!r}, this build speaks {SCHEMA_VERSION}"
            )
        type_name = body.pop("type", None)
        cls = _TYPES.get(type_name) if isinstance(type_name, str) else None
        if cls is None:
            raise MessageError(Reason.TYPE, f"type: unknown message type {type_name!r}")
        if expected is not None and cls is not expected:
            raise MessageError(Reason.TYPE, f"type: expected {expected.__name__}, got {type_name}")
        wanted = set(cls.WIRE_KINDS)
        missing, extra = wanted - body.keys(), body.keys() - wanted
        if missing or extra:
            raise MessageError(
                Reason.FIELD,
                f"{cls.__name__}: missing fields {sorted(missing)}, unknown fields {sorted(map(str, extra))}",
            )
        kwargs = {name: self._field(cls, name, raw) for name, raw in body.items()}
        try:
            msg = cls(**kwargs)
            msg.check_dims(self.obs_dim, self.act_dim)
        except MessageError:
            raise
        except SchemaError as exc:  # pragma: no cover - every check raises MessageError
            raise MessageError(Reason.VALUE, str(exc)) from exc
        except Exception as exc:  # noqa: BLE001 - a validator gap; see decode
            raise _internal(cls.__name__, exc) from exc
        return msg

    def _field(self, cls: type[Message], name: str, raw: Any) -> Any:
        """Decode one field; an unexpected exception is a rejection naming the field."""
        try:
            return _decode_field(cls, name, raw, self.max_bytes)
        except MessageError:
            raise
        except Exception as exc:  # noqa: BLE001 - a decoder gap; see decode
            raise _internal(name, exc) from exc


def _internal(where: str, exc: Exception) -> MessageError:
    """A rejection for an exception no check anticipated, on one line."""
    text = " ".join(str(exc).split())[:200]
    return MessageError(Reason.INTERNAL, f"{where}: unexpected {type(exc).__name__} ({text})")


class RejectionCounter:
    """Counts rejected payloads per (sender, reason) and logs each pair once.

    One warning per pair keeps a misbehaving actor visible without letting it
    flood the learner's log; the counts go into learner stats::

        rejections = RejectionCounter()
        try:
            batch = codec.decode(payload, TransitionBatch)
        except SchemaError as err:
            rejections.record(topics.sender(key), err)   # sender: "transitions/<actor>"
    """

    def __init__(self, logger: logging.Logger | None = None):
        self._log = logger or log
        self._counts: Counter[tuple[str, str]] = Counter()
        # Transport callback threads record while the main loop reads.
        self._lock = threading.Lock()

    def record(self, sender: str, error: SchemaError) -> None:
        reason = error.reason.value if isinstance(error, MessageError) else Reason.VALUE.value
        key = (sender, reason)
        with self._lock:
            self._counts[key] += 1
            first = self._counts[key] == 1
        if first:
            self._log.warning("rejected message from %s (%s): %s", sender, reason, error)

    @property
    def counts(self) -> dict[tuple[str, str], int]:
        """A snapshot of the counts per (sender, reason)."""
        with self._lock:
            return dict(self._counts)

    @property
    def total(self) -> int:
        with self._lock:
            return sum(self._counts.values())

    def by_reason(self) -> dict[str, int]:
        """Totals per reason, for flat stats such as ``learner/rejected/shape``."""
        out: Counter[str] = Counter()
        for (_, reason), n in self.counts.items():
            out[reason] += n
        return dict(out)

