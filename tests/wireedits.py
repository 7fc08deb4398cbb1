"""The message-specific structured edits, the registry of every edit, and ``mutate_tree``.

The generic edits (any message: versions, types, strings, integers, arrays, NaN)
are in :mod:`wiretree`; here are those that need a message's meaning: transition
columns (a negative step, an action past ±1, a column a row short, an empty
batch, another observation width) and the lists of an EvalResult or the role of
a Stats. :func:`mutate_tree` picks among them all::

    name, reasons = mutate_tree(rng, body, TransitionBatch)   # a random applicable edit
    name, reasons = mutate_tree(rng, body, Stats, "nonfinite_scalar")

    >>> rng = derive_rng(0, "doctest")
    >>> body = decoded(CODEC.encode(valid_message(rng, PolicyWeights)))
    >>> mutate_tree(rng, body, PolicyWeights, "dtype_swap")
    ('dtype_swap', frozenset({'dtype'}))
"""

from __future__ import annotations

import numpy as np
import wiretree as t
from wirefuzz import CODEC, OBS_DIM, decoded, derive_rng, ident, pick, valid_message
from wiretree import Body, Edit, NotApplicable, Reasons, fields_of, only, pick_or_skip, read, write

from scenaug.common.wire.columns import COLUMNS
from scenaug.common.wire.messages import EvalResult, Message, PolicyWeights, Stats
from scenaug.common.wire.vocabulary import Controller

# ---- lists and maps of the other messages ----------------------------------------------

EMPTY = {"task_names": only("field"), "validation_names": only("field"), "outcomes": only("shape"),
         "tensors": only("value"), "values": only("field"), "differences": only("value")}  # fmt: skip


def empty_container(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    name = pick_or_skip(rng, [n for n in fields_of(body, cls, "str_tuple", "credit", "array_dict", "scalar")
                       if isinstance(body[n], (list, dict)) and body[n]])  # fmt: skip
    body[name] = type(body[name])()
    return EMPTY.get(name)


def list_length(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    """One more task name, validation name or outcome than the arrays beside it have."""
    name = pick_or_skip(rng, [n for n in fields_of(body, cls, "str_tuple") if n != "differences"])  # no arrays beside
    body[name].append("reached" if name == "outcomes" else ident(rng))
    return only("shape")


def unknown_word(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    """An outcome or a role outside the vocabulary."""
    if cls is EvalResult:
        body["outcomes"][int(rng.integers(len(body["outcomes"])))] = pick(rng, ["running", "REACHED", "crashed", "é"])
    elif cls is Stats:
        body["role"] = pick(rng, ["Actor", "viewer", "learner ", "é"])
    else:
        raise NotApplicable
    return only("value")


# ---- transition columns ----------------------------------------------------------------

def _columns(body: Body, cls: type[Message]) -> dict[str, np.ndarray]:
    if not set(COLUMNS) <= body.keys():
        raise NotApplicable
    return {name: read(body[name]) for name in COLUMNS}


def column_value(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    """One value no actor sends: a negative step, version -2, rho <= 0, an unknown
    controller, an action past ±1, a step both terminal and truncated, a bool byte of 2."""
    cols = _columns(body, cls)
    i = int(rng.integers(cols["reward"].shape[0]))
    name, value = pick(rng, [
        ("step", pick(rng, [-1, -(2**31)])), ("policy_version", pick(rng, [-2, -(2**63)])),
        ("rho", pick(rng, [0.0, -0.0, -1e-45, -2.5])), ("controller", pick(rng, [len(Controller), -1, 2**31 - 1])),
        ("action", pick(rng, [np.nextafter(np.float32(1), np.float32(2)), -1.0000001, 1e30, -3.4028235e38])),
        ("both", True), ("bool_byte", int(rng.integers(2, 256))),
    ])  # fmt: skip
    if name == "both":
        cols["terminal"][i] = cols["truncated"][i] = True
    elif name == "bool_byte":
        name = pick(rng, ["terminal", "truncated"])
        cols[name].view(np.uint8)[i] = value
    else:
        cols[name].reshape(cols[name].shape[0], -1)[i, int(rng.integers(cols[name].size // cols[name].shape[0]))] = value
    for key in ("terminal", "truncated") if name == "both" else (name,):
        body[key] = write(cols[key])
    return only("value")


def column_length(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    """One column with a row more or less than the others (a consistent array)."""
    cols = _columns(body, cls)
    name = pick(rng, list(COLUMNS))
    arr = cols[name]
    body[name] = write(arr[:-1] if rng.random() < 0.5 else np.concatenate([arr, arr[:1]]))
    return only("shape")


def empty_batch(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    for name, arr in _columns(body, cls).items():
        body[name] = write(arr[:0])
    return only("shape")


def row_width(rng: np.random.Generator, body: Body, cls: type[Message]) -> Reasons:
    """Observations (both) or actions of another width than this learner's."""
    cols = _columns(body, cls)
    names = pick(rng, [("observation", "next_observation"), ("action",), ("observation",)])
    width = pick(rng, [0, 1, OBS_DIM - 1, OBS_DIM + 1, 3, 2 * OBS_DIM])
    for name in names:
        arr = cols[name]
        if width == arr.shape[1]:
            width += 1
        new = np.zeros((arr.shape[0], width), np.float32)
        new[:, : min(width, arr.shape[1])] = arr[:, :width]
        body[name] = write(new)
    return only("shape")


TREE_EDITS: dict[str, Edit] = {
    f.__name__: f
    for f in (
        t.version, t.type_name, t.drop_field, t.extra_field, t.wrong_type, t.entry_type, t.deep_nesting,
        t.too_many_values, t.long_string, t.empty_string, t.bytes_key, t.negative_int, t.int_past_max,
        t.int_extreme, t.dtype_swap, t.dtype_not_str, t.nonfinite_array, t.nonfinite_scalar, t.shape_huge,
        t.shape_negative, t.shape_malformed, t.bytes_length, t.reshape, t.not_a_triplet,
        empty_container, list_length, unknown_word, column_value, column_length, empty_batch, row_width,
    )
}  # fmt: skip
"""Every structured edit by name: the generic ones of :mod:`wiretree`, then these."""


def applicable_edits(cls: type[Message], seed: int = 0) -> set[str]:
    """The edits that have something to change in a typical ``cls`` (tried on a few samples)."""
    rng = derive_rng(seed, "fuzz", "applicable", cls.__name__)
    out = set()
    for name, edit in TREE_EDITS.items():
        for _ in range(8):
            try:
                edit(rng, decoded(CODEC.encode(valid_message(rng, cls))), cls)
            except NotApplicable:
                continue
            out.add(name)
            break
    return out


def mutate_tree(rng: np.random.Generator, body: Body, cls: type[Message], name: str | None = None) -> tuple[str, Reasons]:
    """Apply edit ``name`` (or, if None or not applicable, a random applicable one) to ``body``
    in place; return the edit's name and the reasons ``decode(packed(body), cls)`` must give."""
    order = [str(n) for n in rng.permutation(list(TREE_EDITS))]
    for candidate in ([name] if name else []) + order:
        try:
            return candidate, TREE_EDITS[candidate](rng, body, cls)
        except NotApplicable:
            continue
    raise AssertionError("drop_field applies to every message")  # pragma: no cover


__all__ = ["CODEC", "TREE_EDITS", "PolicyWeights", "applicable_edits", "decoded", "derive_rng", "mutate_tree"]
"""The doctest's names too (imported for it alone)."""
