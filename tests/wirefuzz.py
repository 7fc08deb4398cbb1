"""Seeded valid wire messages and byte-level edits of them, for the fuzz tests and bench/fuzz_wire.py.

Every draw comes from a numpy Generator (``derive_rng(seed, "fuzz", ...)``), so one
seed replays a run exactly. :func:`valid_message` builds a valid instance of any
wire message class, varied in size and content, edge values included (actions of
exactly ±1, float32 extremes, -0.0, subnormals, non-ASCII ids);
:func:`mutate_bytes` edits an encoded payload (bit flips, interesting bytes,
truncation, insertion, deletion, duplication, and splicing of two messages);
:func:`receive` decodes a payload as a receiver does and checks the outcome. The
structural edits of the decoded tree are in :mod:`wiretree` and :mod:`wireedits`::

    rng = derive_rng(0, "fuzz")
    payload = CODEC.encode(valid_message(rng, Stats))
    hostile = mutate_bytes(rng, payload, corpus(0))
    receive(hostile, Stats, None, "bytes")   # its rejection reason, or None; a crash raises

    >>> rng = derive_rng(0, "doctest")
    >>> [type(valid_message(rng, cls)).__name__ == cls.__name__ for cls in MESSAGE_TYPES]
    [True, True, True, True, True, True, True, True]
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import msgpack
import numpy as np

from scenaug.common.seeding import derive_rng
from scenaug.common.wire.messages import (
    MAX_DIFFERENCES,
    MAX_ID_CHARS,
    MAX_METRIC_NAME_CHARS,
    MAX_SEQ,
    MAX_STAGE,
    MAX_TEXT_CHARS,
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
from scenaug.common.wire.codec import Codec
from scenaug.common.wire.columns import TransitionColumns
from scenaug.common.wire.vocabulary import OUTCOMES, ROLES, Controller

__all__ = ["derive_rng"]

OBS_DIM, ACT_DIM = 34, 2
CODEC = Codec(OBS_DIM, ACT_DIM)
FINGERPRINT = "f00dfeedcafebeef"
MESSAGE_TYPES: tuple[type[Message], ...] = (
    TransitionBatch, PolicyWeights, Control, Stats, EvalResult, RunConfig, ConfigJoin, JoinVerdict,
)  # fmt: skip
MAX_ROWS = 32
"""Rows of a generated batch: small, so that 10k batches take seconds."""

_ID_CHARS = "abcdefghijklmnopqrstuvwxyz0123456789-_.:é中"
"""No ``/``: an actor id or an incarnation is one key chunk (common/wire/messages.py ``id_problem``)."""
F32_EDGES = np.array([0.0, -0.0, 1e-45, -1e-45, 3.4028235e38, -3.4028235e38, 1.0, -1.0], np.float32)


def pick(rng: np.random.Generator, items: Sequence[Any]) -> Any:
    return items[int(rng.integers(len(items)))]


def ident(rng: np.random.Generator, longest: int = 12) -> str:
    """A valid id: 1..``longest`` characters, some of them not ASCII."""
    n = 1 + int(rng.integers(longest))
    return "".join(pick(rng, _ID_CHARS) for _ in range(n))


def _floats(rng: np.random.Generator, shape: tuple[int, ...], scale: float = 3.0) -> np.ndarray:
    """Finite float32 values; one in ten arrays also holds edge values (extremes, -0.0, subnormals)."""
    arr = rng.normal(0.0, scale, shape).astype(np.float32)
    if arr.size and rng.random() < 0.1:
        flat = arr.reshape(-1)
        at = rng.integers(0, flat.size, min(flat.size, 3))
        flat[at] = rng.choice(F32_EDGES, at.size)
    return arr


def valid_batch(
    rng: np.random.Generator, *, actor_id: str = "a0", incarnation: str = "i0", first_seq: int = 0,
    n: int | None = None, fingerprint: str = FINGERPRINT,
) -> TransitionBatch:  # fmt: skip
    """A valid batch of ``n`` (default 1..MAX_ROWS) rows starting at ``first_seq``."""
    n = 1 + int(rng.integers(MAX_ROWS)) if n is None else n
    terminal = rng.random(n) < 0.1
    action = np.clip(rng.uniform(-1.2, 1.2, (n, ACT_DIM)), -1.0, 1.0)  # exact ±1 about 1 in 6
    columns = TransitionColumns.of(
        episode_id=rng.integers(0, 1 << 40, n), step=rng.integers(0, 500, n), rho=rng.uniform(0.05, 3.0, n),
        policy_version=rng.integers(-1, 100, n), observation=_floats(rng, (n, OBS_DIM)), action=action,
        reward=_floats(rng, (n,)), next_observation=_floats(rng, (n, OBS_DIM)), terminal=terminal,
        truncated=~terminal & (rng.random(n) < 0.05), controller=rng.integers(0, len(Controller), n),
    )  # fmt: skip
    # Built as an actor builds it (unchecked): the receiver's checks are the test.
    return TransitionBatch.trusted(
        columns, actor_id=actor_id, incarnation=incarnation, batch_seq=int(rng.integers(0, 1 << 20)),
        first_seq=first_seq, config_fingerprint=fingerprint, policy_generation=pick(rng, ["", "g0", ident(rng)]),
    )  # fmt: skip


def _tensors(rng: np.random.Generator) -> dict[str, np.ndarray]:
    """1..4 float32 arrays of 0..3 dimensions (a 0 side now and then)."""
    out = {}
    for _ in range(1 + int(rng.integers(4))):
        shape = tuple(int(d) for d in rng.integers(0 if rng.random() < 0.1 else 1, 6, int(rng.integers(4))))
        out[ident(rng)] = _floats(rng, shape)
    return out


def valid_weights(rng: np.random.Generator) -> PolicyWeights:
    return PolicyWeights(
        version=int(rng.integers(0, 1 << 40)), learner_generation=ident(rng), learner_session=ident(rng),
        learner_updates=int(rng.integers(0, 1 << 40)), env_steps=int(rng.integers(0, 1 << 40)), tensors=_tensors(rng),
    )  # fmt: skip


def valid_control(rng: np.random.Generator) -> Control:
    return Control(
        learner_generation=ident(rng), learner_session=ident(rng), policy_version=int(rng.integers(-1, 1 << 30)),
        warmup=bool(rng.random() < 0.5), stop=bool(rng.random() < 0.2), final=bool(rng.random() < 0.1),
        config_fingerprint=FINGERPRINT, stage=int(rng.integers(0, MAX_STAGE + 1)),
        credit={ident(rng): int(rng.integers(0, MAX_SEQ)) for _ in range(int(rng.integers(6)))},
        acked={ident(rng): int(rng.integers(0, MAX_SEQ)) for _ in range(int(rng.integers(6)))},
    )  # fmt: skip


def valid_stats(rng: np.random.Generator) -> Stats:
    """Metrics of every kind, at least one float (the nonfinite edits need one)."""
    metrics: dict[str, float | int | str] = {"m/float": float(rng.normal())}
    for _ in range(int(rng.integers(8))):
        kind = int(rng.integers(3))
        value = float(rng.normal(0, 1e6)) if kind == 0 else int(rng.integers(-(1 << 62), 1 << 62)) if kind == 1 else ident(rng)
        metrics[f"{pick(rng, ROLES)}/{ident(rng)}"] = value
    return Stats(role=pick(rng, ROLES), sender_id=ident(rng), metrics=metrics)


def valid_eval(rng: np.random.Generator) -> EvalResult:
    n, m = 1 + int(rng.integers(8)), 1 + int(rng.integers(5))
    trajectories = {f"{ident(rng)}/xy": _floats(rng, (int(rng.integers(0, 6)), 2)) for _ in range(int(rng.integers(3)))}
    return EvalResult(
        policy_version=int(rng.integers(-1, 1 << 30)), learner_generation=pick(rng, ["", ident(rng)]),
        learner_updates=int(rng.integers(0, 1 << 30)), env_steps=int(rng.integers(0, 1 << 30)),
        task_names=tuple(ident(rng) for _ in range(n)), scores=rng.normal(size=n), mean_score=float(rng.normal()),
        success_rate=rng.random(n), mean_steps=rng.uniform(0, 500, n),
        outcomes=tuple(pick(rng, OUTCOMES) for _ in range(n)), trajectories=trajectories,
        validation_names=tuple(f"val/{i:02d}" for i in range(m)), validation_scores=rng.normal(size=m),
        validation_mean=float(rng.normal()),
    )  # fmt: skip


_KEY_CHARS = "abcdefghijklmnopqrstuvwxyz_0123456789"


def config_key(rng: np.random.Generator) -> str:
    """A ``section.key`` (or a bare ``name``) as a flat config spells it."""
    def word() -> str:
        return pick(rng, _KEY_CHARS[:27]) + "".join(pick(rng, _KEY_CHARS) for _ in range(int(rng.integers(12))))
    return word() if rng.random() < 0.1 else f"{word()}.{word()}"


def config_values(rng: np.random.Generator) -> dict[str, bool | int | float | str]:
    """1..40 flat config values of every kind, at least one float (the nonfinite edits need one);
    strings up to MAX_TEXT_CHARS (a map path), some empty."""
    values: dict[str, bool | int | float | str] = {config_key(rng): float(rng.normal(0, 10))}
    for _ in range(int(rng.integers(40))):
        kind = int(rng.integers(4))
        value: bool | int | float | str = (
            bool(rng.random() < 0.5) if kind == 0 else int(rng.integers(-MAX_SEQ, MAX_SEQ)) if kind == 1
            else float(rng.normal(0, 1e6)) if kind == 2
            else pick(rng, ["", ident(rng), "x" * int(rng.integers(MAX_TEXT_CHARS + 1))])
        )  # fmt: skip
        values[config_key(rng)] = value
    return values


def valid_run_config(rng: np.random.Generator) -> RunConfig:
    return RunConfig(fingerprint=pick(rng, [FINGERPRINT, ident(rng)]), values=config_values(rng))


def valid_config_join(rng: np.random.Generator) -> ConfigJoin:
    return ConfigJoin(source=pick(rng, ["", "sac_saug", ident(rng)]), values=config_values(rng), tag="9f2c01ab9f2c01ab")


def valid_join_verdict(rng: np.random.Generator) -> JoinVerdict:
    refused = tuple(f"{config_key(rng)}: {ident(rng)} (learner) vs {ident(rng)} (a0)"
                    for _ in range(int(rng.integers(MAX_DIFFERENCES + 1))))  # fmt: skip
    return JoinVerdict(accepted=not refused, fingerprint=pick(rng, [FINGERPRINT, ident(rng)]), differences=refused,
                       batch_key="" if refused else "ab" * 32)  # fmt: skip


_BUILDERS: dict[type[Message], Callable[[np.random.Generator], Message]] = {
    TransitionBatch: valid_batch, PolicyWeights: valid_weights, Control: valid_control, Stats: valid_stats,
    EvalResult: valid_eval, RunConfig: valid_run_config, ConfigJoin: valid_config_join, JoinVerdict: valid_join_verdict,
}  # fmt: skip


def valid_message(rng: np.random.Generator, cls: type[Message]) -> Message:
    """A valid instance of ``cls`` drawn from ``rng``."""
    return _BUILDERS[cls](rng)


def decoded(payload: bytes) -> dict[str, Any]:
    """The msgpack map of an encoded message, as the codec's reader sees it."""
    body = msgpack.unpackb(payload, raw=False)
    assert isinstance(body, dict)
    return body


def packed(body: dict[Any, Any]) -> bytes:
    return msgpack.packb(body, use_bin_type=True)


def receive(payload: bytes, cls: type[Message], expect: frozenset[str] | None, what: str) -> str | None:
    """Decode as a receiver does and check the outcome; the rejection's reason, or None if accepted.

    ``expect``: the reasons the edit must cause, ``frozenset()`` if it must be accepted,
    None if either. Any exception but MessageError propagates: that is a crash."""
    try:
        msg = CODEC.decode(payload, cls)
    except MessageError as err:
        assert err.reason is not Reason.INTERNAL, f"{what}: a gap in the checks: {err}"
        assert "\n" not in str(err) and str(err), what
        assert expect is None or err.reason.value in expect, f"{what}: {err} ({err.reason.value}), expected {expect}"
        return str(err.reason.value)
    assert type(msg) is cls, what
    assert expect is None or not expect, f"{what}: accepted, expected a rejection {set(expect)}"
    again = CODEC.encode(msg)  # what a receiver accepts is a valid message: it encodes and decodes again
    assert CODEC.encode(CODEC.decode(again, cls)) == again, what
    return None


# ---- byte-level edits -----------------------------------------------------------------

INTERESTING = bytes([0x00, 0x01, 0x7F, 0x80, 0xFF, 0xC0, 0xC1, 0xC2, 0xC3, 0xCB, 0xD9, 0xDC, 0xDD, 0xDE, 0xDF, 0x90])
"""Byte values that mean something to msgpack (nil, never-used 0xc1, 32-bit headers, ...)."""
ByteEdit = Callable[[np.random.Generator, bytearray, Sequence[bytes]], bytearray]


def _at(rng: np.random.Generator, data: bytearray | bytes) -> int:
    return int(rng.integers(len(data) + 1))


def _flip(rng: np.random.Generator, data: bytearray, _: Sequence[bytes]) -> bytearray:
    for _i in range(1 + int(rng.integers(8))):
        if data:
            data[int(rng.integers(len(data)))] ^= 1 << int(rng.integers(8))
    return data


def _interesting(rng: np.random.Generator, data: bytearray, _: Sequence[bytes]) -> bytearray:
    if data:
        data[int(rng.integers(len(data)))] = pick(rng, INTERESTING)
    return data


def _truncate(rng: np.random.Generator, data: bytearray, _: Sequence[bytes]) -> bytearray:
    return data[: _at(rng, data)]


def _insert(rng: np.random.Generator, data: bytearray, _: Sequence[bytes]) -> bytearray:
    i = _at(rng, data)
    return data[:i] + rng.bytes(1 + int(rng.integers(16))) + data[i:]


def _delete(rng: np.random.Generator, data: bytearray, _: Sequence[bytes]) -> bytearray:
    i = _at(rng, data)
    return data[:i] + data[i + 1 + int(rng.integers(16)) :]


def _duplicate(rng: np.random.Generator, data: bytearray, _: Sequence[bytes]) -> bytearray:
    i, j = sorted((_at(rng, data), _at(rng, data)))
    k = _at(rng, data)
    return data[:k] + data[i:j] + data[k:]


def _splice(rng: np.random.Generator, data: bytearray, others: Sequence[bytes]) -> bytearray:
    """Replace a range of ``data`` by a range of another message."""
    other = pick(rng, others)
    i, j = _at(rng, other), _at(rng, other)
    k = _at(rng, data)
    return data[:k] + other[min(i, j) : max(i, j)] + data[k + int(rng.integers(65)) :]


def _crossover(rng: np.random.Generator, data: bytearray, others: Sequence[bytes]) -> bytearray:
    """The head of one message and the tail of another (or both whole: extra data)."""
    other = pick(rng, others)
    if rng.random() < 0.2:
        return data + other
    return data[: _at(rng, data)] + bytearray(other[_at(rng, other) :])


BYTE_EDITS: dict[str, ByteEdit] = {
    "flip": _flip, "interesting": _interesting, "truncate": _truncate, "insert": _insert, "delete": _delete,
    "duplicate": _duplicate, "splice": _splice, "crossover": _crossover,
}  # fmt: skip


def mutate_bytes(rng: np.random.Generator, data: bytes, others: Sequence[bytes]) -> bytes:
    """1..4 byte-level edits of ``data``; ``others`` are encoded messages to splice from."""
    out = bytearray(data)
    for _ in range(1 + int(rng.integers(4))):
        out = BYTE_EDITS[pick(rng, list(BYTE_EDITS))](rng, out, others)
    return bytes(out)


def corpus(seed: int, per_type: int = 4) -> list[bytes]:
    """Encoded valid messages of every type, to splice from and to seed atheris with."""
    rng = derive_rng(seed, "fuzz", "corpus")
    return [CODEC.encode(valid_message(rng, cls)) for cls in MESSAGE_TYPES for _ in range(per_type)]


def too_long(rng: np.random.Generator) -> str:
    """A string one or more characters past every limit an id or a name has (MAX_ID_CHARS,
    MAX_METRIC_NAME_CHARS for a Stats metrics key), and within MAX_TEXT_CHARS."""
    return pick(rng, "xé中") * (max(MAX_ID_CHARS, MAX_METRIC_NAME_CHARS) + 1 + int(rng.integers(200)))
