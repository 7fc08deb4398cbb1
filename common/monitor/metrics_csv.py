"""``runs/<run>/metrics.csv``: every scalar a run's writer logs, for people and plots.

Rerun is the live view; this file is what ``scenaug plot`` and pandas read
after a run. The :class:`~scenaug.common.monitor.recording.Monitor` of the
process that writes the run directory (the serial trainer, the learner) feeds
it every scalar it logs, under the name the scalar has in rerun and in the
stats (the naming rule of :mod:`scenaug.common.monitor.recording`); the
learner also adds the scalars of the actors' Stats messages it receives.

Long format, one row per value, so a new metric needs no new column and a
resumed run appends to the same file::

    wall_time,role,id,learner_step,env_step,name,value
    1765880000.123,learner,learner,4200,,learner/loss/q1,0.0312
    1765880000.456,actor,actor-0,41,8190,actor/steps_per_s,812.0

``role`` is the namespace the value was logged in (learner, actor,
evaluator), ``id`` the process within it (the actor id; the serial trainer
is ``trainer``). ``learner_step`` and ``env_step`` are the step counters last
known when the value was logged; empty when unknown (the learner's own rows
have no env step: ``learner/inserted`` is its count of transitions).

Rows are buffered and appended at most once per :data:`FLUSH_PERIOD_S` (or
when :data:`MAX_PENDING_ROWS` wait), and :meth:`MetricsCsv.close` (from
``Monitor.close``, which the role shell always runs) writes the rest, so a
clean exit or a stop signal loses nothing and the disk sees one small append
every few seconds. Thread-safe: the learner adds actor rows from a transport
callback.

    table = MetricsCsv(paths.root / METRICS_FILE)
    table.add("learner", "learner", {"learner/loss/q1": 0.03}, learner_step=4200)
    table.close()
"""

from __future__ import annotations

import csv
import logging
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path

log = logging.getLogger(__name__)

METRICS_FILE = "metrics.csv"
COLUMNS = ("wall_time", "role", "id", "learner_step", "env_step", "name", "value")
FLUSH_PERIOD_S = 5.0
"""The file is appended to at most once per this many seconds (by the first :meth:`MetricsCsv.add`
after it), so a crash (SIGKILL) loses at most the rows of the last period or so."""
MAX_PENDING_ROWS = 20_000
"""A burst of this many rows is written at once rather than held (bounded memory)."""

Row = tuple[str, str, str, str, str, str, str]


class MetricsCsv:
    """Buffered, append-only writer of the long-format table described in the module docstring."""

    def __init__(
        self, path: Path, *, flush_period_s: float = FLUSH_PERIOD_S, clock: Callable[[], float] = time.monotonic
    ) -> None:
        self.path = path
        self._period_s, self._clock = flush_period_s, clock
        self._lock = threading.Lock()
        self._rows: list[Row] = []
        self._next_flush = clock() + flush_period_s
        self._failed = False
        self._closed = False

    def add(
        self,
        role: str,
        ident: str,
        values: Mapping[str, float],
        *,
        learner_step: int | None = None,
        env_step: int | None = None,
    ) -> None:
        """Hold one row per value, stamped now; write them out when a flush is due."""
        stamp, lstep, estep = f"{time.time():.3f}", _step(learner_step), _step(env_step)
        with self._lock:
            if self._closed:
                return
            self._rows.extend((stamp, role, ident, lstep, estep, name, repr(float(v))) for name, v in values.items())
            due = self._clock() >= self._next_flush or len(self._rows) >= MAX_PENDING_ROWS
        if due:
            self.flush()

    def flush(self) -> None:
        """Append the held rows (with the header when the file is new or empty)."""
        with self._lock:
            rows, self._rows = self._rows, []
            self._next_flush = self._clock() + self._period_s
            if rows:
                self._append(rows)

    def _append(self, rows: list[Row]) -> None:
        try:
            with self.path.open("a", newline="") as f:
                writer = csv.writer(f)
                if f.tell() == 0:
                    writer.writerow(COLUMNS)
                writer.writerows(rows)
        except OSError as exc:  # a full disk costs the table, never the run
            if not self._failed:
                log.error("could not append to %s: %s (metrics.csv rows are dropped)", self.path, exc)
            self._failed = True

    def close(self) -> None:
        """Write what is held; later rows are ignored. Idempotent."""
        self.flush()
        with self._lock:
            self._closed = True


def _step(step: int | None) -> str:
    return "" if step is None else str(int(step))
