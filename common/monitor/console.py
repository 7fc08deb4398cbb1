"""What people without a viewer see: the end-of-run summary table.

The renderer is a pure function of plain dicts, so the numbers of a headless
training box print the same as in rerun and test without a terminal. This
module never imports ``rerun``.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence

__all__ = ["SUMMARY_COLUMNS", "render_summary_table"]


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
