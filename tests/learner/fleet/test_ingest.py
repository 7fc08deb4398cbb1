"""Ingest: validation first, exactly-once by (actor, incarnation, seq), then replay."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from scenaug.common.runs import Identity
from scenaug.common.wire.codec import Codec
from scenaug.common.wire.messages import TransitionBatch
from scenaug.learner.fleet.ingest import Ingest
from scenaug.learner.replay.uniform import ReplayBuffer

OBS, ACT = 34, 2


def batch(actor: str = "a0", inc: str = "i1", first_seq: int = 0, n: int = 4, episode: int = 0,
          end: bool = False, version: int = 3) -> TransitionBatch:
    rng = np.random.default_rng(first_seq)
    terminal = np.zeros(n, bool)
    terminal[-1] = end
    return TransitionBatch.build(
        actor_id=actor, incarnation=inc, batch_seq=first_seq // max(n, 1), first_seq=first_seq,
        episode_id=np.full(n, episode), step=np.arange(n), rho=np.ones(n),
        policy_version=np.full(n, version), observation=rng.random((n, OBS)), action=rng.uniform(-1, 1, (n, ACT)),
        reward=rng.random(n), next_observation=rng.random((n, OBS)), terminal=terminal, truncated=np.zeros(n, bool), controller=np.zeros(n, np.int32), config_fingerprint="fp",
    )


@pytest.fixture
def ingest() -> Ingest:
    return Ingest(ReplayBuffer(OBS, ACT, 1000, seed=0), Codec(OBS, ACT))


def test_accepts_in_order_and_counts_episodes(ingest: Ingest) -> None:
    codec = ingest.codec
    assert ingest.accept("a0", codec.encode(batch(first_seq=0))) is not None
    assert ingest.accept("a0", codec.encode(batch(first_seq=4, end=True))) is not None
    assert len(ingest.replay) == 8 and ingest.inserted == 8 and ingest.episodes_done == 1
    assert ingest.accepted_by_identity() == {"a0:i1": 8}


def test_duplicate_rejected_whole_straddler_trimmed_and_gap_counted(ingest: Ingest) -> None:
    codec = ingest.codec
    stored: list[tuple[int, list[float]]] = []
    ingest.on_stored = lambda _ident, b: stored.append((b.first_seq, b.observation[:, 0].tolist()))
    ingest.accept("a0", codec.encode(batch(first_seq=0)))
    assert ingest.accept("a0", codec.encode(batch(first_seq=0))) is None
    assert (ingest.duplicates, ingest.duplicate_rows) == (1, 4)
    # A resend that straddles what is stored (rows 2..5, 2 and 3 stored): only 4 and 5 are new.
    resent = batch(first_seq=2)
    kept = ingest.accept("a0", codec.encode(resent))
    assert kept is not None and (kept.first_seq, kept.count) == (4, 2)
    assert kept.observation.tolist() == resent.observation[2:].tolist()
    assert len(ingest.replay) == 6 and ingest.inserted == 6 and ingest.duplicate_rows == 6
    assert ingest.accept("a0", codec.encode(batch(first_seq=10))) is not None
    assert ingest.identities[("a0", "i1")].gaps == 4
    # A new incarnation of the same actor starts its own sequence.
    assert ingest.accept("a0", codec.encode(batch(inc="i2", first_seq=0))) is not None
    assert ingest.rejections.by_reason() == {"duplicate": 1} and ingest.duplicates == 1
    assert [first for first, _ in stored] == [0, 4, 10, 0]  # each row handed to the replay log once
    assert stored[1][1] == resent.observation[2:, 0].tolist()


def test_rows_read_back_from_the_replay_log_count_as_accepted(ingest: Ingest) -> None:
    """A resumed learner counts in what its replay log holds after the checkpoint: the next
    resend of those rows is a duplicate, and the gaps are those of the rows' numbers."""
    ingest.accept("a0", ingest.codec.encode(batch(first_seq=0)))
    ingest.count_stored(Identity("a0", "i1"), np.array([4, 5, 6, 7, 10, 11]), episodes_ended=1)
    state = ingest.identities[("a0", "i1")]
    assert (state.next_seq, state.accepted, state.gaps) == (12, 10, 2)
    assert (ingest.inserted, ingest.episodes_done) == (10, 1)
    assert ingest.accept("a0", ingest.codec.encode(batch(first_seq=10, n=2))) is None  # stored before the crash
    assert len(ingest.replay) == 4  # counted, not stored again


@pytest.mark.parametrize(
    "payload, reason",
    [
        (b"\x00\x01garbage", "garbage"),
        (b"", "garbage"),
    ],
)
def test_garbage_never_reaches_replay(ingest: Ingest, payload: bytes, reason: str) -> None:
    assert ingest.accept("a0", payload) is None
    assert len(ingest.replay) == 0
    assert sum(ingest.rejections.counts.values()) == 1
    (sender, got), = ingest.rejections.counts
    assert sender == "a0" and got in (reason, "truncated")


def test_nan_and_wrong_sender_rejected(ingest: Ingest) -> None:
    codec = ingest.codec
    good = codec.encode(batch())
    bad = bytearray(good)
    nan = np.float32(np.nan).tobytes()
    raw = batch().observation.tobytes()[:4]
    i = bytes(bad).find(raw)
    assert i > 0
    bad[i : i + 4] = nan
    assert ingest.accept("a0", bytes(bad)) is None
    assert ingest.accept("someone-else", good) is None
    assert len(ingest.replay) == 0
    assert ingest.rejections.by_reason() == {"nonfinite": 1, "sender": 1}


def test_policy_lag_and_state_round_trip(ingest: Ingest) -> None:
    codec = ingest.codec
    ingest.accept("a0", codec.encode(batch(version=3)), newest_version=5)
    assert ingest.policy_lag == [2]
    other = Ingest(ReplayBuffer(OBS, ACT, 1000, seed=0), codec)
    other.load_state_dict(ingest.state_dict())
    assert other.identities == ingest.identities and other.inserted == 4
    assert other.accept("a0", codec.encode(batch(first_seq=0))) is None  # still a duplicate after restore


def test_a_batch_beyond_its_credit_cannot_poison_the_sequence() -> None:
    """Issue 8 item 4: first_seq = 2**62 used to be accepted, and every honest batch of
    that identity was then rejected as "already received"."""
    from scenaug.common.runs import Identity
    from scenaug.learner.fleet.credit import CreditLedger

    ledger = CreditLedger(initial_window=64, chunk=64)
    ingest = Ingest(ReplayBuffer(OBS, ACT, 1000, seed=0), Codec(OBS, ACT), "fp", ledger.bound)
    codec = ingest.codec
    ledger.join(Identity("a0", "i1").public)
    assert ingest.accept("a0", codec.encode(batch(first_seq=0))) is not None
    for hostile in (2**62, 2**40, 61):  # 61 + 4 > 64: just past the implicit window
        assert ingest.accept("a0", codec.encode(batch(first_seq=hostile))) is None
    assert ingest.rejections.by_reason() == {"sequence": 3}
    for first_seq in range(4, 64, 4):  # the honest actor goes on as if nothing happened
        assert ingest.accept("a0", codec.encode(batch(first_seq=first_seq))) is not None
    assert ingest.identities[Identity("a0", "i1")].gaps == 0 and ingest.inserted == 64


def test_a_batch_from_another_config_is_refused_with_the_reason() -> None:
    """Issue 8 item 5: a learner used to accept transitions of any config, silently."""
    ingest = Ingest(ReplayBuffer(OBS, ACT, 1000, seed=0), Codec(OBS, ACT), config_fingerprint="ours")
    payload = ingest.codec.encode(batch())  # fingerprint "fp"
    assert ingest.accept("a0", payload) is None
    assert ingest.rejections.counts == {("a0", "config"): 1}
    assert len(ingest.replay) == 0 and not ingest.identities


def test_augmented_data_for_a_plain_learner_is_noted_once(caplog: pytest.LogCaptureFixture) -> None:
    ingest = Ingest(ReplayBuffer(OBS, ACT, 1000, seed=0), Codec(OBS, ACT), augmenting=False)
    for first_seq in (0, 4):
        b = batch(first_seq=first_seq)
        raw = TransitionBatch.build(**{**b.__dict__, "rho": np.full(b.count, 2.5)})
        assert ingest.accept("a0", ingest.codec.encode(raw)) is not None
    notes = [r for r in caplog.records if "augment.enabled=false" in r.getMessage()]
    assert len(notes) == 1 and "rho up to 2.50" in notes[0].getMessage()


def hostile(kind: str) -> bytes:
    """The three payloads of issue 8 that used to end (or stall) the learner."""
    body = msgpack.unpackb(Codec(OBS, ACT).encode(batch()), raw=False)
    if kind == "zero_itemsize":
        body["episode_id"] = ["|V0", [4], b""]
    elif kind == "huge_shape":
        body["episode_id"] = ["<i8", [0, 2**31 - 1, 2**31 - 1, 2**31 - 1], b""]
    else:  # 16.7 M empty lists (0x90 each) in one field
        body["episode_id"] = None
        n = 16_700_000
        head, tail = msgpack.packb(body, use_bin_type=True).split(b"\xaaepisode_id\xc0")
        return head + b"\xaaepisode_id\xdd" + n.to_bytes(4, "big") + b"\x90" * n + tail
    return msgpack.packb(body, use_bin_type=True)


@pytest.mark.parametrize(
    "kind, reason", [("zero_itemsize", "dtype"), ("huge_shape", "shape"), ("empty_list_bomb", "structure")]
)
def test_hostile_payloads_are_counted_rejections(ingest: Ingest, kind: str, reason: str) -> None:
    assert ingest.accept("a0", hostile(kind)) is None
    assert ingest.rejections.counts == {("a0", reason): 1}
    assert len(ingest.replay) == 0 and ingest.inserted == 0 and not ingest.identities
    # The learner goes on: the next valid batch is stored whole.
    assert ingest.accept("a0", ingest.codec.encode(batch())) is not None
    assert len(ingest.replay) == 4 and ingest.inserted == 4


def test_an_unvalidated_sender_batch_is_validated_here() -> None:
    """Senders build batches with ``TransitionBatch.trusted`` (no checks) and replay does
    not check values: this boundary is the one place a NaN is stopped."""
    ingest = Ingest(ReplayBuffer(OBS, ACT, 1000, seed=0), Codec(OBS, ACT))
    good = batch()
    cols = good.columns()
    for name in ("reward", "action", "next_observation", "rho"):
        arr = getattr(cols, name).copy()
        arr.flat[0] = np.nan
        poisoned = type(cols)(**{**cols.column_dict(), name: arr})
        header = {k: getattr(good, k) for k in ("actor_id", "incarnation", "batch_seq", "first_seq",
                                              "config_fingerprint")}  # fmt: skip
        payload = ingest.codec.encode(TransitionBatch.trusted(poisoned, **header))
        assert ingest.accept("a0", payload) is None
    assert len(ingest.replay) == 0 and ingest.rejections.by_reason() == {"nonfinite": 4}
    assert ingest.accept("a0", ingest.codec.encode(TransitionBatch.trusted(cols, **header))) is not None
    assert len(ingest.replay) == 4
