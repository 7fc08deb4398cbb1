"""How long each actor went unheard: the learner's log of the fleet's gaps.

Liveliness (:mod:`scenaug.learner.fleet.roster`) says when zenoh gave up on an actor
(its lease, 10 s), not how long the actor was away, and nothing at all about a
shorter outage. So its stats heartbeat (every second while it acts, every 5 s
while it waits for credit or acknowledgements, ``actors/sink.py``) and its
liveliness token appearing count as hearing from it. Silence of
:data:`SILENT_AFTER_S` or more is then said once while it lasts and once when it
ends::

    actor a0 silent for 8.0 s                  (warning, from the main loop)
    actor a0 silent for 10.4 s, back           (when anything of a0 arrives again)

A learner that did not run itself (SIGSTOP, swapped out, starved of CPU) hears
nobody meanwhile, so its own stalls are noted and named in the line::

    the learner's loop did not run for 30.0 s
    actor a0 silent for 30.6 s, back (this learner was stalled for 30.0 s of it)

Call sequence (``heard`` from any thread, ``tick`` from the main loop)::

    watch = SilenceWatch()
    watch.heard("a0")     # stats, liveliness joins (of admitted actors: learner/fleet/roster.py)
    watch.forget("a0")    # none of its incarnations is admitted any more
    watch.tick()          # each loop iteration: notes stalls, warns of silences
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

log = logging.getLogger("scenaug.learner")

SILENT_AFTER_S = 8.0
"""A healthy actor is heard at least every ~6 s (a stats heartbeat 5 s into a credit
wait, after up to a second since its last one); 8 s of silence is not throttling."""


@dataclass
class _Heard:
    at: float
    warned: bool = False


class SilenceWatch:
    """Last time each actor was heard, and the learner's own stalls."""

    def __init__(self, silent_after_s: float = SILENT_AFTER_S, clock: Callable[[], float] = time.monotonic) -> None:
        if silent_after_s <= 0:
            raise ValueError(f"silent_after_s must be > 0, got {silent_after_s}")
        self.silent_after_s, self._clock = silent_after_s, clock
        self._last: dict[str, _Heard] = {}
        self._lock = threading.Lock()
        self._last_tick: float | None = None
        self._stalls: deque[tuple[float, float]] = deque(maxlen=16)
        """(start, end) of the learner's recent stalls, for the lines that follow them."""

    def heard(self, actor_id: str) -> float | None:
        """``actor_id`` was just heard; returns the silence it ends when that was long enough to say."""
        now = self._clock()
        with self._lock:
            prev = self._last.get(actor_id)
            self._last[actor_id] = _Heard(now)
            if prev is None or now - prev.at < self.silent_after_s:
                return None
            stalled = self._stalled_between(prev.at, now)
        silence = now - prev.at
        ours = f" (this learner was stalled for {stalled:.1f} s of it)" if stalled > 0 else ""
        log.info("actor %s silent for %.1f s, back%s", actor_id, silence, ours)
        return silence

    def forget(self, actor_id: str) -> None:
        """``actor_id`` has no admitted incarnation any more: stop watching it."""
        with self._lock:
            self._last.pop(actor_id, None)

    def tick(self) -> list[str]:
        """Note a stall of this loop; warn, once per silence, of actors unheard for too long
        (unless this learner's own stall explains it). Returns the actors warned of."""
        now = self._clock()
        with self._lock:
            if self._last_tick is not None and now - self._last_tick >= self.silent_after_s:
                self._stalls.append((self._last_tick, now))
                log.warning("the learner's loop did not run for %.1f s", now - self._last_tick)
            self._last_tick = now
            late = []
            for actor_id, heard in self._last.items():
                quiet = now - heard.at
                if not heard.warned and quiet - self._stalled_between(heard.at, now) >= self.silent_after_s:
                    heard.warned = True
                    late.append((actor_id, quiet))
        for actor_id, quiet in late:
            log.warning("actor %s silent for %.1f s", actor_id, quiet)
        return [actor_id for actor_id, _ in late]

    def _stalled_between(self, start: float, end: float) -> float:
        """Seconds of [start, end] this learner spent stalled (recorded, or going on now)."""
        spans = list(self._stalls)
        if self._last_tick is not None and end - self._last_tick >= self.silent_after_s:
            spans.append((self._last_tick, end))  # a stall the main loop has not noted yet
        return sum(max(0.0, min(end, b) - max(start, a)) for a, b in spans)
