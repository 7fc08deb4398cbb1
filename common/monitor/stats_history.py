"""Every ``stats/<role>/<id>`` message of a run, kept with its arrival time.

A transport-agnostic recorder: hand :meth:`StatsHistory.on_stats` to any
``Transport.subscribe(topics.all_stats, ...)``. Benchmarks and integration
tests use it to read a live fleet's counters and to wait, without sleeps, for
a condition over what has arrived::

    history = StatsHistory()
    transport.subscribe(topics.all_stats, history.on_stats)
    history.wait_for(lambda: history.latest("learner", "learner").get("learner/updates", 0) > 0, 60, "training")
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from typing import Any, TypeVar

from scenaug.common.wire.codec import Codec
from scenaug.common.errors import SchemaError
from scenaug.common.wire.messages import Stats

T = TypeVar("T")
Metrics = dict[str, Any]


class StatsHistory:
    def __init__(self, clock: Callable[[], float] = time.time, codec: Codec | None = None) -> None:
        self.clock = clock
        self.codec = codec or Codec()
        self.changed = threading.Condition()
        self._history: dict[tuple[str, str], list[tuple[float, Metrics]]] = {}

    def on_stats(self, _key: str, payload: bytes) -> None:
        """Subscription callback; a payload that is not valid Stats is ignored."""
        try:
            msg = self.codec.decode(payload, Stats)
        except SchemaError:
            return
        with self.changed:
            self._history.setdefault((msg.role, msg.sender_id), []).append((self.clock(), dict(msg.metrics)))
            self.changed.notify_all()

    def series(self, role: str, sender_id: str, since: float = 0.0) -> list[tuple[float, Metrics]]:
        """(arrival time, metrics) of one sender, oldest first, from ``since`` on."""
        with self.changed:
            return [(t, m) for t, m in self._history.get((role, sender_id), []) if t >= since]

    def metrics(self, role: str, sender_id: str, since: float = 0.0) -> list[Metrics]:
        return [m for _, m in self.series(role, sender_id, since)]

    def latest(self, role: str, sender_id: str, since: float = 0.0) -> Metrics:
        series = self.series(role, sender_id, since)
        return series[-1][1] if series else {}

    def wait_for(self, predicate: Callable[[], T], timeout_s: float, what: str = "stats") -> T:
        """Re-check ``predicate`` whenever stats arrive, until it is truthy or the deadline."""
        deadline = time.monotonic() + timeout_s
        with self.changed:
            while True:
                value = predicate()
                if value:
                    return value
                left = deadline - time.monotonic()
                if left <= 0:
                    raise TimeoutError(f"timed out after {timeout_s:.0f} s waiting for {what}")
                self.changed.wait(timeout=min(left, 0.5))
