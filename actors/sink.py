"""Where an actor's transitions go: buffered, credited, encoded, published (Acme's Adder).

The acting loop hands every step's columns to :meth:`TransitionSink.add` and
knows nothing else about sending. The sink:

* buffers them in a :class:`ColumnQueue`, which concatenates only the rows of
  the batch it hands out (never everything pending);
* sends a :class:`~scenaug.common.wire.messages.TransitionBatch` of
  ``batch_size`` rows whenever that many are held, numbered from the credit
  position (``first_seq``) so that the learner counts each transition once,
  signed with the key the incarnation received when it was admitted (``mac``);
* waits for credit (learner present, rate limiter allows) rather than drop,
  saying every 5 s why it waits, and calling ``on_wait`` so that the actor's
  health stays visible while it is throttled; every time the wait wakes
  (:meth:`ControlState.wake`, or each poll) it calls ``while_waiting``, where
  the actor loads weights that arrived meanwhile;
* keeps every batch it sent until the learner acknowledges it as on disk
  (:mod:`scenaug.actors.unacked`, at most ``unacked_max_rows``: beyond, it waits
  too), and resends from the acknowledged position, in order, whenever a learner
  (re)appears (:class:`~scenaug.actors.weights.ControlState` rewinds);
* sends everything held before the first transition of a new policy
  generation, so one generation per batch is exact;
* on shutdown (:meth:`close`), hands over what it holds if the learner takes it
  before a deadline;
* calls ``after_send`` after each new batch it published (``runtime.lockstep``: the
  actor waits there for the policy version that follows it).

    sink = TransitionSink(transport, topics, codec, control, identity, key, fingerprint, 256, stop, unacked_max_rows=16384)
    sink.add(steps.columns, weights.generation)   # per step; may resend, may wait for credit or acks
    sink.close()                                  # final flush, bounded by FINAL_FLUSH_S
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable

from scenaug.actors.unacked import UnackedBuffer
from scenaug.actors.weights import ControlState
from scenaug.common.runs import Identity
from scenaug.common.transport import Transport
from scenaug.common.wire.codec import Codec
from scenaug.common.wire.columns import TransitionColumns
from scenaug.common.wire.messages import TransitionBatch
from scenaug.common.wire.topics import Topics

log = logging.getLogger("scenaug.actor")
FINAL_FLUSH_S = 1.0
"""On shutdown, how long to wait for credit to send the transitions still held."""
NOTE_EVERY_S = 5.0
"""While waiting for credit, how often to say why (and call ``on_wait``)."""
CREDIT_POLL_S = 0.2


class ColumnQueue:
    """A FIFO of column chunks, each labelled with a tag (the policy generation).

    :meth:`take` returns up to ``n`` of the oldest rows that share one tag,
    concatenating just those; the rest stay where they are. The cost of a send
    is thus the batch's size, however much is pending."""

    def __init__(self) -> None:
        self._chunks: deque[tuple[str, TransitionColumns]] = deque()
        self._rows = 0

    def __len__(self) -> int:
        return self._rows

    def append(self, columns: TransitionColumns, tag: str) -> None:
        """Hold ``columns`` after everything held (views: the rollout makes fresh arrays each step)."""
        if columns.count:
            self._chunks.append((tag, columns))
            self._rows += columns.count

    def head(self, n: int) -> int:
        """How many rows :meth:`take` of ``n`` returns (the oldest rows of one tag, up to ``n``)."""
        tag, got = self._chunks[0][0], 0
        for chunk_tag, chunk in self._chunks:
            if chunk_tag != tag or got >= n:
                break
            got += chunk.count
        return min(got, n)

    def take(self, n: int) -> tuple[str, TransitionColumns]:
        """Remove and return (tag, up to ``n`` oldest rows of that tag); the queue must not be empty."""
        tag = self._chunks[0][0]
        parts: list[TransitionColumns] = []
        got = 0
        while got < n and self._chunks and self._chunks[0][0] == tag:
            _, chunk = self._chunks.popleft()
            if got + chunk.count > n:
                chunk, rest = chunk.split(n - got)
                self._chunks.appendleft((tag, rest))
            parts.append(chunk)
            got += chunk.count
        self._rows -= got
        return tag, TransitionColumns.concat(parts)


class TransitionSink:
    """Buffers an actor incarnation's transitions and publishes them as credit allows."""

    def __init__(
        self,
        transport: Transport,
        topics: Topics,
        codec: Codec,
        control: ControlState,
        identity: Identity,
        batch_key: bytes,
        config_fingerprint: str,
        batch_size: int,
        stop: threading.Event,
        on_wait: Callable[[], None] | None = None,
        unacked_max_rows: int = 16_384,
        while_waiting: Callable[[], None] | None = None,
        after_send: Callable[[], None] | None = None,
    ) -> None:
        if batch_size <= 0:
            raise ValueError(f"batch_size must be > 0, got {batch_size}")
        self.transport, self.codec, self.control, self.identity = transport, codec, control, identity
        self.batch_key = batch_key
        self.key = topics.transitions(identity.actor_id)
        self.fingerprint, self.batch_size = config_fingerprint, batch_size
        self.stop, self.on_wait, self.while_waiting, self.after_send = stop, on_wait, while_waiting, after_send
        self.unacked = UnackedBuffer(unacked_max_rows)
        self.resent = 0
        """Transitions published again (to a learner that may not hold them)."""
        self.batches = 0
        self.credit_wait_s = 0.0
        self._queue = ColumnQueue()
        self._generation = ""
        """The policy generation of the transitions added last."""

    @property
    def sent(self) -> int:
        """Transitions published, each counted once however often it was resent."""
        return self.unacked.end

    @property
    def pending(self) -> int:
        """Transitions held, not yet published."""
        return len(self._queue)

    def add(self, columns: TransitionColumns, policy_generation: str) -> None:
        """Hold ``columns`` (acted by weights of ``policy_generation``) and send the full batches.

        A new generation first sends everything held, partial batch included.
        Returns early, holding the rest, when ``stop`` is set or the learner says stop."""
        if policy_generation != self._generation:
            self.flush()
            self._generation = policy_generation
        self._queue.append(columns, policy_generation)
        self._send(force=False, deadline=None)

    def flush(self, deadline: float | None = None) -> None:
        """Send everything held as credit allows: until ``stop`` is set, or, with a
        ``deadline`` (a monotonic time), until then."""
        self._send(force=True, deadline=deadline)

    def close(self, timeout_s: float = FINAL_FLUSH_S) -> None:
        """On Ctrl-C / SIGTERM, hand over what was collected if the learner takes it soon.

        Nothing is sent when the learner asked the fleet to stop (it takes no more)."""
        if self.stop.is_set() and not self.control.stop:
            self.flush(deadline=time.monotonic() + timeout_s)

    def _send(self, force: bool, deadline: float | None) -> None:
        """Resend what a (re)appeared learner may not hold, then send the full batches held
        (all with ``force``); each waits for credit, a new one also for room to keep it."""
        control, unacked = self.control, self.unacked
        while True:
            unacked.release(min(control.acked, control.position))
            resending = control.position < unacked.end
            if resending:
                n = unacked.slice(control.position, self.batch_size)[1].count
            elif len(self._queue) >= self.batch_size or (force and len(self._queue) > 0):
                n = self._queue.head(self.batch_size)
            else:
                return
            room = None if resending else (lambda acked, n=n: unacked.has_room(n, acked))
            if not self._wait_for_credit(n, deadline, room):
                return
            if resending:
                self._resend()
            else:
                self._send_new(n)

    def _resend(self) -> None:
        position = self.control.position
        if position >= self.unacked.end:
            return
        generation, columns = self.unacked.slice(position, self.batch_size)
        if self.control.claim(position, columns.count):  # else rewound meanwhile: the loop looks again
            self._publish(columns, generation, position)
            self.resent += columns.count

    def _send_new(self, n: int) -> None:
        first_seq = self.unacked.end
        if not self.control.claim(first_seq, n):  # rewound meanwhile: resend first
            return
        generation, columns = self._queue.take(n)
        self._publish(columns, generation, first_seq)
        self.unacked.push(first_seq, generation, columns)
        if self.after_send is not None:
            self.after_send()

    def _wait_for_credit(self, n: int, deadline: float | None, room: Callable[[int], bool] | None) -> bool:
        """Block until ``n`` more may be sent and ``room(acked)``; False when giving up (stop, or the deadline)."""
        control = self.control
        t0 = time.monotonic()
        next_note = t0 + NOTE_EVERY_S
        while not (control.may_send(n) and (room is None or room(control.acked))):
            # A learner on another config never grants: give up, and the actor loop's control.check() says why.
            if control.stop or control.mismatch is not None or (
                self.stop.is_set() if deadline is None else time.monotonic() >= deadline
            ):
                return False
            control.wait_for_credit(n, timeout_s=CREDIT_POLL_S, room=room)
            if self.while_waiting is not None:
                self.while_waiting()
            now = time.monotonic()
            if now >= next_note:  # throttled, not stuck: say why, keep health visible
                log.info(
                    "waiting %.0fs to send %d transitions: %s; %d sent and not acknowledged (runtime.unacked_max_rows %d)",
                    now - t0, n, control.describe(), self.unacked.rows, self.unacked.max_rows,
                )  # fmt: skip
                if self.on_wait is not None:
                    self.on_wait()
                next_note = now + NOTE_EVERY_S
        self.credit_wait_s += time.monotonic() - t0
        return True

    def _publish(self, columns: TransitionColumns, generation: str, first_seq: int) -> None:
        batch = TransitionBatch.trusted(
            columns,
            actor_id=self.identity.actor_id,
            incarnation=self.identity.incarnation,
            batch_seq=self.batches,
            first_seq=first_seq,
            policy_generation=generation,
            config_fingerprint=self.fingerprint,
        ).signed(self.batch_key)
        self.transport.publish(self.key, self.codec.encode(batch))
        self.batches += 1
