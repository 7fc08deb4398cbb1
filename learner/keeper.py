"""Periodic learner checkpoints that survive a full or failing disk.

A failed write (ENOSPC, EIO, a read-only remount) must not kill a learner
that is otherwise training fine: :func:`save_checkpoint` leaves the previous
checkpoint intact and removes its temp file, so the keeper logs one line
naming the path and errno, retries with a doubling delay (from
``FIRST_RETRY_S`` up to the checkpoint period) and reports the state in the
learner's stats. With ``runtime.max_checkpoint_failures`` > 0 the learner
stops cleanly (summary written) after that many consecutive failures instead.

    keeper = CheckpointKeeper(service.save, paths.checkpoint, period_s=120.0)
    if keeper.due() and not keeper.save() and keeper.exhausted: stop
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from pathlib import Path

from scenaug.common.runs import describe_os_error

log = logging.getLogger("scenaug.learner")

FIRST_RETRY_S = 2.0
"""Delay before the first retry of a failed checkpoint (then doubled, up to the period)."""


class CheckpointKeeper:
    """When to write the next checkpoint, and what the last failures were."""

    def __init__(
        self,
        write: Callable[[], None],
        path: Path,
        period_s: float,
        max_failures: int = 0,
        first_retry_s: float = FIRST_RETRY_S,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self._write, self.path, self.period_s = write, path, period_s
        self.max_failures, self.first_retry_s, self._clock = max_failures, first_retry_s, clock
        self.next_at = clock() + period_s
        self.failures = 0
        """Consecutive failed writes (0 once one succeeds)."""
        self.total_failures = 0

    @property
    def failing(self) -> bool:
        return self.failures > 0

    @property
    def exhausted(self) -> bool:
        """The config asks to stop: this many consecutive writes failed."""
        return self.max_failures > 0 and self.failures >= self.max_failures

    def due(self) -> bool:
        return self._clock() >= self.next_at

    def retry_delay_s(self) -> float:
        """Doubling from first_retry_s, never longer than the checkpoint period."""
        first = min(self.first_retry_s, self.period_s)
        return min(self.period_s, first * 2 ** max(0, self.failures - 1))

    def save(self) -> bool:
        """Write a checkpoint now; True if it was written. An OSError is logged and
        counted, never raised (any other exception is a bug and propagates)."""
        try:
            self._write()
        except OSError as exc:
            self.failures += 1
            self.total_failures += 1
            self.next_at = self._clock() + self.retry_delay_s()
            log.error(
                "checkpoint %s failed: %s; the last good checkpoint is kept; retry %d in %.1fs",
                self.path, describe_os_error(exc), self.failures, self.retry_delay_s(),
            )
            return False
        if self.failures:
            log.warning("checkpoint %s written again after %d failed attempt(s)", self.path, self.failures)
        self.failures = 0
        self.next_at = self._clock() + self.period_s
        return True

    def stats(self) -> dict[str, int]:
        return {
            "learner/checkpoint_failing": int(self.failing),
            "learner/checkpoint_failures": self.total_failures,
        }
