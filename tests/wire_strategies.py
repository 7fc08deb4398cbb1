"""Hypothesis strategies for every wire message: valid instances, drawn field by field.

Unlike :func:`wirefuzz.valid_message` (seeded, for the bulk loops), these let
hypothesis search and shrink: ids of any printable text up to MAX_ID_CHARS, every
finite float32 / float64, counters up to 2**64 - 1, empty maps, 0-d tensors::

    @given(msg=MESSAGES[Control])
    def test_...(msg: Control) -> None: ...
"""

from __future__ import annotations

from typing import Any

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp
from wirefuzz import ACT_DIM, OBS_DIM

from scenaug.common.wire.messages import (
    MAX_DIFFERENCES,
    MAX_ID_BYTES,
    MAX_ID_CHARS,
    MAX_INCARNATION_CHARS,
    MAX_SEQ,
    MAX_STAGE,
    MAX_TEXT_CHARS,
    ConfigJoin,
    Control,
    EvalResult,
    JoinVerdict,
    Message,
    PolicyWeights,
    RunConfig,
    Stats,
    TransitionBatch,
)
from scenaug.common.wire.columns import TransitionColumns
from scenaug.common.wire.vocabulary import OUTCOMES, ROLES, Controller

U64 = 2**64 - 1
ids = st.text(st.characters(exclude_categories=["Cs"]), min_size=1, max_size=MAX_ID_CHARS)
"""Any string field a sender may fill: 1..128 characters, no lone surrogates (they have no UTF-8)."""
key_chunks = st.text(
    st.characters(exclude_categories=["C", "Z"], exclude_characters="*$/#?@"), min_size=1, max_size=MAX_ID_BYTES // 4
) | st.text(st.characters(min_codepoint=0x21, max_codepoint=0x7E, exclude_characters="*$/#?@"), min_size=1,
            max_size=MAX_ID_CHARS)  # fmt: skip
"""Any actor id (or incarnation, up to its own limit) a TransitionBatch may carry: a key chunk
(:func:`~scenaug.common.wire.messages.id_problem`), up to 128 ASCII characters or 200 bytes of any."""
counters = st.integers(0, U64)
f32 = st.floats(width=32, allow_nan=False, allow_infinity=False)
f64 = st.floats(allow_nan=False, allow_infinity=False)


def f32_array(shape: Any) -> st.SearchStrategy[np.ndarray]:
    """Finite float32 arrays; a drawn fill value plus a few drawn elements keeps (8, 34) cheap."""
    return hnp.arrays(np.dtype("<f4"), shape, elements=f32, fill=f32)


@st.composite
def transition_batches(draw: st.DrawFn, max_rows: int = 8) -> TransitionBatch:
    n = draw(st.integers(1, max_rows))
    terminal = draw(hnp.arrays(np.bool_, n))
    columns = TransitionColumns.of(
        episode_id=draw(hnp.arrays(np.int64, n)),
        step=draw(hnp.arrays(np.int32, n, elements=st.integers(0, 2**31 - 1))),
        rho=draw(hnp.arrays(np.float32, n, elements=st.floats(0, exclude_min=True, allow_infinity=False, width=32))),
        policy_version=draw(hnp.arrays(np.int64, n, elements=st.integers(-1, 2**63 - 1))),
        observation=draw(f32_array((n, OBS_DIM))),
        action=draw(hnp.arrays(np.float32, (n, ACT_DIM), elements=st.floats(-1, 1, width=32))),  # the full range
        reward=draw(f32_array(n)),
        next_observation=draw(f32_array((n, OBS_DIM))),
        terminal=terminal,
        truncated=draw(hnp.arrays(np.bool_, n)) & ~terminal,
        controller=draw(hnp.arrays(np.int32, n, elements=st.sampled_from([int(c) for c in Controller]))),
    )
    return TransitionBatch.trusted(
        columns, actor_id=draw(key_chunks), incarnation=draw(key_chunks.filter(lambda s: len(s) <= MAX_INCARNATION_CHARS)),
        batch_seq=draw(counters),
        first_seq=draw(st.integers(0, MAX_SEQ)), config_fingerprint=draw(ids),
        policy_generation=draw(st.just("") | ids),
    )  # fmt: skip


tensor_maps = st.dictionaries(ids, f32_array(hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=4)), max_size=4)

policy_weights = st.builds(
    PolicyWeights, version=counters, learner_generation=ids, learner_session=ids, learner_updates=counters,
    env_steps=counters, tensors=tensor_maps.filter(bool),
)  # fmt: skip

controls = st.builds(
    Control, learner_generation=ids, learner_session=ids, policy_version=st.integers(-1, U64), warmup=st.booleans(),
    stop=st.booleans(), final=st.booleans(), config_fingerprint=ids, stage=st.integers(0, MAX_STAGE),
    credit=st.dictionaries(ids, st.integers(0, MAX_SEQ), max_size=6),
    acked=st.dictionaries(ids, st.integers(0, MAX_SEQ), max_size=6),
)  # fmt: skip

stats = st.builds(
    Stats, role=st.sampled_from(ROLES), sender_id=ids,
    metrics=st.dictionaries(ids, st.integers(-(2**63), U64) | f64 | st.text(max_size=40), max_size=8),
)  # fmt: skip


@st.composite
def eval_results(draw: st.DrawFn) -> EvalResult:
    n, m = draw(st.integers(1, 8)), draw(st.integers(1, 4))

    def vector(k: int) -> np.ndarray:
        return draw(hnp.arrays(np.dtype("<f8"), k, elements=f64))

    return EvalResult(
        policy_version=draw(st.integers(-1, U64)), learner_generation=draw(st.just("") | ids),
        learner_updates=draw(counters), env_steps=draw(counters),
        task_names=tuple(draw(st.lists(ids, min_size=n, max_size=n))), scores=vector(n), mean_score=draw(f64),
        success_rate=vector(n), mean_steps=vector(n),
        outcomes=tuple(draw(st.lists(st.sampled_from(OUTCOMES), min_size=n, max_size=n))),
        trajectories=draw(tensor_maps), validation_names=tuple(draw(st.lists(ids, min_size=m, max_size=m))),
        validation_scores=vector(m), validation_mean=draw(f64),
    )  # fmt: skip


texts = st.text(st.characters(exclude_categories=["C", "Zl", "Zp", "Zs"]) | st.just(" "), max_size=MAX_TEXT_CHARS)
"""Printable text (a config value, a verdict's line): what check_text allows, the empty string included."""
config_values = st.dictionaries(
    st.from_regex(r"[a-z_][a-z0-9_]{0,15}(\.[a-z_][a-z0-9_]{0,15})?", fullmatch=True),
    st.booleans() | st.integers(-MAX_SEQ, MAX_SEQ) | f64 | texts, min_size=1, max_size=12,
)  # fmt: skip

run_configs = st.builds(RunConfig, fingerprint=ids, values=config_values)
config_joins = st.builds(ConfigJoin, source=texts, values=config_values)
join_verdicts = st.builds(JoinVerdict, accepted=st.just(True), fingerprint=ids) | st.builds(
    JoinVerdict, accepted=st.just(False), fingerprint=ids,
    differences=st.lists(texts.filter(bool), min_size=1, max_size=MAX_DIFFERENCES).map(tuple),
)  # fmt: skip


MESSAGES: dict[type[Message], st.SearchStrategy[Any]] = {
    TransitionBatch: transition_batches(), PolicyWeights: policy_weights, Control: controls, Stats: stats,
    EvalResult: eval_results(), RunConfig: run_configs, ConfigJoin: config_joins, JoinVerdict: join_verdicts,
}  # fmt: skip
"""A strategy of valid instances for every wire message type."""
