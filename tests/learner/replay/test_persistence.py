"""The learner's replay persistence (learner/replay/persistence.py) with its real parts: Ingest, ReplayBuffer,
RateLimiter and the replay log on disk. A "crash" is the learner's objects dropped without a
close or a last checkpoint; the "resumed learner" is new objects on the same run directory."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from scenaug.common.config.sections import LimiterConfig, ReplayConfig
from scenaug.common.runs import Identity
from scenaug.common.wire.codec import Codec
from scenaug.common.wire.messages import TransitionBatch
from scenaug.learner.fleet.ingest import Ingest
from scenaug.learner.replay.persistence import ReplayPersistence, Restored
from scenaug.learner.rate_limiter import RateLimiter
from scenaug.learner.replay.uniform import ReplayBuffer

OBS, ACT = 34, 2
CODEC = Codec(OBS, ACT)


def batch(first_seq: int, n: int, actor: str = "a0", inc: str = "i1") -> TransitionBatch:
    """n transitions whose observation[:, 0] is their sequence number; the last one ends an episode."""
    seq = np.arange(first_seq, first_seq + n, dtype=np.float32)
    terminal = np.zeros(n, bool)
    terminal[-1] = True
    return TransitionBatch.build(
        actor_id=actor, incarnation=inc, batch_seq=0, first_seq=first_seq, episode_id=np.zeros(n), step=np.arange(n),
        rho=np.ones(n), policy_version=np.full(n, -1), observation=np.repeat(seq[:, None], OBS, 1),
        action=np.zeros((n, ACT)), reward=np.ones(n), next_observation=np.zeros((n, OBS)), terminal=terminal,
        truncated=np.zeros(n, bool), controller=np.zeros(n, np.int32), config_fingerprint="fp",
    )  # fmt: skip


@dataclass
class Learner:
    """What of a learner the persistence touches, built as the service builds it."""

    persist: ReplayPersistence
    ingest: Ingest
    replay: ReplayBuffer
    limiter: RateLimiter
    restored: Restored | None = None

    @classmethod
    def start(cls, run: Path, state: dict[str, Any] | None = None, **replay: Any) -> Learner:
        cfg = ReplayConfig(**{"capacity": 10, "min_size": 0, "chunk_rows": 4, **replay})
        persist = ReplayPersistence(cfg, run / "replay", OBS, ACT)
        buffer = ReplayBuffer(OBS, ACT, cfg.capacity, seed=0)
        learner = cls(persist, Ingest(buffer, CODEC, on_stored=persist.on_stored), buffer, RateLimiter.from_config(LimiterConfig()))
        persist.open(state)
        if state is not None:
            learner.ingest.load_state_dict(state["ingest"])
            learner.restored = persist.catch_up(state, learner.ingest, buffer, learner.limiter)
        return learner

    def take(self, first_seq: int, n: int) -> None:
        assert self.ingest.accept("a0", CODEC.encode(batch(first_seq, n))) is not None

    def checkpoint(self) -> dict[str, Any]:
        state = {"ingest": self.ingest.state_dict(), "replay_log": self.persist.checkpoint_state()}
        self.persist.saved(state)
        return state

    def replay_seqs(self) -> list[int]:
        """Sequence numbers in the replay, oldest first (ring order from the write pointer)."""
        state = self.replay.state_dict()
        table, ptr = state["table"], state["ptr"]
        order = np.concatenate([table[ptr:], table[:ptr]]) if len(table) == self.replay.capacity else table
        return [int(v) for v in order[:, 0]]


def test_a_resume_rebuilds_the_newest_rows_in_ring_order_and_counts_in_those_after_the_checkpoint(tmp_path: Path) -> None:
    first = Learner.start(tmp_path)
    for k in range(3):
        first.take(4 * k, 4)
    state = first.checkpoint()  # counts 12 transitions
    for k in range(3, 6):
        first.take(4 * k, 4)  # 12 more after it: on disk (page cache), never committed
    del first  # killed

    resumed = Learner.start(tmp_path, state)
    assert resumed.restored == (True, 10, 12, 0)
    assert resumed.replay_seqs() == list(range(14, 24))  # the newest capacity rows, oldest first
    resumed.replay.add(np.full(OBS, 99.0), np.zeros(ACT), 0.0, np.zeros(OBS), False)
    assert resumed.replay_seqs() == [*range(15, 24), 99]  # the next insert overwrote the oldest
    ident = resumed.ingest.identities[("a0", "i1")]
    assert (ident.next_seq, ident.accepted, ident.gaps) == (24, 24, 0)
    assert (resumed.ingest.inserted, resumed.ingest.episodes_done, resumed.limiter.inserted) == (24, 6, 12)
    # The actor resends from its last acknowledgement (the checkpoint's commit, at 12): stored once.
    assert resumed.ingest.accept("a0", CODEC.encode(batch(12, 4))) is None
    resumed.take(20, 8)  # 20..23 stored already; 24..27 new
    assert resumed.replay_seqs()[-4:] == [24, 25, 26, 27] and resumed.ingest.duplicate_rows == 8


def test_acknowledged_is_what_is_on_disk_or_without_persist_what_arrived(tmp_path: Path) -> None:
    learner = Learner.start(tmp_path / "on", fsync_period_s=3600.0)
    learner.take(0, 4)
    tag = Identity("a0", "i1").public.tag
    assert learner.persist.acked([tag, "other"]) == {}  # not fsynced yet
    learner.checkpoint()  # a commit
    assert learner.persist.acked([tag, "other"]) == {tag: 4}
    learner.take(4, 4)
    learner.persist.tick()  # the period has not passed
    assert learner.persist.acked([tag]) == {tag: 4}

    plain = Learner.start(tmp_path / "off", persist=False)
    plain.take(0, 4)
    assert plain.persist.acked([tag]) == {tag: 4} and not (tmp_path / "off" / "replay").exists()


def test_a_log_that_is_not_the_checkpoints_is_replaced_with_one_line(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    old = Learner.start(tmp_path)
    old.take(0, 4)
    old.checkpoint()
    with caplog.at_level(logging.WARNING, logger="scenaug.learner"):
        fresh = Learner.start(tmp_path)  # a fresh learner on the same run id
    assert any("is not this fresh run's: deleted, a new one starts" in r.getMessage() for r in caplog.records)
    assert fresh.persist.log is not None and fresh.persist.log.end == 0
    fresh.take(0, 2)
    foreign = {"ingest": fresh.ingest.state_dict(), "replay_log": {"id": "0000ffff", "rows": 2}}
    resumed = Learner.start(tmp_path, foreign)  # a checkpoint from another log
    assert resumed.restored == (False, 0, 0, 0) and len(resumed.replay) == 0


def _flip_record(run: Path, learner: Learner, record: int) -> None:
    """One byte of ``record``'s row flipped in the open chunk of the log (chunk_rows=4: chunk record // 4)."""
    from scenaug.learner.replay.chunks import chunk_name

    log = learner.persist.log
    assert log is not None
    chunk, k = divmod(record, log.chunk_rows)
    path = next(p for p in (run / "replay").glob(f"{chunk_name(chunk, sealed=True)}*"))
    data = bytearray(path.read_bytes())
    data[len(log._header) + k * log.dtype.itemsize + 2] ^= 0x01
    path.write_bytes(bytes(data))


def test_a_damaged_record_is_counted_lost_once_so_inserted_replay_and_gaps_agree(tmp_path: Path) -> None:
    first = Learner.start(tmp_path, capacity=100)
    for k in range(3):
        first.take(4 * k, 4)
    state = first.checkpoint()  # counts 12
    first.take(12, 4)  # 4 after it, committed below
    first.persist.checkpoint_state()
    _flip_record(tmp_path, first, 5)  # before the checkpoint's position: the checkpoint counted it
    _flip_record(tmp_path, first, 14)  # after it
    del first

    resumed = Learner.start(tmp_path, state, capacity=100)
    assert resumed.restored == (True, 14, 3, 2)  # 3 good rows after the checkpoint
    ident = resumed.ingest.identities[("a0", "i1")]
    assert (ident.next_seq, ident.accepted, ident.gaps) == (16, 14, 2)
    assert resumed.ingest.inserted == len(resumed.replay) == 14  # it was 16 against 14 rows
    assert 5 not in resumed.replay_seqs() and 14 not in resumed.replay_seqs()
    again = resumed.checkpoint()
    assert again["replay_log"]["lost"] == [5, 14]
    del resumed

    twice = Learner.start(tmp_path, again, capacity=100)  # a second resume takes nothing off again
    ident = twice.ingest.identities[("a0", "i1")]
    assert twice.restored == (True, 14, 0, 0) and (ident.next_seq, ident.accepted, ident.gaps) == (16, 14, 2)
    assert twice.ingest.inserted == len(twice.replay) == 14
