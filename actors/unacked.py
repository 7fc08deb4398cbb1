"""The transitions an actor sent and the learner has not yet acknowledged as on disk.

A learner that dies loses what it had not persisted, and whatever was in flight to it.
So the actor's :class:`~scenaug.actors.sink.TransitionSink` keeps every batch it sends
here, in sequence order, until ``Control.acked`` says the learner holds it (the replay
log, ``replay.persist``), and resends from the acknowledged position when a learner
(re)appears; the learner stores each (identity, sequence number) once.

The buffer is bounded by ``runtime.unacked_max_rows``: the sink sends a new batch only
while the rows held after the acknowledged position, plus the batch, fit, and waits
otherwise, so an actor's memory stays bounded and nothing is ever dropped::

    >>> import numpy as np
    >>> from scenaug.common.wire.columns import TransitionColumns
    >>> def cols(n):
    ...     z = np.zeros(n)
    ...     return TransitionColumns.of(episode_id=z, step=z, rho=z + 1, policy_version=z, observation=np.zeros((n, 2)),
    ...         action=np.zeros((n, 2)), reward=z, next_observation=np.zeros((n, 2)), terminal=z, truncated=z, controller=z)
    >>> held = UnackedBuffer(max_rows=8)
    >>> held.push(0, "g", cols(4)); held.push(4, "g", cols(4))
    >>> held.has_room(1, acked=0), held.has_room(1, acked=3)
    (False, True)
    >>> held.release(6), held.start, held.end
    (6, 6, 8)
    >>> generation, rows = held.slice(6, max_rows=32)
    >>> rows.count
    2
"""

from __future__ import annotations

from collections import deque
from typing import NamedTuple

from scenaug.common.wire.columns import TransitionColumns


class Held(NamedTuple):
    """One sent batch: its first sequence number, the policy generation that acted, the rows."""

    first_seq: int
    generation: str
    columns: TransitionColumns

    @property
    def end(self) -> int:
        return self.first_seq + self.columns.count


class UnackedBuffer:
    """Sent rows ``[start, end)`` of one incarnation, as the batches they were sent in."""

    def __init__(self, max_rows: int) -> None:
        if max_rows <= 0:
            raise ValueError(f"max_rows must be > 0, got {max_rows}")
        self.max_rows = max_rows
        self._held: deque[Held] = deque()
        self.start = 0
        """Sequence number of the oldest row held (every row below it was acknowledged)."""
        self.end = 0
        """Sequence number after the newest row sent: the transitions this incarnation sent."""

    @property
    def rows(self) -> int:
        return self.end - self.start

    def push(self, first_seq: int, generation: str, columns: TransitionColumns) -> None:
        """Hold a batch just sent for the first time; batches follow on (``first_seq == end``)."""
        assert first_seq == self.end, (first_seq, self.end)
        self._held.append(Held(first_seq, generation, columns))
        self.end += columns.count

    def has_room(self, n: int, acked: int) -> bool:
        """Whether ``n`` more rows fit once the rows below ``acked`` are let go."""
        return self.end - max(self.start, min(acked, self.end)) + n <= self.max_rows

    def release(self, acked: int) -> int:
        """Let go of the rows below ``acked``; returns how many."""
        acked = min(acked, self.end)
        released = max(0, acked - self.start)
        while self._held and self._held[0].end <= acked:
            self._held.popleft()
        if self._held and self._held[0].first_seq < acked:
            first = self._held.popleft()
            _, rest = first.columns.split(acked - first.first_seq)
            self._held.appendleft(Held(acked, first.generation, rest))
        self.start = max(self.start, acked)
        return released

    def slice(self, position: int, max_rows: int) -> tuple[str, TransitionColumns]:
        """(generation, up to ``max_rows`` rows from ``position`` on, all of the batch that holds it),
        to resend; ``position`` must be held (``start <= position < end``)."""
        assert self.start <= position < self.end, (self.start, position, self.end)
        for held in self._held:
            if held.end > position:
                _, rest = held.columns.split(position - held.first_seq)
                head, _ = rest.split(min(max_rows, rest.count))
                return held.generation, head
        raise AssertionError("unreachable: position is held")  # pragma: no cover
