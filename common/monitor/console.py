"""What people without a viewer see: a compact status line, a summary table, and metric sinks.

The renderers are pure functions of plain dicts, so the same numbers that go to
rerun can be printed on a headless training box and tested without a terminal.
This module never imports ``rerun``: :class:`RerunMetrics` reaches it through a
:class:`scenaug.common.monitor.recording.Monitor` that its process owns.

    >>> render_status_line("learner", {"learner_step": 12345, "loss/q": 0.5321, "alpha": 0.01})
    'learner | learner_step 12.3k | q 0.532 | alpha 0.01'
    >>> sink = StdoutMetrics("actor/0", stream=io.StringIO())
    >>> sink.write({"env_step": 200, "env_steps_per_s": 812.4})
    >>> sink.close()
"""

from __future__ import annotations

import io
import math
import sys
import time
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Protocol, TextIO

if TYPE_CHECKING:
    from scenaug.common.monitor.recording import Monitor, Scope

__all__ = [
    "MetricsSink",
    "NullMetrics",
    "RerunMetrics",
    "StdoutMetrics",
    "SUMMARY_COLUMNS",
    "format_number",
    "render_status_line",
    "render_summary_table",
]


class MetricsSink(Protocol):
    """Where a process writes its periodic metrics (Acme's ``Logger``).

    Call sequence: ``sink.write({...})`` on every logging interval, then
    ``sink.close()`` once. Keys are slash namespaces relative to the writer's
    role (``"loss/q"``); the keys ``learner_step`` and ``env_step`` are clocks,
    which a rerun sink turns into timelines instead of plots.
    """

    def write(self, values: Mapping[str, float]) -> None:
        """Record one set of metrics taken at the same moment."""
        ...

    def close(self) -> None:
        """Flush and release; idempotent."""
        ...


class NullMetrics:
    """A :class:`MetricsSink` that drops everything (monitoring off)."""

    def write(self, values: Mapping[str, float]) -> None:
        """Drop ``values``."""

    def close(self) -> None:
        """Nothing to release."""


class StdoutMetrics:
    """A :class:`MetricsSink` that prints one compact status line per write.

    :param label: the writer shown at the start of each line, e.g. ``"actor/3"``.
    :param stream: where lines go (stdout by default).
    :param min_interval_s: writes closer together than this are skipped, so a
        fast loop that writes every step cannot flood a terminal.
    :param keys: show only these keys (and the clocks), in this order.
    """

    def __init__(
        self,
        label: str,
        *,
        stream: TextIO | None = None,
        min_interval_s: float = 0.0,
        keys: Sequence[str] | None = None,
    ) -> None:
        self._label = label
        self._stream = stream if stream is not None else sys.stdout
        self._min_interval_s = min_interval_s
        self._keys = keys
        self._last_write_s = -math.inf
        self._closed = False

    def write(self, values: Mapping[str, float]) -> None:
        """Print ``values`` as one line unless closed or inside ``min_interval_s``."""
        now = time.monotonic()
        if self._closed or now - self._last_write_s < self._min_interval_s:
            return
        self._last_write_s = now
        print(render_status_line(self._label, values, keys=self._keys), file=self._stream, flush=True)

    def close(self) -> None:
        """Stop printing; idempotent."""
        self._closed = True


class RerunMetrics:
    """A :class:`MetricsSink` that logs to rerun through a :class:`~scenaug.common.monitor.recording.Monitor`.

    ``learner_step`` and ``env_step`` in the dict are taken as clocks; every other
    key becomes ``<root>/<key>``. ``close`` leaves the Monitor open: it belongs to its process.
    """

    def __init__(self, monitor: Monitor, scope: Scope | None = None) -> None:
        self._monitor = monitor
        self._scope = scope

    def write(self, values: Mapping[str, float]) -> None:
        """Log one set of metrics."""
        ls, es = values.get("learner_step"), values.get("env_step")
        rest = {k: v for k, v in values.items() if k not in ("learner_step", "env_step")}
        self._monitor.scalars(
            rest,
            learner_step=None if ls is None else int(ls),
            env_step=None if es is None else int(es),
            scope=self._scope,
        )

    def close(self) -> None:
        """Nothing to release; the Monitor is closed by its owner."""


_CLOCKS = ("learner_step", "env_step")


def format_number(value: float) -> str:
    """Three significant digits with k/M/G suffixes: 12345 -> '12.3k', 0.01 -> '0.01'.

    Integral values below 1000 print without decimals, because counters
    ('steps 200') read badly as '200.0'.
    """
    if isinstance(value, bool):
        return str(int(value))
    v = float(value)
    if math.isnan(v) or math.isinf(v):
        return str(v)
    a = float(f"{abs(v):.3g}")  # round first, so 999_999 -> 1.00M, not 1e+03k
    for limit, suffix in ((1e9, "G"), (1e6, "M"), (1e3, "k")):
        if a >= limit:
            return f"{math.copysign(a, v) / limit:.3g}{suffix}"
    if v == int(v):
        return str(int(v))
    return f"{v:.3g}"


def render_status_line(label: str, values: Mapping[str, float], *, keys: Sequence[str] | None = None) -> str:
    """One compact line: the clocks first, then each metric under its last path component.

    ``{"loss/q": 0.53}`` shows as ``q 0.53``: the full namespace is in rerun,
    and a terminal line has to fit 120 columns.
    """
    clock_part = [f"{k} {format_number(values[k])}" for k in _CLOCKS if k in values]
    names = [k for k in (keys if keys is not None else values) if k in values and k not in _CLOCKS]
    metric_part = [f"{k.rsplit('/', 1)[-1]} {format_number(values[k])}" for k in names]
    return " | ".join([label, *clock_part, *metric_part])


SUMMARY_COLUMNS: tuple[tuple[str, str, str], ...] = (
    # (key in the per-task dict, column title, format)
    ("score", "score", "{:.3f}"),
    ("success_rate", "success", "{:.0%}"),
    ("collision_rate", "collisions", "{:.0%}"),
    ("time_s", "time [s]", "{:.1f}"),
)
"""The final table's columns. Per task: mean score S, success and collision
rates over its episodes, and mean time to goal of the successful episodes."""


def render_summary_table(results: Mapping[str, Mapping[str, float]], *, title: str | None = None) -> str:
    """The end-of-run table: one row per task, then the mean over tasks.

    :param results: ``{task: {"score": .., "success_rate": .., "collision_rate": .., "time_s": ..}}``;
        a missing or NaN value prints as ``-`` and is left out of the mean.
    :param title: an optional first line, e.g. the run id and learner step.

    >>> print(render_summary_table({"env1/a": {"score": 0.5, "success_rate": 0.75,
    ...                                         "collision_rate": 0.25, "time_s": 12.0}}))
    task    score  success  collisions  time [s]
    ------  -----  -------  ----------  --------
    env1/a  0.500      75%         25%      12.0
    ------  -----  -------  ----------  --------
    mean    0.500      75%         25%      12.0
    """
    header = ["task", *(title_ for _, title_, _ in SUMMARY_COLUMNS)]
    rows: list[list[str]] = []
    columns: list[list[float]] = [[] for _ in SUMMARY_COLUMNS]
    for task, metrics in results.items():
        row = [task]
        for i, (key, _, fmt) in enumerate(SUMMARY_COLUMNS):
            value = metrics.get(key)
            if value is None or math.isnan(value):
                row.append("-")
            else:
                row.append(fmt.format(value))
                columns[i].append(float(value))
        rows.append(row)
    mean_row = ["mean"]
    for (_, _, fmt), col in zip(SUMMARY_COLUMNS, columns):
        mean_row.append(fmt.format(sum(col) / len(col)) if col else "-")

    widths = [max(len(r[i]) for r in [header, *rows, mean_row]) for i in range(len(header))]

    def line(cells: Sequence[str]) -> str:
        first = cells[0].ljust(widths[0])
        rest = [c.rjust(w) for c, w in zip(cells[1:], widths[1:])]
        return "  ".join([first, *rest]).rstrip()

    rule = line(["-" * w for w in widths])
    out = io.StringIO()
    if title:
        out.write(title + "\n")
    out.write("\n".join([line(header), rule, *(line(r) for r in rows), rule, line(mean_row)]))
    return out.getvalue()
