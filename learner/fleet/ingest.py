"""Learner-side ingest: validation, exactly-once accounting, then replay.

Every payload on ``transitions/<actor>`` goes through :meth:`Ingest.accept`:

1. decode and validate the whole message (any failure: counted per sender
   and reason, logged once, nothing reaches replay);
2. check that it comes from the actor its key names (reason ``sender``), and
   from a process on this learner's config, the fingerprint of the sections
   that shape the data (reason ``config``); from an incarnation that joined and
   is live (reason ``identity``), and that its ``mac`` verifies with the key that
   incarnation received at its join (reason ``forged``: see
   :mod:`scenaug.learner.fleet.admission`);
3. exactly-once: transition k of a batch is identified by (actor id,
   incarnation, first_seq + k). A batch that reaches beyond the credit granted
   to its identity is rejected (reason ``sequence``): nobody can jump an
   identity's sequence numbers ahead. Per identity the learner keeps the next
   sequence number it expects: a batch that ends at or below it is a duplicate
   and is rejected whole (reason ``duplicate``); one that straddles it (an actor
   resending what it was not acknowledged, see :mod:`scenaug.learner.replay.persistence`)
   keeps only its rows from there on; one that starts above it is accepted and
   the gap is counted (data lost in flight);
4. insert into replay, hand the stored rows to ``on_stored`` (the replay log)
   and count episodes ended (for the fleet-wide warm-up).

Every payload offered is either returned (its new rows stored) or counted once in
``rejections`` under one :class:`~scenaug.common.wire.messages.Reason`, so
accepted + rejected = offered; the learner's stats show them as
``learner/rejected/<reason>``. The transport never calls the replay buffer
directly, so the same code is used by the service and by the tests without
zenoh (tests/learner/fleet/test_ingest_fuzz.py drives it with hostile streams).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from scenaug.common.errors import SchemaError
from scenaug.common.wire.codec import Codec, RejectionCounter
from scenaug.common.wire.columns import COLUMNS, IntArray
from scenaug.common.wire.messages import MessageError, Reason, TransitionBatch
from scenaug.common.runs import Identity, PublicIdentity, config_mismatch
from scenaug.learner.algorithm import Replay

KeyLookup = Callable[[PublicIdentity], bytes | None]
"""The batch key of an admitted, live incarnation, else None: admission's ``key_for``."""
CreditBound = Callable[[PublicIdentity], int]
"""The furthest position (first_seq + n) an identity may reach: the credit ledger's bound."""
PositionHook = Callable[[PublicIdentity, int, int], None]
"""Told (identity, first_seq, n) of every batch within credit, duplicates too: the credit ledger's ``on_received``."""
StoredHook = Callable[[Identity, TransitionBatch], None]
"""Told each batch once its rows (those not stored before) are in replay: the replay log's."""

log = logging.getLogger(__name__)


@dataclass
class IdentityState:
    """Exactly-once bookkeeping of one actor incarnation."""

    next_seq: int = 0
    accepted: int = 0
    gaps: int = 0


@dataclass
class Ingest:
    replay: Replay
    codec: Codec
    config_fingerprint: str | None = None
    """The learner's; None accepts any (tests of the accounting alone)."""
    credit_bound: CreditBound | None = None
    """None: no credit check (tests of the accounting alone)."""
    batch_key: KeyLookup | None = None
    """None: no admission nor mac check (tests of the accounting alone)."""
    augmenting: bool = True
    """The learner's augment.enabled: augmented data is then expected, else noted once per actor."""
    on_position: PositionHook | None = None
    on_stored: StoredHook | None = None
    rejections: RejectionCounter = field(default_factory=RejectionCounter)
    identities: dict[Identity, IdentityState] = field(default_factory=dict)
    forgotten: IdentityState = field(default_factory=IdentityState)
    """The accepted rows and gaps of the identities :meth:`forget` dropped (in no identity's state)."""
    episodes_done: int = 0
    inserted: int = 0
    duplicates: int = 0
    """Batches rejected because their sequence numbers were already received."""
    duplicate_rows: int = 0
    """Transitions received again and not stored (whole duplicates and the stored head of a straddling batch)."""
    policy_lag: list[int] = field(default_factory=list)
    """Per-batch (newest published version - version that acted); drained by stats."""
    _noted_augmenting: set[str] = field(default_factory=set)

    def accept(self, sender: str, payload: bytes, newest_version: int = -1) -> TransitionBatch | None:
        """Validate and store one payload; returns the batch, or None if rejected."""
        try:
            batch = self.codec.decode(payload, TransitionBatch)
            self._check_sender(sender, batch)
            ident = Identity(batch.actor_id, batch.incarnation)
            self._check_admitted(ident, batch)
            self._check_credit(ident, batch)
            if self.on_position is not None:  # credit counts every position that arrived
                self.on_position(ident.public, batch.first_seq, batch.count)
            state = self.identities.get(ident, IdentityState())
            batch = self._new_rows(ident, state, batch)
        except SchemaError as err:
            self.rejections.record(sender, err)
            return None
        self.identities[ident] = state
        self._note_augmentation(sender, batch)
        if batch.first_seq > state.next_seq:
            state.gaps += batch.first_seq - state.next_seq
        self.replay.add_batch(
            batch.observation, batch.action, batch.reward, batch.next_observation, batch.terminal
        )
        if self.on_stored is not None:
            self.on_stored(ident, batch)
        n = batch.count
        state.next_seq = batch.first_seq + n
        state.accepted += n
        self.inserted += n
        ended = batch.terminal | batch.truncated
        self.episodes_done += int(ended.sum())
        if newest_version >= 0:
            acted = batch.policy_version[batch.policy_version >= 0]
            if acted.size:
                self.policy_lag.append(int(newest_version - int(np.min(acted))))
        return batch

    def _check_sender(self, sender: str, batch: TransitionBatch) -> None:
        if batch.actor_id != sender:
            raise MessageError(Reason.SENDER, f"actor_id: {batch.actor_id!r} published on the key of {sender!r}")
        if self.config_fingerprint is not None and batch.config_fingerprint != self.config_fingerprint:
            raise MessageError(Reason.CONFIG, config_mismatch(sender, batch.config_fingerprint, self.config_fingerprint))

    def _check_admitted(self, ident: Identity, batch: TransitionBatch) -> None:
        if self.batch_key is None:
            return
        public = ident.public
        key = self.batch_key(public)
        if key is None:
            raise MessageError(
                Reason.IDENTITY,
                f"incarnation: tag {public.tag} of {ident.actor_id} has not joined this learner, or its token is gone",
            )
        if not batch.verifies(key):
            raise MessageError(
                Reason.FORGED,
                f"mac: batch {batch.first_seq} + {batch.count} of {ident.actor_id} (tag {public.tag}) does not "
                "verify with the key its incarnation received at its join",
            )

    def forget(self, who: PublicIdentity) -> None:
        """``who`` can never send again (admission forgot it): drop its state, keep its counts."""
        for ident in [i for i in self.identities if i.public == who]:
            state = self.identities.pop(ident)
            self.forgotten.accepted += state.accepted
            self.forgotten.gaps += state.gaps

    def _check_credit(self, ident: Identity, batch: TransitionBatch) -> None:
        end = batch.first_seq + batch.count
        if self.credit_bound is not None and end > (bound := self.credit_bound(ident.public)):
            raise MessageError(
                Reason.SEQUENCE,
                f"first_seq: {batch.first_seq} + {batch.count} from {ident.actor_id} reaches {end}, "
                f"beyond the {bound} its credit allows",
            )

    def _new_rows(self, ident: Identity, state: IdentityState, batch: TransitionBatch) -> TransitionBatch:
        """``batch`` less the rows already stored; MessageError when none is new."""
        stored = state.next_seq - batch.first_seq
        if stored <= 0:
            return batch
        self.duplicate_rows += min(stored, batch.count)
        if stored >= batch.count:
            self.duplicates += 1
            raise MessageError(
                Reason.DUPLICATE,
                f"first_seq: {batch.first_seq} + {batch.count} already received from {ident} (expected {state.next_seq})",
            )
        rest = {name: getattr(batch, name)[stored:] for name in COLUMNS}
        return replace(batch, first_seq=state.next_seq, **rest)

    def count_stored(self, ident: Identity, seqs: IntArray, episodes_ended: int) -> None:
        """Rows of ``ident`` this learner stored before a crash (sequence numbers ``seqs``,
        ascending), read back from its replay log: counted as if accepted now, not stored again."""
        if not len(seqs):
            return
        state = self.identities.setdefault(ident, IdentityState())
        previous_end = np.concatenate([[state.next_seq], seqs[:-1] + 1])
        state.gaps += int(np.maximum(seqs - previous_end, 0).sum())
        state.next_seq = max(state.next_seq, int(seqs[-1]) + 1)
        state.accepted += len(seqs)
        self.inserted += len(seqs)
        self.episodes_done += episodes_ended

    def count_lost(self, ident: Identity, n: int) -> None:
        """``n`` rows of ``ident`` counted as accepted (by a checkpoint or :meth:`count_stored`)
        turned out damaged on the replay log's disk and are not in the replay: no longer
        accepted, a gap of that identity instead (lost after arrival, where a gap is lost before)."""
        state = self.identities.setdefault(ident, IdentityState())
        state.accepted -= n
        state.gaps += n
        self.inserted -= n

    def _note_augmentation(self, sender: str, batch: TransitionBatch) -> None:
        """augment.* may differ per actor (a mixed fleet), so it is not in the fingerprint;
        say once when an actor augments although this learner's config does not."""
        if self.augmenting or sender in self._noted_augmenting:
            return
        rho_max = float(batch.rho.max())
        if rho_max > 1.0:
            self._noted_augmenting.add(sender)
            log.warning(
                "actor %s sends augmented transitions (rho up to %.2f) while this learner's config has "
                "augment.enabled=false: fine for a mixed fleet, else start every process with the same --config",
                sender, rho_max,
            )

    def accepted_by_identity(self) -> dict[str, int]:
        return {str(ident): s.accepted for ident, s in self.identities.items()}

    def state_dict(self) -> dict[str, object]:
        """Plain Python state for checkpoints (no numpy, no pickle)."""
        return {
            "episodes_done": self.episodes_done,
            "inserted": self.inserted,
            "identities": [
                [a, i, s.next_seq, s.accepted, s.gaps] for (a, i), s in self.identities.items()
            ],
            "forgotten": [self.forgotten.accepted, self.forgotten.gaps],
        }

    def load_state_dict(self, state: dict[str, object]) -> None:
        self.episodes_done = int(str(state["episodes_done"]))
        self.inserted = int(str(state["inserted"]))
        rows = state["identities"]
        assert isinstance(rows, list)
        self.identities = {
            Identity(str(actor), str(inc)): IdentityState(int(next_seq), int(accepted), int(gaps))
            for actor, inc, next_seq, accepted, gaps in rows
        }
        forgotten = state.get("forgotten", [0, 0])  # absent in checkpoints from before admission
        assert isinstance(forgotten, list)
        self.forgotten = IdentityState(0, int(forgotten[0]), int(forgotten[1]))
