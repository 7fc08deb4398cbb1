"""Finished episodes, held back and sent to rerun in columns.

Kept apart from :class:`scenaug.common.monitor.recording.Monitor` because it is
the one part of logging with state of its own (the rows not yet sent and the
success window) and its own timing rule. With short episodes, one ``log`` call
per metric per episode was most of an actor's logging cost; a column per entity
path costs about as much as one such call, so episodes that end within
``EPISODE_BATCH_S`` of each other go together.

Call sequence (the Monitor's)::

    batch = EpisodeBatch(success_window=100)
    batch.add({"actor/episode/return": ...}, reached=True, path=..., learner_step=3, env_step=57)
    if batch.due():
        batch.send(rec)
    batch.send(rec)                          # also from Monitor.scalars and Monitor.close
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Mapping
from typing import NamedTuple

import rerun as rr

EPISODE_BATCH_S = 1.0
"""Episodes that end closer together than this are sent together (one column per path)."""
SUCCESS_RATE = "actor/episode/success_rate"
"""The windowed success rate :meth:`EpisodeBatch.add` adds to every episode's metrics."""


class _Row(NamedTuple):
    """One episode's values by entity path, with the clocks it was stamped with."""

    values: dict[str, float]
    learner_step: int | None
    env_step: int | None
    wall_s: float


class EpisodeBatch:
    """The episodes of one process not yet sent, and its success rate over the last ``success_window``."""

    def __init__(self, success_window: int = 100) -> None:
        self._outcomes: deque[bool] = deque(maxlen=success_window)
        self._rows: list[_Row] = []
        self._sent_s = -math.inf

    def __bool__(self) -> bool:
        """True while some episode waits to be sent."""
        return bool(self._rows)

    def add(
        self,
        values: Mapping[str, float],
        *,
        reached: bool,
        path: Callable[[str], str],
        learner_step: int | None,
        env_step: int | None,
    ) -> dict[str, float]:
        """Hold one episode's metrics (by name) plus the windowed success rate, stamped now;
        return them by name (for metrics.csv).

        :param path: the entity path of a metric name (the Monitor's naming rule).
        """
        self._outcomes.append(reached)
        named = {**values, SUCCESS_RATE: sum(self._outcomes) / len(self._outcomes)}
        by_path = {path(name): float(v) for name, v in named.items()}
        self._rows.append(_Row(by_path, learner_step, env_step, time.time()))
        return named

    def due(self) -> bool:
        """Whether ``EPISODE_BATCH_S`` has passed since the last send."""
        return time.monotonic() - self._sent_s >= EPISODE_BATCH_S

    def send(self, rec: rr.RecordingStream | None) -> None:
        """Send the held rows (dropped when ``rec`` is None): per path, one column with its time columns."""
        rows, self._rows = self._rows, []
        self._sent_s = time.monotonic()
        if rec is None or not rows:
            return
        series: dict[tuple[str, bool, bool], list[_Row]] = {}
        for row in rows:
            clocks = (row.learner_step is not None, row.env_step is not None)
            for entity in row.values:
                series.setdefault((entity, *clocks), []).append(row)
        for (entity, has_learner, has_env), points in series.items():
            indexes = [rr.TimeColumn("wall_time", timestamp=[p.wall_s for p in points])]
            if has_learner:
                indexes.append(rr.TimeColumn("learner_step", sequence=[int(p.learner_step or 0) for p in points]))
            if has_env:
                indexes.append(rr.TimeColumn("env_step", sequence=[int(p.env_step or 0) for p in points]))
            scalars = rr.Scalars.columns(scalars=[p.values[entity] for p in points])
            rec.send_columns(entity, indexes=indexes, columns=scalars)
