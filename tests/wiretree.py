"""Structured edits of a decoded wire message, each with the rejection reasons it must cause.

An edit takes the msgpack map of a valid message (``wirefuzz.decoded``), changes
one thing, and returns what ``Codec.decode(packed(body), cls)`` must then do:
``frozenset({"shape"})`` (rejected, reason ``shape``), or ``None`` (the message
may stay valid, e.g. a 2**64 - 1 counter). An edit that does not apply to a
message (no float field to make NaN) raises :class:`NotApplicable` before it
touches anything. These are the generic edits, for any message: header and
framing, wrong types, strings, integers, arrays (dtypes, shapes, byte counts,
NaN and ±inf); :mod:`wireedits` adds the message-specific ones and picks::

    body = decoded(CODEC.encode(msg))
    reasons = dtype_swap(rng, body, type(msg))    # frozenset({'dtype'})
    CODEC.decode(packed(body), type(msg))         # raises MessageError, reason 'dtype'

    >>> rng = derive_rng(0, "doctest")
    >>> body = decoded(CODEC.encode(valid_message(rng, PolicyWeights)))
    >>> sorted(shape_negative(rng, body, PolicyWeights))
    ['shape']
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
from wirefuzz import CODEC, MESSAGE_TYPES, decoded, derive_rng, pick, too_long, valid_message

from scenaug.common.wire.messages import MAX_SEQ, MAX_STAGE, SCHEMA_VERSION, Message, PolicyWeights, Stats

Reasons = frozenset[str] | None
Body = dict[Any, Any]
Edit = Callable[[np.random.Generator, Body, type[Message]], Reasons]


class NotApplicable(Exception):
    """This edit has nothing to change in this message (raised before any change)."""


def only(*reasons: str) -> frozenset[str]:
    return frozenset(reasons)


def pick_or_skip(rng: np.random.Generator, items: list[Any]) -> Any:
    if not items:
        raise NotApplicable
    return pick(rng, items)


def fields_of(body: Body, cls: type[Message], *kinds: str) -> list[str]:
    return [n for n, k in cls.WIRE_KINDS.items() if k in kinds and n in body]


def scalars_of(body: Body, cls: type[Message], kind: type) -> list[str]:
    """Scalar fields whose value has exactly this Python type (a bool is no int here)."""
    return [n for n in fields_of(body, cls, "scalar") if type(body[n]) is kind]


def arrays_of(body: Body, cls: type[Message]) -> list[tuple[dict[Any, Any], Any, bool]]:
    """(container, key, fixed ndim?) of every array: array fields, and each entry of an array map."""
    out: list[tuple[dict[Any, Any], Any, bool]] = [(body, n, True) for n in fields_of(body, cls, "array")]
    for name in fields_of(body, cls, "array_dict"):
        out.extend((body[name], k, False) for k in body[name])
    return out


def read(raw: list[Any]) -> np.ndarray:
    dtype, shape, data = raw
    return np.frombuffer(data, dtype=np.dtype(dtype)).reshape(shape).copy()


def write(arr: np.ndarray) -> list[Any]:
    return [arr.dtype.str, list(arr.shape), arr.tobytes()]


# ---- header, framing and types ---------------------------------------------------------

BAD_VERSIONS: list[Any] = [0, 1, SCHEMA_VERSION - 1, SCHEMA_VERSION + 1, 99, -1, 2**64 - 1, -(2**63),
                           float(SCHEMA_VERSION), str(SCHEMA_VERSION), None, True, [SCHEMA_VERSION], "missing"]  # fmt: skip
OTHER_TYPES = [0, None, "", "Message", "transitionbatch", b"TransitionBatch", "Stats ", "missing"]


def version(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    value = pick(rng, BAD_VERSIONS)
    if value == "missing":
        del body["schema_version"]
    else:
        body["schema_version"] = value
    return only("version")


def type_name(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    value = pick(rng, [*(c.__name__ for c in MESSAGE_TYPES if c is not cls), *OTHER_TYPES])
    if value == "missing":
        del body["type"]
    else:
        body["type"] = value
    return only("type")


def drop_field(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    del body[pick_or_skip(rng, [n for n in cls.WIRE_KINDS if n in body])]
    return only("field")


def extra_field(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    body[pick(rng, ["bogus", "Type", "schema", "actor_id ", "x" * 200, b"type"])] = pick(rng, [0, "x", None, [], {}])
    return only("field")


POOL: list[Any] = [None, False, True, 0, 7, -1, 2**64 - 1, -(2**63), 1.5, float("nan"), float("inf"), "", "x",
                   b"\x00", [], [1, 2], {}, {"k": 1}]  # fmt: skip


def _other_type(rng: np.random.Generator, value: Any) -> Any:
    """A POOL value the field's checks must refuse as the wrong type (an int for a float is fine)."""
    same: Callable[[Any], bool] = {
        int: lambda v: type(v) is int, float: lambda v: type(v) in (int, float), bool: lambda v: type(v) is bool,
        str: lambda v: type(v) is str, dict: lambda v: type(v) is dict, list: lambda v: type(v) is list,
    }[type(value)]  # fmt: skip
    return pick(rng, [v for v in POOL if not same(v)])


def wrong_type(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    name = pick_or_skip(rng, [n for n in cls.WIRE_KINDS if n in body])
    body[name] = _other_type(rng, body[name])
    return only("value") if (cls, name) == (Stats, "role") else only("field")


def entry_type(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    """A wrong type inside a map field: a metric, a credit limit, an array of a map."""
    name = pick_or_skip(rng, keyed_of(body, cls))
    key = pick(rng, list(body[name]))
    value = body[name][key]
    metric = name == "metrics"  # a metric may be a str, a float or an int, so only these are wrong
    setting = name == "values"  # a config value may also be a bool
    body[name][key] = (pick(rng, [None, True, [1], {}, b"x"]) if metric else pick(rng, [None, [1], {}, b"x"]) if setting
                       else _other_type(rng, value))  # fmt: skip
    return only("field")


def deep_nesting(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    """4 to 43 lists or maps in one field: deeper than any message nests (4 levels, the top map included)."""
    value: Any = 0
    for _ in range(4 + int(rng.integers(40))):
        value = [value] if rng.random() < 0.5 else {"k": value}
    body[pick_or_skip(rng, list(cls.WIRE_KINDS))] = value
    return only("structure")


def too_many_values(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    """A list of more values than the reader's budget for a whole message (65,536)."""
    body[pick_or_skip(rng, list(cls.WIRE_KINDS))] = [0] * (66_000 + int(rng.integers(1000)))
    return only("structure")


# ---- strings and integers --------------------------------------------------------------

ALLOW_EMPTY = {"policy_generation", "learner_generation", "source", "mac", "tag", "batch_key"}
TEXTS = {"source", "differences"}
"""Texts, not ids: up to MAX_TEXT_CHARS, which an id too long is not."""


def keyed_of(body: Body, cls: type[Message]) -> list[str]:
    """Map fields with at least one key (their keys are ids too)."""
    return [n for n in fields_of(body, cls, "scalar", "credit", "array_dict") if isinstance(body[n], dict) and body[n]]


def _set_str(rng: np.random.Generator, body: Body, cls: type[Message], value: str, allow: set[str]) -> Reasons:
    """Put ``value`` into a str field, a list item or a map key (chosen at random)."""
    scalar = [n for n in scalars_of(body, cls, str) if n not in allow]
    lists = [n for n in fields_of(body, cls, "str_tuple") if n not in allow and body[n]]
    where = pick_or_skip(rng, [*(("s", n) for n in scalar), *(("t", n) for n in lists),
                        *(("k", n) for n in keyed_of(body, cls))])  # fmt: skip
    kind, name = where
    if kind == "s":
        body[name] = value
    elif kind == "t":
        body[name][int(rng.integers(len(body[name])))] = value
    else:
        old = pick(rng, list(body[name]))
        body[name][value] = body[name].pop(old)
    return only("value")


def long_string(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    return _set_str(rng, body, cls, too_long(rng), TEXTS)


def empty_string(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    return _set_str(rng, body, cls, "", ALLOW_EMPTY)


def bytes_key(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    name = pick_or_skip(rng, keyed_of(body, cls))
    old = pick(rng, list(body[name]))
    body[name][str(old).encode()] = body[name].pop(old)
    return only("field")


def _int_slots(body: Body, cls: type[Message]) -> list[tuple[dict[Any, Any], Any]]:
    slots: list[tuple[dict[Any, Any], Any]] = [(body, n) for n in scalars_of(body, cls, int)]
    for name in fields_of(body, cls, "credit"):
        slots.extend((body[name], k) for k in body[name])
    return slots


def negative_int(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    where, key = pick_or_skip(rng, _int_slots(body, cls))
    where[key] = pick(rng, [-2, -3, -(2**31), -(2**63)])
    return only("value")


MAXIMA = {"first_seq": MAX_SEQ, "stage": MAX_STAGE, "credit": MAX_SEQ}


def int_past_max(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    slots = [(w, k, MAXIMA[k if w is body else "credit"]) for w, k in _int_slots(body, cls)
             if (k if w is body else "credit") in MAXIMA]  # fmt: skip
    where, key, top = pick_or_skip(rng, slots)
    where[key] = top + pick(rng, [1, 2, 1 << 20, 2**64 - 1 - top])
    return only("value")


def int_extreme(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    """2**63 - 1 or 2**64 - 1 in a counter without a maximum: valid, and must not break anything."""
    where, key = pick_or_skip(rng, [(w, k) for w, k in _int_slots(body, cls) if w is body and k not in MAXIMA])
    where[key] = pick(rng, [2**63 - 1, 2**64 - 1])
    return None


# ---- arrays ----------------------------------------------------------------------------

OTHER_DTYPES = ["<f4", "<f8", ">f4", ">f8", "<f2", "<i4", "<i8", ">i8", "|b1", "|u1", "<u8", "<c8", "|V4", "|V0",
                "<U1", "|S0", "|O", "<M8[s]", "f4", "float32", "", "\x00", "(2,)<f4", "<f4,<f4", "é"]  # fmt: skip
NANS_F4 = np.array([0x7FC00000, 0xFFC00000, 0x7F800001, 0x7FC0BEEF, 0x7F800000, 0xFF800000], np.uint32).view(np.float32)
NANS_F8 = np.array([0x7FF8000000000000, 0xFFF8000000000000, 0x7FF0000000000001, 0x7FF0000000000000,
                    0xFFF0000000000000], np.uint64).view(np.float64)  # fmt: skip
"""Quiet, negative, signalling and payload NaNs, and ±inf, as bit patterns."""


def dtype_swap(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    where, key, _ = pick_or_skip(rng, arrays_of(body, cls))
    where[key][0] = pick(rng, [d for d in OTHER_DTYPES if d != where[key][0]])
    return only("dtype")


def dtype_not_str(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    where, key, _ = pick_or_skip(rng, arrays_of(body, cls))
    where[key][0] = pick(rng, [4, None, b"<f4", 1.5])
    return only("field")


Path = tuple[str, Any]
"""Where a float lives: (field, None) for a field, (field, key) for an entry of a map field."""


def float_paths(body: Body, cls: type[Message]) -> list[Path]:
    """Every non-empty float array and every float scalar of a message, a metric's included."""
    paths: list[Path] = [(n, None) for n in fields_of(body, cls, "array") if body[n][0] in ("<f4", "<f8") and body[n][2]]
    for name in fields_of(body, cls, "array_dict"):
        paths.extend((name, k) for k, raw in body[name].items() if raw[2])
    paths.extend((n, None) for n in scalars_of(body, cls, float))
    for name in ("metrics", "values"):  # Stats' metrics, a config's values
        if isinstance(body.get(name), dict):
            paths.extend((name, k) for k, v in body[name].items() if type(v) is float)
    return paths


def poison(rng: np.random.Generator, body: Body, path: Path, value: float | None = None) -> None:
    """Put NaN or ±inf (``value``, or random bit patterns) at 1..4 places of the float at ``path``."""
    name, key = path
    where, slot = (body, name) if key is None else (body[name], key)
    raw = where[slot]
    if not isinstance(raw, list):  # a float scalar (msgpack carries it as a float64)
        where[slot] = float(rng.choice(NANS_F8)) if value is None else value
        return
    arr = read(raw).reshape(-1)
    at = rng.integers(0, arr.size, 1 + int(rng.integers(min(arr.size, 4))))
    arr[at] = rng.choice(NANS_F4 if arr.dtype == np.float32 else NANS_F8, at.size) if value is None else value
    where[slot] = [raw[0], raw[1], arr.tobytes()]


def nonfinite_array(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    poison(rng, body, pick_or_skip(rng, [p for p in float_paths(body, cls) if isinstance(_at_path(body, p), list)]))
    return only("nonfinite")


def nonfinite_scalar(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    """NaN or ±inf in a float field or a float metric."""
    poison(rng, body, pick_or_skip(rng, [p for p in float_paths(body, cls) if not isinstance(_at_path(body, p), list)]))
    return only("nonfinite")


def _at_path(body: Body, path: Path) -> Any:
    name, key = path
    return body[name] if key is None else body[name][key]


def _dim_edit(rng: np.random.Generator, body: Body, cls: type[Message], values: list[Any]) -> Reasons:
    where, key, _ = pick_or_skip(rng, [s for s in arrays_of(body, cls) if s[0][s[1]][1]])
    shape = list(where[key][1])
    shape[int(rng.integers(len(shape)))] = pick(rng, values)
    where[key][1] = shape
    return only("shape")


def shape_huge(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    return _dim_edit(rng, body, cls, [2**31 - 1, 2**31, 2**32, 2**40, 2**63 - 1, 2**64 - 1])


def shape_negative(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    return _dim_edit(rng, body, cls, [-1, -2, -(2**31), -(2**63)])


def shape_malformed(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    where, key, _ = pick_or_skip(rng, arrays_of(body, cls))
    where[key][1] = pick(rng, [None, 3, "3", b"\x03", [1.5], [True], [None], ["2"], [1] * 9, [0] * 12])
    return only("shape")


def bytes_length(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    where, key, _ = pick_or_skip(rng, arrays_of(body, cls))
    dtype, shape, data = where[key]
    k = 1 + int(rng.integers(16))
    where[key] = [dtype, shape, data[:-k] if len(data) >= k and rng.random() < 0.5 else data + rng.bytes(k)]
    return only("shape")


def reshape(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    """Same bytes, another number of dimensions: wrong for a fixed layout, fine for a tensor."""
    where, key, fixed = pick_or_skip(rng, arrays_of(body, cls))
    shape = list(where[key][1])
    where[key][1] = [int(np.prod(shape))] if len(shape) >= 2 else shape + [1] if rng.random() < 0.5 else [1, *shape]
    return only("shape") if fixed else None


def not_a_triplet(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    where, key, _ = pick_or_skip(rng, arrays_of(body, cls))
    raw = where[key]
    where[key] = pick(rng, [raw[:2], [*raw, 0], raw[2], {"dtype": raw[0]}, raw[::-1]])
    return only("field")


__all__ = ["CODEC", "BAD_VERSIONS", "NANS_F8", "NotApplicable", "PolicyWeights", "decoded", "derive_rng",
           "float_paths", "poison", "valid_message"]  # fmt: skip
"""The doctest's names too (imported for it alone)."""
