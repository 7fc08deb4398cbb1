"""Transition columns (common/wire/columns.py): one declaration, the wire format unchanged."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from scenaug.common.wire.codec import Codec
from scenaug.common.wire.columns import COLUMNS, TransitionColumns
from scenaug.common.wire.messages import MessageError, Reason, TransitionBatch

OBS, ACT = 34, 2
HEADER = {"actor_id": "a0", "incarnation": "i1", "batch_seq": 2, "first_seq": 8, "config_fingerprint": "fp",
          "policy_generation": "gen"}  # fmt: skip
WIRE_KEYS = {
    "schema_version", "type", "actor_id", "incarnation", "batch_seq", "first_seq", "policy_generation",
    "config_fingerprint", "episode_id", "step", "rho", "policy_version", "observation", "action", "reward",
    "next_observation", "terminal", "truncated", "controller", "mac",
}  # fmt: skip
"""The msgpack keys of a TransitionBatch (schema 3 added the controller column, schema 8 the mac)."""


def columns(n: int = 5, start: int = 0) -> TransitionColumns:
    ids = np.arange(start, start + n)
    return TransitionColumns.of(
        episode_id=ids // 3, step=ids % 3, rho=np.full(n, 1.5), policy_version=np.full(n, -1),
        observation=np.repeat(ids[:, None], OBS, 1), action=np.zeros((n, ACT)), reward=ids * 0.5,
        next_observation=np.repeat(ids[:, None], OBS, 1) + 1, terminal=ids % 3 == 2, truncated=np.zeros(n, bool), controller=np.zeros(n, np.int32),
    )  # fmt: skip


def test_of_casts_every_column_to_its_wire_dtype() -> None:
    cols = columns()
    for name, spec in COLUMNS.items():
        arr = getattr(cols, name)
        assert arr.dtype == spec.dtype and arr.flags.c_contiguous, name
    assert cols.count == 5


def test_split_and_concat_are_inverse() -> None:
    cols = columns(7)
    head, tail = cols.split(3)
    assert (head.count, tail.count) == (3, 4)
    back = TransitionColumns.concat([head, tail])
    for name in COLUMNS:
        np.testing.assert_array_equal(getattr(back, name), getattr(cols, name))
    assert TransitionColumns.concat([cols]) is cols


def test_trusted_batch_is_the_built_batch_on_the_wire() -> None:
    cols = columns()
    trusted = TransitionBatch.trusted(cols, **HEADER)
    built = TransitionBatch.build(**HEADER, **cols.column_dict())
    codec = Codec(OBS, ACT)
    a, b = (msgpack.unpackb(codec.encode(m), raw=False) for m in (trusted, built))
    assert a == b and set(a) == WIRE_KEYS
    back = codec.decode(codec.encode(trusted), TransitionBatch)
    assert back.first_seq == 8 and back.policy_generation == "gen"
    for name in COLUMNS:
        np.testing.assert_array_equal(getattr(back.columns(), name), getattr(cols, name))


def test_a_batch_in_the_old_key_order_still_decodes() -> None:
    """Decoding goes by key: a sender of the previous build interoperates."""
    body = msgpack.unpackb(Codec(OBS, ACT).encode(TransitionBatch.trusted(columns(), **HEADER)), raw=False)
    old_order = ["schema_version", "type", "actor_id", "incarnation", "batch_seq", "first_seq", "episode_id",
                 "step", "rho", "policy_version", "observation", "action", "reward", "next_observation",
                 "terminal", "truncated", "controller", "config_fingerprint", "policy_generation", "mac"]  # fmt: skip
    payload = msgpack.packb({k: body[k] for k in old_order}, use_bin_type=True)
    assert Codec(OBS, ACT).decode(payload, TransitionBatch).count == 5


def test_trusted_skips_checks_and_the_receiver_makes_them() -> None:
    cols = columns()
    bad = TransitionColumns(**{**cols.column_dict(), "truncated": cols.terminal.copy()})
    with pytest.raises(MessageError, match="both"):
        TransitionBatch.build(**HEADER, **bad.column_dict())  # the validating constructor
    payload = Codec(OBS, ACT).encode(TransitionBatch.trusted(bad, **HEADER))
    with pytest.raises(MessageError, match="both") as err:
        Codec(OBS, ACT).decode(payload, TransitionBatch)
    assert err.value.reason is Reason.VALUE


def test_trusted_refuses_missing_or_unknown_header_fields() -> None:
    with pytest.raises(TypeError, match="missing header fields"):
        TransitionBatch.trusted(columns(), actor_id="a0")
    with pytest.raises(TypeError, match="unexpected header fields"):
        TransitionBatch.trusted(columns(), **HEADER, reward=1.0)
