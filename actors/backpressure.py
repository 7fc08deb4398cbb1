"""What an actor holds while the learner takes nothing, in rows and bytes, from the config.

A learner that stops taking transitions (SIGSTOP, a partition, a slow disk)
makes every actor block in :meth:`TransitionSink.add`: it waits for credit (and
for acknowledgements), it neither drops data nor steps on. Meanwhile it holds,
with B = ``runtime.transition_batch``, W = ``runtime.worlds_per_actor``, U =
``runtime.unacked_max_rows`` and C = ``limiter.credit_batch``:

* **queued**: the sink's queue. ``add`` appends one step (W rows) to fewer
  than B rows and blocks once B are held, so at most B + W - 1 rows.
* **unacknowledged**: what it sent and the learner has not acknowledged as on
  disk (:mod:`scenaug.actors.unacked`), kept to send again; the sink sends a new
  batch only while it fits, so at most U rows. Views keep their base arrays alive
  (a step's W rows, a batch split by an acknowledgement), at most B + W rows more.
* **in flight**: published and not taken in: encoded copies in zenoh's buffers (in
  this process) or in the kernel's sockets, within both U and the credit the
  learner granted. A top-up waits until less than C is unused and a comeback
  grants C more (:mod:`scenaug.learner.fleet.credit`), so at most 3C - 1 rows.

Nothing else grows: the acting loop itself is blocked in ``add``.

    bound = hold_bound(cfg)
    bound.total_bytes         # the defaults (B=32, W=1, U=16384, C=64): 5.3 MB per actor
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import Config
from scenaug.common.runs import config_fingerprint, new_incarnation
from scenaug.common.wire.codec import Codec
from scenaug.common.wire.columns import ACTION_DIM, COLUMNS, TransitionColumns
from scenaug.common.wire.messages import TransitionBatch


class HoldBound(NamedTuple):
    """Upper bounds on what one blocked actor holds (see the module docstring)."""

    queued_rows: int
    """B + W - 1: the most ``sink.pending`` (``actor/pending``) can be."""
    unacked_rows: int
    """U: the most ``sink.unacked.rows`` (``actor/unacked``) can be."""
    memory_rows: int
    """Rows of arrays the queue and the unacknowledged batches keep alive: B + W - 1 + U + B + W."""
    in_flight_rows: int
    """min(U, 3C - 1): rows published and not yet taken in, encoded."""
    row_bytes: int
    """One transition's columns."""
    message_bytes: int
    """One TransitionBatch's encoding beyond its rows (header, keys, framing)."""

    @property
    def total_bytes(self) -> int:
        """Everything above; the encoded rows as messages of one row each (the worst case)."""
        return self.memory_rows * self.row_bytes + self.in_flight_rows * (self.row_bytes + self.message_bytes)

    def describe(self) -> str:
        return (
            f"queue <= {self.queued_rows} rows, unacknowledged <= {self.unacked_rows} rows, "
            f"in flight <= {self.in_flight_rows} rows; {self.row_bytes} B a row, "
            f"{self.message_bytes} B a message: <= {self.total_bytes / 2**20:.1f} MiB in all"
        )


def row_bytes(obs_dim: int, act_dim: int = ACTION_DIM) -> int:
    """Sum over the columns of itemsize x width (obs_dim, act_dim or 1)."""
    width = {"": 1, "obs": obs_dim, "act": act_dim}
    return sum(spec.dtype.itemsize * width[spec.width] for spec in COLUMNS.values())


def message_bytes(cfg: Config, actor_id: str = "actor-0") -> int:
    """Bytes of an encoded one-row batch of ``actor_id`` beyond its row, with this
    config's fingerprint and a real incarnation (the header's strings count)."""
    dim = ObsLayout.from_env(cfg.env).dim
    width = {"obs": dim, "act": ACTION_DIM}
    one = TransitionColumns.of(**{
        name: np.zeros((1, width[spec.width]) if spec.width else (1,), spec.dtype) for name, spec in COLUMNS.items()
    })  # fmt: skip
    batch = TransitionBatch.trusted(
        one, actor_id=actor_id, incarnation=new_incarnation(), batch_seq=2**40, first_seq=2**40,
        policy_generation="0" * 8, config_fingerprint=config_fingerprint(cfg),
    )  # fmt: skip
    return len(Codec(dim, ACTION_DIM, cfg.runtime.max_message_bytes).encode(batch)) - row_bytes(dim)


def hold_bound(cfg: Config, actor_id: str = "actor-0") -> HoldBound:
    b, w, u = cfg.runtime.transition_batch, cfg.runtime.worlds_per_actor, cfg.runtime.unacked_max_rows
    return HoldBound(
        queued_rows=b + w - 1, unacked_rows=u, memory_rows=(b + w - 1) + u + (b + w),
        in_flight_rows=min(u, 3 * cfg.limiter.credit_batch - 1),
        row_bytes=row_bytes(ObsLayout.from_env(cfg.env).dim), message_bytes=message_bytes(cfg, actor_id),
    )  # fmt: skip
