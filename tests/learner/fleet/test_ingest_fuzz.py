"""Fuzzing the learner's transition path (issue 12): 12,000 seeded hostile payloads and a few
hundred hypothesis-chosen streams through the real decode -> validate -> ingest -> ReplayBuffer.

After every payload the rig (tests/ingestfuzz.py) checks that nothing escaped
``Ingest.accept``, that a rejection was counted once under the reason its edit
must cause (never ``internal``), that accepted + rejected = offered, and that
replay holds only valid rows, the newest being the accepted batch.
"""

from __future__ import annotations

import logging
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from ingestfuzz import ACTORS, STEP_KINDS, IngestRig
from wirefuzz import CODEC, FINGERPRINT, decoded, derive_rng, packed, valid_batch
from wireedits import TREE_EDITS, applicable_edits

from scenaug.common.wire.messages import Reason, TransitionBatch
from scenaug.learner.fleet.ingest import Ingest
from scenaug.learner.replay.uniform import ReplayBuffer

FUZZ_SEED = 12
PAYLOADS = 12_000
INGEST_REASONS = {"duplicate", "sequence", "config", "sender"}
"""The reasons only ingest gives (the codec gives the others)."""


@pytest.fixture(autouse=True)
def _quiet(caplog: pytest.LogCaptureFixture) -> None:
    """One warning per (sender, reason) is the counter's design; here they are only noise."""
    caplog.set_level(logging.ERROR)


@pytest.mark.slow
def test_twelve_thousand_hostile_payloads_leave_replay_valid_and_every_rejection_counted() -> None:
    rig = IngestRig(seed=FUZZ_SEED)
    rig.run(PAYLOADS)  # each payload is checked as it goes (IngestRig.offer)
    assert rig.offered >= PAYLOADS and set(rig.steps) == set(STEP_KINDS)
    assert set(rig.edits) == applicable_edits(TransitionBatch, FUZZ_SEED), "every edit of a batch ran"
    reasons = rig.ingest.rejections.by_reason()
    assert INGEST_REASONS <= reasons.keys() and "internal" not in reasons
    assert sum(reasons.values()) + rig.accepted == rig.offered
    assert rig.ingest.duplicates == reasons["duplicate"]
    # Exactly once, per identity: the learner's position and row count are the model's,
    # and every sequence number below the position was stored once or counted as a gap.
    learner = {ident: (s.next_seq, s.accepted, s.next_seq - s.gaps) for ident, s in rig.ingest.identities.items()}
    model = {ident: (s.next_seq, s.stored, s.stored) for ident, s in rig.streams.items() if s.stored}
    assert learner == model


@pytest.mark.slow
@settings(derandomize=True, database=None, deadline=None, max_examples=60,
          suppress_health_check=[HealthCheck.too_slow])  # fmt: skip
@given(steps=st.lists(st.tuples(st.sampled_from([*STEP_KINDS, *(f"tree:{n}" for n in TREE_EDITS)]),
                                st.integers(0, len(ACTORS) - 1), st.integers(0, 2**32 - 1)),
                      min_size=1, max_size=40))  # fmt: skip
def test_hypothesis_streams_keep_every_ingest_invariant(steps: list[tuple[str, int, int]]) -> None:
    """Short streams hypothesis picks (and shrinks): resends right after a restart, an
    out-of-order pair at the credit's edge, a tree edit as the first batch."""
    rig = IngestRig(seed=FUZZ_SEED, capacity=64)
    for kind, who, seed in steps:
        rig.step(kind, who, np.random.default_rng(seed))
    assert rig.accepted + rig.ingest.rejections.total == rig.offered


# ---- regressions: what the fuzzing found --------------------------------------------


def fresh_ingest() -> Ingest:
    return Ingest(ReplayBuffer(CODEC.obs_dim, CODEC.act_dim, 64, seed=0), CODEC, FINGERPRINT)


@pytest.mark.parametrize("value", [np.nextafter(np.float32(1), np.float32(2)), -1.0000001, 1e30, -3.4028235e38])
def test_an_action_outside_minus_one_one_never_reaches_replay(value: float) -> None:
    """Actions past ±1 (finite) used to be stored: the codec checked finiteness only."""
    ingest = fresh_ingest()
    batch = valid_batch(derive_rng(FUZZ_SEED, "fuzz", "action"), n=4)
    body = decoded(CODEC.encode(batch))
    action = batch.action.copy()
    action[2, 1] = value
    body["action"] = [action.dtype.str, list(action.shape), action.tobytes()]
    assert ingest.accept("a0", packed(body)) is None
    assert ingest.rejections.counts == {("a0", Reason.VALUE.value): 1} and len(ingest.replay) == 0
    action[2, 1] = np.float32(1.0)  # the bound itself is an action
    body["action"][2] = action.tobytes()
    assert ingest.accept("a0", packed(body)) is not None and len(ingest.replay) == 4


def test_a_lone_map_header_is_counted_and_the_learner_goes_on() -> None:
    """b"\\xde" escaped the codec's checks as msgpack's BufferFull (reason ``internal``)."""
    ingest = fresh_ingest()
    assert ingest.accept("a0", b"\xde") is None
    assert ingest.rejections.counts == {("a0", "truncated"): 1}
    assert ingest.accept("a0", CODEC.encode(valid_batch(derive_rng(FUZZ_SEED, "fuzz", "go-on"), n=3))) is not None
    assert len(ingest.replay) == 3
