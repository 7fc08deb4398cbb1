"""Learner-side ingest: validation, exactly-once accounting, then replay.

Every payload on ``transitions/<actor>`` goes through :meth:`Ingest.accept`:

1. decode and validate the whole message (any failure: counted per sender
   and reason, logged once, nothing reaches replay);
2. check that it comes from the actor its key names;
3. exactly-once: transition k of a batch is identified by (actor id,
   incarnation, first_seq + k). Per identity the learner keeps the next
   sequence number it expects; a batch that starts below it is a duplicate
   and is rejected whole, one that starts above it is accepted and the gap is
   counted (data an actor sent to a learner that died before checkpointing);
4. insert into replay and count episodes ended (for the fleet-wide warm-up).

The transport never calls the replay buffer directly, so the same code is used
by the service and by the tests without zenoh.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import numpy as np

from scenaug.common.errors import SchemaError
from scenaug.common.messages import Codec, MessageError, Reason, RejectionCounter, TransitionBatch
from scenaug.learner.replay import ReplayBuffer

log = logging.getLogger(__name__)


@dataclass
class IdentityState:
    """Exactly-once bookkeeping of one actor incarnation."""

    next_seq: int = 0
    accepted: int = 0
    gaps: int = 0


@dataclass
class Ingest:
    replay: ReplayBuffer
    codec: Codec
    rejections: RejectionCounter = field(default_factory=RejectionCounter)
    identities: dict[tuple[str, str], IdentityState] = field(default_factory=dict)
    episodes_done: int = 0
    inserted: int = 0
    duplicates: int = 0
    """Batches rejected because their sequence numbers were already received."""
    policy_lag: list[int] = field(default_factory=list)
    """Per-batch (newest published version - version that acted); drained by stats."""

    def accept(self, sender: str, payload: bytes, newest_version: int = -1) -> TransitionBatch | None:
        """Validate and store one payload; returns the batch, or None if rejected."""
        try:
            batch = self.codec.decode(payload, TransitionBatch)
            if batch.actor_id != sender:
                raise MessageError(
                    Reason.VALUE, f"actor_id: {batch.actor_id!r} published on the key of {sender!r}"
                )
        except SchemaError as err:
            self.rejections.record(sender, err)
            return None
        ident = (batch.actor_id, batch.incarnation)
        state = self.identities.setdefault(ident, IdentityState())
        if batch.first_seq < state.next_seq:
            self.duplicates += 1
            self.rejections.record(
                sender,
                MessageError(
                    Reason.VALUE,
                    f"first_seq: {batch.first_seq} already received from {sender}/{batch.incarnation}"
                    f" (expected {state.next_seq})",
                ),
            )
            return None
        if batch.first_seq > state.next_seq:
            state.gaps += batch.first_seq - state.next_seq
        self.replay.add_batch(
            batch.observation, batch.action, batch.reward, batch.next_observation, batch.terminal
        )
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

    def accepted_by_identity(self) -> dict[str, int]:
        return {f"{a}:{i}": s.accepted for (a, i), s in self.identities.items()}

    def state_dict(self) -> dict[str, object]:
        """Plain Python state for checkpoints (no numpy, no pickle)."""
        return {
            "episodes_done": self.episodes_done,
            "inserted": self.inserted,
            "identities": {
                f"{a}\x1f{i}": [s.next_seq, s.accepted, s.gaps]
                for (a, i), s in self.identities.items()
            },
        }

    def load_state_dict(self, state: dict[str, object]) -> None:
        self.episodes_done = int(state["episodes_done"])  # type: ignore[arg-type]
        self.inserted = int(state["inserted"])  # type: ignore[arg-type]
        idents = state["identities"]
        assert isinstance(idents, dict)
        self.identities = {}
        for key, (next_seq, accepted, gaps) in idents.items():
            actor, inc = key.split("\x1f", 1)
            self.identities[(actor, inc)] = IdentityState(int(next_seq), int(accepted), int(gaps))
