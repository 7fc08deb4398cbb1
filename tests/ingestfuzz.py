"""The learner's real ingest path fed hostile transition streams, its invariants checked after every payload.

:class:`IngestRig` wires what :class:`~scenaug.learner.service.LearnerService`
wires, minus zenoh: a :class:`~scenaug.common.wire.codec.Codec`, the
:class:`~scenaug.learner.fleet.ingest.Ingest` with this learner's config fingerprint
and the bound of a real :class:`~scenaug.learner.fleet.credit.CreditLedger`, and a
real :class:`~scenaug.learner.replay.uniform.ReplayBuffer`. A few actor incarnations send
honest batches, and :meth:`IngestRig.step` mixes in hostile ones: resends,
overlaps, out-of-order pairs, gaps, jumps past the credit, another config's
fingerprint, another actor's id, another message type, and every structured
(:mod:`wiretree`) and byte-level (:mod:`wirefuzz`) edit. After each payload
:meth:`IngestRig.offer` checks:

* ``Ingest.accept`` returned or raised nothing (a crash fails the test);
* a rejection is counted once, for its sender, under one reason that is never
  ``internal`` and is one the edit must cause; an honest batch is accepted;
* accepted + rejected = offered, and ``inserted`` = the rows of accepted batches;
* replay holds min(stored, capacity) rows, all finite, done in {0, 1}, actions in
  [-1, 1], and its newest rows are the accepted batch, value for value::

    rig = IngestRig(seed=0)
    rig.run(10_000)                   # seeded steps of every kind
    rig.step("overlap", 1, rng)       # or one chosen step
    rig.ingest.rejections.by_reason() # {"duplicate": ..., "shape": ...}
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field

import numpy as np
from wirefuzz import (
    ACT_DIM, CODEC, FINGERPRINT, MESSAGE_TYPES, OBS_DIM, corpus, decoded, derive_rng, ident, mutate_bytes, packed,
    pick, valid_batch, valid_message,
)  # fmt: skip
from wireedits import TREE_EDITS, mutate_tree
from wiretree import Reasons

from scenaug.common.runs import Identity
from scenaug.common.wire.messages import MAX_SEQ, TransitionBatch
from scenaug.learner.fleet.credit import CreditLedger
from scenaug.learner.fleet.ingest import Ingest
from scenaug.learner.rate_limiter import RateLimiter
from scenaug.learner.replay.uniform import ReplayBuffer

ACCEPT: Reasons = frozenset()
"""The payload must be stored (an empty set of acceptable rejection reasons)."""
ACTORS = ("a0", "a1", "lab:2")
WINDOW = 4096
"""Credit granted per chunk: honest streams stay inside it between grants."""
GRANT_EVERY = 8
RESENDABLE = 64
STEP_KINDS = ("fresh", "gap", "resend", "overlap", "out_of_order", "beyond_credit", "other_config", "impostor",
              "other_type", "restart", "noise", "tree", "bytes")  # fmt: skip
_WEIGHTS = np.array([16, 3, 4, 4, 4, 3, 3, 3, 2, 1, 2, 35, 20], float)


@dataclass
class Stream:
    """One actor incarnation as the learner must see it."""

    actor_id: str
    incarnation: str
    next_seq: int = 0
    stored: int = 0
    """Rows of its accepted batches."""
    payloads: list[bytes] = field(default_factory=list)
    """The last RESENDABLE accepted payloads, to resend."""

    @property
    def identity(self) -> Identity:
        return Identity(self.actor_id, self.incarnation)


class IngestRig:
    def __init__(self, seed: int, capacity: int = 256) -> None:
        self.rng = derive_rng(seed, "fuzz", "ingest")
        self.replay = ReplayBuffer(OBS_DIM, ACT_DIM, capacity, seed)
        self.ledger = CreditLedger(initial_window=WINDOW, chunk=WINDOW)
        self.limiter = RateLimiter()
        self.ingest = Ingest(self.replay, CODEC, FINGERPRINT, self.ledger.bound)
        self.streams: dict[Identity, Stream] = {}
        self.current = {actor: self._restart(actor) for actor in ACTORS}
        self.others = corpus(seed)
        self.offered = self.accepted = self.stored = 0
        self.steps: Counter[str] = Counter()
        self.edits: Counter[str] = Counter()
        """Tree edits applied, by name."""

    def _restart(self, actor: str) -> Stream:
        stream = Stream(actor, ident(self.rng, 16))
        self.streams[stream.identity] = stream
        self.ledger.join(stream.identity.public)
        return stream

    # ---- the checks --------------------------------------------------------------------
    def offer(self, sender: str, payload: bytes, expect: Reasons, what: str) -> TransitionBatch | None:
        """Hand one payload to the real ingest and check every invariant (see the module docstring)."""
        before = Counter(self.ingest.rejections.counts)
        batch = self.ingest.accept(sender, payload)
        self.offered += 1
        delta = Counter(self.ingest.rejections.counts)
        delta.subtract(before)
        counted = +delta
        if batch is None:
            assert sum(counted.values()) == 1, f"{what}: one rejection, counted once: {dict(counted)}"
            ((who, reason),) = counted
            assert who == sender and reason != "internal", f"{what}: {who} {reason}"
            assert expect is None or reason in expect, f"{what}: rejected as {reason!r}, expected {expect or 'accept'}"
        else:
            assert not counted and (expect is None or not expect), f"{what}: accepted, expected a rejection {expect}"
            self._stored(batch)
        self._check_replay(batch, what)
        assert self.accepted + self.ingest.rejections.total == self.offered, what
        if self.offered % GRANT_EVERY == 0:
            self.ledger.grant(self.limiter)
        return batch

    def _stored(self, batch: TransitionBatch) -> None:
        self.accepted += 1
        self.stored += batch.count
        self.limiter.record_inserts(batch.count)
        stream = self.streams.setdefault(Identity(batch.actor_id, batch.incarnation),
                                         Stream(batch.actor_id, batch.incarnation))  # fmt: skip
        stream.next_seq = batch.first_seq + batch.count
        stream.stored += batch.count
        stream.payloads.append(CODEC.encode(batch))
        del stream.payloads[:-RESENDABLE]
        self.ledger.on_received(stream.identity.public, batch.first_seq, batch.count)

    def _check_replay(self, batch: TransitionBatch | None, what: str) -> None:
        state = self.replay.state_dict()
        table, ptr, capacity = state["table"], int(state["ptr"]), self.replay.capacity
        o, a = OBS_DIM, ACT_DIM
        assert self.ingest.inserted == self.stored, what
        assert table.shape[0] == len(self.replay) == min(self.stored, capacity), what
        assert np.isfinite(table).all(), f"{what}: a non-finite value in replay"
        assert np.isin(table[:, -1], (0.0, 1.0)).all(), f"{what}: done outside {{0, 1}}"
        assert (np.abs(table[:, o : o + a]) <= 1.0).all(), f"{what}: an action outside [-1, 1]"
        if batch is not None:
            n = min(batch.count, capacity)
            rows = (ptr - n + np.arange(n)) % capacity
            want = np.hstack([batch.observation, batch.action, batch.reward[:, None], batch.next_observation,
                              batch.terminal[:, None]]).astype(np.float32)[-n:]  # fmt: skip
            assert np.array_equal(table[rows], want), f"{what}: replay's newest rows are not the batch"

    # ---- the steps ---------------------------------------------------------------------
    def run(self, count: int) -> None:
        """``count`` payloads (a two-payload step may end one over), seeded by the rig's seed."""
        p = _WEIGHTS / _WEIGHTS.sum()
        while self.offered < count:
            kind = str(self.rng.choice(STEP_KINDS, p=p))
            self.step(kind, int(self.rng.integers(len(ACTORS))), self.rng)

    def step(self, kind: str, who: int, rng: np.random.Generator) -> None:
        """One step of ``kind`` (or ``tree:<edit>``) for actor ``ACTORS[who]``."""
        actor = ACTORS[who % len(ACTORS)]
        stream = self.current[actor]
        self.steps[kind] += 1
        if kind == "restart":
            self.current[actor] = stream = self._restart(actor)
            kind = "fresh"
        if kind.startswith("tree") or kind in ("fresh", "bytes", "other_config", "impostor"):
            self._edited(kind, stream, rng)
        elif kind == "noise":
            payload = rng.bytes(int(rng.integers(0, 64)))
            self.offer(actor, payload, frozenset({"truncated"}) if not payload else None, "noise")
        elif kind == "other_type":
            cls = pick(rng, MESSAGE_TYPES[1:])
            self.offer(actor, CODEC.encode(valid_message(rng, cls)), frozenset({"type"}), f"other_type {cls.__name__}")
        else:
            self._sequenced(kind, stream, rng)

    def _expect(self, stream: Stream, first_seq: int, n: int) -> Reasons:
        """What ingest must do with a valid batch of ``stream`` that is no duplicate: the credit decides."""
        return ACCEPT if first_seq + n <= self.ledger.bound(stream.identity.public) else frozenset({"sequence"})

    def _batch(
        self, stream: Stream, first_seq: int, rng: np.random.Generator, n: int | None = None
    ) -> tuple[TransitionBatch, Reasons]:
        """A valid batch of ``stream`` at ``first_seq``, and what ingest must do with it."""
        batch = valid_batch(rng, actor_id=stream.actor_id, incarnation=stream.incarnation, first_seq=first_seq, n=n)
        return batch, self._expect(stream, first_seq, batch.count)

    def _edited(self, kind: str, stream: Stream, rng: np.random.Generator) -> None:
        batch, expect = self._batch(stream, stream.next_seq, rng)
        payload = CODEC.encode(batch)
        if kind == "bytes":
            payload, expect = mutate_bytes(rng, payload, self.others), None
        elif kind == "other_config":
            payload = CODEC.encode(valid_batch(rng, actor_id=stream.actor_id, incarnation=stream.incarnation,
                                               first_seq=stream.next_seq, fingerprint=pick(rng, ["0" * 16, ident(rng)])))
            expect = frozenset({"config"})
        elif kind == "impostor":
            payload = CODEC.encode(valid_batch(rng, actor_id=pick(rng, [a for a in ACTORS if a != stream.actor_id]),
                                               incarnation=stream.incarnation, first_seq=stream.next_seq))
            expect = frozenset({"sender"})
        elif kind.startswith("tree"):
            body = decoded(payload)
            name, expect = mutate_tree(rng, body, TransitionBatch, kind.partition(":")[2] or None)
            payload, kind = packed(body), f"tree:{name}"  # expect None: still valid, so ingest's checks decide
            self.edits[name] += 1
        self.offer(stream.actor_id, payload, expect, kind)

    def _sequenced(self, kind: str, stream: Stream, rng: np.random.Generator) -> None:
        """Valid batches whose sequence numbers are the test: duplicates, gaps, order, credit."""
        nxt = stream.next_seq
        if kind == "resend" and stream.payloads:
            self.offer(stream.actor_id, pick(rng, stream.payloads), frozenset({"duplicate"}), kind)
        elif kind == "overlap" and nxt > 0:
            # A resend from before what is stored: a duplicate, unless it reaches past it (an
            # actor resending what it had no acknowledgement for), whose new rows are stored.
            batch, expect = self._batch(stream, nxt - 1 - int(rng.integers(min(nxt, 40))), rng)
            if batch.first_seq + batch.count <= nxt:
                expect = frozenset({"duplicate"})
            self.offer(stream.actor_id, CODEC.encode(batch), expect, kind)
        elif kind == "gap":
            batch, expect = self._batch(stream, nxt + 1 + int(rng.integers(100)), rng)
            self.offer(stream.actor_id, CODEC.encode(batch), expect, kind)
        elif kind == "out_of_order":
            first, _ = self._batch(stream, nxt, rng)
            second, expect = self._batch(stream, nxt + first.count, rng)
            later = self.offer(stream.actor_id, CODEC.encode(second), expect, "out_of_order: the later batch first")
            late = frozenset({"duplicate"}) if later is not None else self._expect(stream, nxt, first.count)
            self.offer(stream.actor_id, CODEC.encode(first), late, "out_of_order: the earlier batch after it")
        elif kind == "beyond_credit":
            n = 1 + int(rng.integers(32))
            past = pick(rng, [0, 1, int(rng.integers(1 << 40)), MAX_SEQ])
            first_seq = min(MAX_SEQ, max(nxt, self.ledger.bound(stream.identity.public) - n + 1 + past))
            batch, _ = self._batch(stream, first_seq, rng, n=n)
            self.offer(stream.actor_id, CODEC.encode(batch), frozenset({"sequence"}), kind)
        else:  # nothing to resend or overlap yet
            self._edited("fresh", stream, rng)


__all__ = ["ACCEPT", "STEP_KINDS", "TREE_EDITS", "IngestRig"]
