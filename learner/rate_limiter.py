"""Reverb-style rate limiter on updates per inserted transition.

The updates owed for the inserts are the one schedule's
(:meth:`UpdateSchedule.owed <scenaug.learner.schedule.UpdateSchedule.owed>`, ratio mode at
``limiter.target_ratio``, exact fractions); the limiter adds the band around it in
which the learner and the actors run without waiting for each other. With target
ratio r, tolerance e (in updates) and an offset I_0 (the inserts already in replay
when training starts), the learner and the actors keep

    U ≈ r · (I - I_0),   |r · (I - I_0) - U| ≤ e

where I counts accepted transitions and U counts updates. Whichever side runs
ahead waits:

* the learner may update only while ``r·(I - I_0) - (U + 1) ≥ -e``;
* actors may insert only while ``r·(I + 1 - I_0) - U ≤ e``. They are told so
  through *credit* (:mod:`scenaug.learner.fleet.credit`): the sequence number each
  actor incarnation may send up to. A throttled actor pauses; it never drops
  data.

When the learner waits for data, the fleet always holds more than ``(2e - 1)/r``
transitions of credit, so neither side can deadlock as long as e exceeds one
actor batch. Before :meth:`start` (the PID warm-up), inserts are unlimited.

    >>> lim = RateLimiter(target_ratio=1.0, tolerance=10.0)
    >>> lim.record_inserts(100); lim.start()    # warm-up data owes no updates
    >>> lim.updates_allowed()                   # only the tolerance band
    10
    >>> lim.record_update(10); lim.can_update()
    False
    >>> lim.record_inserts(5); lim.can_update()
    True
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from fractions import Fraction

from scenaug.common.config.sections import LimiterConfig
from scenaug.learner.schedule import UpdateSchedule


@dataclass
class RateLimiter:
    target_ratio: float = 1.0
    tolerance: float = 500.0
    inserted: int = 0
    updates: int = 0
    offset_inserts: int = 0
    started: bool = False
    learner_blocked_s: float = 0.0
    _blocked_since: float | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        self.schedule = UpdateSchedule.for_learner(self.target_ratio)

    @classmethod
    def from_config(cls, cfg: LimiterConfig) -> RateLimiter:
        return cls(target_ratio=cfg.target_ratio, tolerance=cfg.tolerance)

    def start(self) -> None:
        """Begin enforcing the ratio from here (end of warm-up): I_0 is set so that
        r·(I - I_0) = U, i.e. the updates already made count as paid for (U = 0 on a
        fresh run, so I_0 = I)."""
        if not self.started:
            self.started = True
            self.offset_inserts = self.inserted - int(self.updates / self.schedule.ratio)

    def pause(self) -> None:
        """Stop enforcing until the next :meth:`start`: inserts are unlimited and
        excluded from the ratio. Used after a resume that lost the replay buffer,
        which must refill to its minimum size before any update can run."""
        self.started = False

    def record_inserts(self, n: int) -> None:
        self.inserted += n

    def record_update(self, n: int = 1) -> None:
        self.updates += n

    def owed(self) -> float:
        """Updates owed for the inserts so far: r·(I - I_0) - U (negative: ahead)."""
        return float(self._owed_exactly())

    def _owed_exactly(self) -> Fraction:
        return self.schedule.owed(self.inserted - self.offset_inserts, self.updates)

    def caught_up(self) -> bool:
        """True once less than one update is owed for the inserts so far (r·(I - I_0) - U < 1)."""
        return self.started and self.owed() < 1.0

    def can_update(self) -> bool:
        """True when one more update keeps U within the band; tracks blocked time."""
        ok = self.started and self.owed() - 1.0 >= -self.tolerance
        now = time.monotonic()
        if ok and self._blocked_since is not None:
            self.learner_blocked_s += now - self._blocked_since
            self._blocked_since = None
        elif not ok and self.started and self._blocked_since is None:
            self._blocked_since = now
        return ok

    def updates_due(self) -> int:
        """The whole updates owed for the inserts so far, floor(r·(I - I_0) - U), with no band:
        after each insert exactly what the one schedule's ``on_step`` hands out for it from the
        start (``runtime.lockstep``, where nothing may depend on who ran ahead)."""
        if not self.started:
            return 0
        return max(0, math.floor(self._owed_exactly()))

    def updates_allowed(self) -> int:
        """How many updates may run back to back before data must arrive."""
        if not self.started:
            return 0
        return max(0, int(math.floor(self.owed() + self.tolerance)))

    def insert_cap(self) -> int | None:
        """Total inserts the fleet may have made; None while unlimited (warm-up)."""
        if not self.started:
            return None
        return self.offset_inserts + math.floor((Fraction(self.tolerance) + self.updates) / self.schedule.ratio)

    def actual_ratio(self) -> float:
        """Updates per insert since start (compare with target_ratio)."""
        n = self.inserted - self.offset_inserts
        return self.updates / n if self.started and n > 0 else 0.0

    def state_dict(self) -> dict[str, float | int | bool]:
        return {
            "target_ratio": self.target_ratio,
            "tolerance": self.tolerance,
            "inserted": self.inserted,
            "updates": self.updates,
            "offset_inserts": self.offset_inserts,
            "started": self.started,
            "learner_blocked_s": self.learner_blocked_s,
        }

    def load_state_dict(self, state: dict[str, float | int | bool]) -> None:
        """Restore the counters; ratio and tolerance come from the current config
        (they are saved for the record, so a resumed run may change them)."""
        self.inserted = int(state["inserted"])
        self.updates = int(state["updates"])
        self.offset_inserts = int(state["offset_inserts"])
        self.started = bool(state["started"])
        self.learner_blocked_s = float(state["learner_blocked_s"])
