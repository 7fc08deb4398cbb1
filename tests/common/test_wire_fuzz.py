"""Fuzzing the decoder and validator of every wire message (issue 12): 19,200 seeded payloads
and a few hundred hypothesis examples, 0 crashes, every rejection with the reason its edit causes.

A crash is any exception other than MessageError out of ``Codec.decode``, or a
MessageError of reason ``internal`` (the codec's name for an exception no check
anticipated). The learner's path for transitions, replay included, is fuzzed in
tests/learner/fleet/test_ingest_fuzz.py; the engines are tests/wirefuzz.py and tests/wiretree.py.
"""

from __future__ import annotations

from collections import Counter

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from wire_strategies import MESSAGES
from wirefuzz import CODEC, MESSAGE_TYPES, corpus, decoded, derive_rng, mutate_bytes, packed, receive, valid_message
from wireedits import TREE_EDITS, applicable_edits, mutate_tree
from wiretree import BAD_VERSIONS, NANS_F8, float_paths, poison

from scenaug.common.wire.codec import RejectionCounter
from scenaug.common.wire.messages import (
    SCHEMA_VERSION,
    Control,
    JoinVerdict,
    Message,
    MessageError,
    Reason,
    TransitionBatch,
)

FUZZ_SEED = 12
PER_TYPE = 2_400
"""Seeded payloads per message type: 19,200 in all (8 types), half tree edits and half byte edits."""
FUZZ = settings(derandomize=True, database=None, deadline=None, suppress_health_check=[HealthCheck.too_slow])
"""Deterministic in CI: derandomized, no example database."""
NAMES = [cls.__name__ for cls in MESSAGE_TYPES]


@pytest.mark.slow
@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=NAMES)
def test_seeded_edits_of_every_type_are_rejections_with_their_reason(cls: type[Message]) -> None:
    rng = derive_rng(FUZZ_SEED, "fuzz", "decode", cls.__name__)
    others = corpus(FUZZ_SEED)
    counter = RejectionCounter()
    edits: Counter[str] = Counter()
    reasons: Counter[str | None] = Counter()
    for i in range(PER_TYPE):
        payload = CODEC.encode(valid_message(rng, cls))
        if i % 2:
            body = decoded(payload)
            name, expect = mutate_tree(rng, body, cls)
            payload = packed(body)
        else:
            name, expect, payload = "bytes", None, mutate_bytes(rng, payload, others)
        edits[name] += 1
        reason = receive(payload, cls, expect, f"{cls.__name__} {name} #{i}")
        reasons[reason] += 1
        if reason is not None:
            counter.record("fuzz", MessageError(Reason(reason), name))
    assert sum(edits.values()) == PER_TYPE
    assert set(edits) == applicable_edits(cls, FUZZ_SEED) | {"bytes"}, "every edit that applies ran"
    assert counter.total == PER_TYPE - reasons[None] and counter.by_reason() == {
        r: n for r, n in reasons.items() if r is not None
    }


@pytest.mark.slow
@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=NAMES)
@settings(FUZZ, max_examples=40)
@given(data=st.data())
def test_every_message_type_round_trips_byte_for_byte(cls: type[Message], data: st.DataObject) -> None:
    msg = data.draw(MESSAGES[cls])
    payload = CODEC.encode(msg)
    assert CODEC.encode(CODEC.decode(payload, cls)) == payload


@pytest.mark.slow
@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=NAMES)
@settings(FUZZ, max_examples=80)
@given(data=st.data(), edit=st.sampled_from(sorted(TREE_EDITS)), seed=st.integers(0, 2**32 - 1))
def test_hypothesis_tree_edits_are_rejections_with_their_reason(
    cls: type[Message], data: st.DataObject, edit: str, seed: int
) -> None:
    body = decoded(CODEC.encode(data.draw(MESSAGES[cls])))
    name, expect = mutate_tree(np.random.default_rng(seed), body, cls, edit)
    receive(packed(body), cls, expect, name)


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=NAMES)
@settings(FUZZ, max_examples=40)
@given(data=st.data(), seed=st.integers(0, 2**32 - 1))
def test_hypothesis_byte_edits_raise_only_message_error(cls: type[Message], data: st.DataObject, seed: int) -> None:
    payload = CODEC.encode(data.draw(MESSAGES[cls]))
    receive(mutate_bytes(np.random.default_rng(seed), payload, corpus(FUZZ_SEED, 1)), cls, None, "bytes")


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=NAMES)
def test_nan_and_inf_in_every_float_field_and_array_are_nonfinite_rejections(cls: type[Message]) -> None:
    rng = derive_rng(FUZZ_SEED, "fuzz", "nonfinite", cls.__name__)
    payload = CODEC.encode(valid_message(rng, cls))
    paths = float_paths(decoded(payload), cls)
    assert paths or cls in (Control, JoinVerdict)  # they carry no float
    for path in paths:
        for value in map(float, NANS_F8):  # quiet, negative, signalling NaN; +inf, -inf
            body = decoded(payload)
            poison(rng, body, path, value)
            receive(packed(body), cls, frozenset({"nonfinite"}), f"{path} = {value}")


@pytest.mark.parametrize("cls", MESSAGE_TYPES, ids=NAMES)
@pytest.mark.parametrize("version", BAD_VERSIONS, ids=repr)
def test_every_wrong_schema_version_is_a_version_rejection(cls: type[Message], version: object) -> None:
    body = decoded(CODEC.encode(valid_message(derive_rng(FUZZ_SEED, "fuzz", "version", cls.__name__), cls)))
    if version == "missing":
        del body["schema_version"]
    else:
        body["schema_version"] = version
    receive(packed(body), cls, frozenset({"version"}), f"schema_version {version!r}")


# ---- regressions: what the fuzzing found --------------------------------------------


@pytest.mark.parametrize("payload", [b"\xde", b"\xde\x00", b"\xdf\x00\x00", b"\xdf\x00\x00\x00"])
def test_a_lone_map_header_is_a_truncated_rejection(payload: bytes) -> None:
    """msgpack's unpacker raised BufferFull for a map16/map32 head cut inside its length,
    and the codec reported it as ``internal``."""
    with pytest.raises(MessageError) as info:
        CODEC.decode(payload, TransitionBatch)
    assert info.value.reason is Reason.TRUNCATED and str(info.value) == f"truncated: {len(payload)} bytes end mid-message"


@pytest.mark.parametrize("version", [float(SCHEMA_VERSION), float(2**53 + SCHEMA_VERSION) - 2**53])
def test_a_schema_version_that_only_compares_equal_is_refused(version: object) -> None:
    """``7.0 == 7`` (SCHEMA_VERSION as a float): a float version used to pass the version check."""
    rng = derive_rng(FUZZ_SEED, "fuzz", "version")
    body = decoded(CODEC.encode(valid_message(rng, TransitionBatch)))
    body["schema_version"] = version
    with pytest.raises(MessageError) as info:
        CODEC.decode(msgpack.packb(body, use_bin_type=True), TransitionBatch)
    assert info.value.reason is Reason.VERSION and str(info.value).startswith("schema_version: got ")
