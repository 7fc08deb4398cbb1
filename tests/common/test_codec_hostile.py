"""Hostile payloads (issue 8): whatever a client sends, decode raises MessageError, cheaply.

Reasons are compared as strings so that these tests also run, and fail for the
reason they guard against, on a codec that predates ``structure`` and ``internal``.
"""

from __future__ import annotations

import tracemalloc
from collections.abc import Callable

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from scenaug.common.wire.codec import Codec
from scenaug.common.wire.messages import (
    Control,
    EvalResult,
    Message,
    MessageError,
    PolicyWeights,
    Reason,
    Stats,
    TransitionBatch,
)

OBS, ACT = 34, 2
ZERO_ITEMSIZE = ["|V0", "<U0", "|S0"]
HUGE_SHAPE = [0, 2**31 - 1, 2**31 - 1, 2**31 - 1]

encode = Codec().encode  # the default limits



def make_batch(n: int = 8) -> TransitionBatch:
    rng = np.random.default_rng(0)
    return TransitionBatch.build(
        actor_id="a0", incarnation="i1", batch_seq=0, first_seq=0, episode_id=np.zeros(n), step=np.arange(n),
        rho=np.ones(n), policy_version=np.zeros(n), observation=rng.random((n, OBS)), action=rng.random((n, ACT)),
        reward=rng.random(n), next_observation=rng.random((n, OBS)), terminal=np.zeros(n, bool),
        truncated=np.zeros(n, bool), controller=np.zeros(n, np.int32), config_fingerprint="fp",
    )  # fmt: skip


def make_eval() -> EvalResult:
    return EvalResult(
        policy_version=3, learner_generation="g", learner_updates=10, env_steps=12, task_names=("t0", "t1"),
        scores=np.zeros(2), mean_score=0.0, success_rate=np.ones(2), mean_steps=np.full(2, 5.0),
        outcomes=("reached", "timeout"), trajectories={"t0/xy": np.zeros((3, 2), np.float32)},
        validation_names=("val/00",), validation_scores=np.zeros(1), validation_mean=0.0,
    )  # fmt: skip


SAMPLES: list[Message] = [
    make_batch(),
    PolicyWeights(version=1, learner_generation="g", learner_session="s", learner_updates=2, env_steps=3,
                  tensors={"pi.w": np.ones((2, 3), np.float32), "pi.b": np.zeros(3, np.float32)}),
    Control(learner_generation="g", learner_session="s", policy_version=1, warmup=False, stop=False, final=False,
            config_fingerprint="fp", credit={"t0": 64, "t1": 128}, acked={"t0": 32}),
    Stats(role="learner", sender_id="learner", metrics={"learner/loss": 0.5, "n": 3, "s": "x"}),
    make_eval(),
]  # fmt: skip


def body_of(msg: Message) -> dict:
    return msgpack.unpackb(encode(msg), raw=False)


def pack(body: dict) -> bytes:
    return msgpack.packb(body, use_bin_type=True)


def with_field(field: str, raw_field: bytes, msg: Message | None = None) -> bytes:
    """A valid encoded message whose ``field`` is replaced by raw msgpack bytes."""
    body = body_of(msg or make_batch())
    body[field] = None
    data = pack(body)
    marker = msgpack.packb(field) + b"\xc0"  # the key, then nil
    assert data.count(marker) == 1
    return data.replace(marker, msgpack.packb(field) + raw_field)


def msgpack_array(n: int, items: bytes) -> bytes:
    """Header of an n-element msgpack array followed by ``items`` (built without Python lists)."""
    return b"\xdd" + n.to_bytes(4, "big") + items


def reject(data: bytes, codec: Codec | None = None, expected: type[Message] | None = None) -> MessageError:
    with pytest.raises(MessageError) as info:
        (codec or Codec(OBS, ACT)).decode(data, expected)
    assert isinstance(info.value.reason, Reason) and "\n" not in str(info.value)
    return info.value


# ---- item 2: dtypes and shapes never reach numpy unchecked ------------------------------


@pytest.mark.parametrize("dtype", ZERO_ITEMSIZE)
def test_zero_itemsize_dtype_is_a_dtype_rejection(dtype: str) -> None:
    body = body_of(make_batch())
    body["episode_id"] = [dtype, [8], b""]
    err = reject(pack(body), expected=TransitionBatch)
    assert err.reason == "dtype" and str(err).startswith("episode_id: dtype ")


def test_huge_shape_of_an_empty_array_is_a_shape_rejection() -> None:
    body = body_of(make_batch())
    body["episode_id"] = ["<i8", HUGE_SHAPE, b""]
    data = pack(body)
    assert len(data) < 3000  # the 2,731-byte payload of issue 8, now with a config fingerprint
    err = reject(data, expected=TransitionBatch)
    assert err.reason == "shape" and str(err).startswith("episode_id: shape (0, 2147483647")


@pytest.mark.parametrize(
    "msg, field",
    [(make_batch(), name) for name, kind in TransitionBatch.WIRE_KINDS.items() if kind == "array"]
    + [(make_eval(), "scores"), (make_eval(), "mean_steps")],
    ids=lambda v: v if isinstance(v, str) else type(v).__name__,
)
@pytest.mark.parametrize("dtype", [*ZERO_ITEMSIZE, "|V8", "<c8", "<M8[s]", "(100000000,)<f4", "<f4,<f4", "|O", "\n"])
def test_every_array_field_allows_its_schema_dtype_only(msg: Message, field: str, dtype: str) -> None:
    body = body_of(msg)
    _, shape, data = body[field]
    body[field] = [dtype, shape, data]
    err = reject(pack(body))
    assert err.reason == "dtype" and str(err).startswith(f"{field}: dtype ")


@pytest.mark.parametrize("field", ["tensors", "trajectories"])
def test_array_maps_allow_float32_only(field: str) -> None:
    msg = SAMPLES[1] if field == "tensors" else make_eval()
    body = body_of(msg)
    key = next(iter(body[field]))
    body[field][key] = ["|V0", [3], b""]
    err = reject(pack(body))
    assert err.reason == "dtype" and str(err).startswith(f"{field}[{key!r}]: dtype |V0, expected <f4")


def test_wire_dtype_tables_cover_exactly_the_array_fields() -> None:
    for cls in (TransitionBatch, PolicyWeights, Control, Stats, EvalResult):
        arrays = {n for n, kind in cls.WIRE_KINDS.items() if kind in ("array", "array_dict")}
        assert set(cls.WIRE_DTYPES) == arrays, cls.__name__


def test_a_payload_that_is_not_bytes_is_an_internal_rejection() -> None:
    err = reject(12345)  # type: ignore[arg-type]
    assert err.reason == "internal" and "TypeError" in str(err)


# ---- item 3: no payload amplifies in memory --------------------------------------------

EMPTY_LISTS = 16_700_000
BOMBS: dict[str, Callable[[], bytes]] = {
    "top_level_empty_lists": lambda: msgpack_array(EMPTY_LISTS, b"\x90" * EMPTY_LISTS),
    "empty_lists_in_a_field": lambda: with_field("episode_id", msgpack_array(EMPTY_LISTS, b"\x90" * EMPTY_LISTS)),
    "chunks_of_empty_lists": lambda: with_field(
        "episode_id", msgpack_array(278, (b"\xdc" + (60_000).to_bytes(2, "big") + b"\x90" * 60_000) * 278)
    ),
    "uncached_ints": lambda: with_field("episode_id", msgpack_array(5_500_000, b"\xcd\x01\x2c" * 5_500_000)),
    "empty_maps_in_a_metric": lambda: with_field(
        "metrics", b"\x81\xa1m" + msgpack_array(EMPTY_LISTS, b"\x80" * EMPTY_LISTS), SAMPLES[3]
    ),
    "nested_preallocations": lambda: with_field(
        "episode_id", (b"\xdd" + (1_000_000).to_bytes(4, "big")) * 500 + b"\xc0" * 1_000_000
    ),
}


@pytest.mark.slow
@pytest.mark.parametrize("name", BOMBS)
def test_bombs_are_rejected_within_a_few_megabytes(name: str) -> None:
    data = BOMBS[name]()
    assert len(data) <= 16 * 1024 * 1024
    codec = Codec(OBS, ACT)
    tracemalloc.start()
    try:
        err = reject(data, codec)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert peak < 8 * 1024 * 1024, f"decoding {len(data)} bytes peaked at {peak / 1e6:.0f} MB"
    want = "garbage" if name.startswith("top_level") else "structure"
    assert err.reason == want, str(err)
    if want == "structure":
        assert str(err).startswith(("episode_id: ", "metrics: "))


def test_too_deep_nesting_is_a_structure_rejection() -> None:
    err = reject(with_field("metrics", b"\x81\xa1m" + b"\x91" * 50 + b"\x01", SAMPLES[3]))
    assert err.reason == "structure" and str(err).startswith("metrics: nested deeper")


def test_valid_messages_still_round_trip_at_the_limits() -> None:
    metrics = {f"m/{i}": float(i) for i in range(20_000)}  # 40,001 values: well inside the budget
    stats = Stats(role="learner", sender_id="learner", metrics=metrics)
    assert Codec().decode(encode(stats), Stats) == stats


# ---- byte-level mutations: MessageError, and nothing else --------------------------------

ENCODED = [encode(m) for m in SAMPLES]


@st.composite
def mutated(draw: st.DrawFn) -> bytes:
    data = bytearray(draw(st.sampled_from(ENCODED)))
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, max(0, len(data) - 1)))
        how = draw(st.sampled_from(["truncate", "flip", "insert", "splice", "delete"]))
        if how == "truncate":
            del data[i:]
        elif how == "flip" and data:
            data[i] ^= draw(st.integers(1, 255))
        elif how == "insert":
            data[i:i] = draw(st.binary(min_size=1, max_size=8))
        elif how == "splice":
            other = draw(st.sampled_from(ENCODED))
            j = draw(st.integers(0, len(other) - 1))
            data[i : i + draw(st.integers(0, 64))] = other[j : j + draw(st.integers(1, 64))]
        else:
            del data[i : i + draw(st.integers(1, 16))]
    return bytes(data)


@settings(max_examples=300, deadline=None)
@given(data=mutated())
def test_mutated_payloads_raise_only_message_error(data: bytes) -> None:
    try:
        msg = Codec(OBS, ACT).decode(data)
    except MessageError as err:
        assert isinstance(err.reason, Reason) and "\n" not in str(err)
    else:
        assert isinstance(msg, Message)
