"""``runs/<run>/eval.csv``: one row per evaluation, beside ``eval.jsonl``, for spreadsheets and plots.

``eval.jsonl`` stays the record the trainers resume from; this table is
rewritten from all of its records after each evaluation (atomic), so the two
always agree, a resumed run included. The columns carry the names the values
have in rerun (:meth:`~scenaug.common.monitor.recording.Monitor.eval_result`):

    env_step,learner_step,policy_version,evaluator/score/mean,evaluator/validation/mean,evaluator/score/env1/task1,...

Every trainer writes eval.jsonl in one schema (``updates``, ``mean``,
``policy_version``: :func:`scenaug.learner.selection.eval_record`). A learner service
of before issue 24 wrote ``learner_updates`` and ``mean_score`` instead, and a serial
run no ``policy_version``: :func:`eval_row` still reads those runs' records, and a
column a record lacks is empty.

    write_eval_csv(paths.root, records)      # records: every eval.jsonl record, oldest first
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from pathlib import Path

from scenaug.common.runs import write_text_safely

EVAL_CSV_FILE = "eval.csv"
SCORE = "evaluator/score/"
TEST_MEAN = "evaluator/score/mean"
VALIDATION_MEAN = "evaluator/validation/mean"
FIXED_COLUMNS = ("env_step", "learner_step", "policy_version", TEST_MEAN, VALIDATION_MEAN)

Record = Mapping[str, object]


def _first(record: Record, *keys: str) -> object:
    return next((record[k] for k in keys if k in record), None)


def eval_row(record: Record) -> dict[str, float | int | None]:
    """One eval.jsonl record by column name (old learner keys read too: the module docstring).

    >>> row = eval_row({"env_steps": 40, "updates": 7, "mean": 0.5, "validation": 0.25, "scores": {"env1/task1": 0.5}})
    >>> row["learner_step"], row["evaluator/score/mean"], row["evaluator/score/env1/task1"], row["policy_version"]
    (7, 0.5, 0.5, None)
    """
    scores = record.get("scores")
    row: dict[str, float | int | None] = {
        "env_step": _number(record.get("env_steps")),
        "learner_step": _number(_first(record, "updates", "learner_updates")),
        "policy_version": _number(record.get("policy_version")),
        TEST_MEAN: _number(_first(record, "mean", "mean_score")),
        VALIDATION_MEAN: _number(record.get("validation")),
    }
    for task, score in (scores.items() if isinstance(scores, Mapping) else ()):
        row[SCORE + str(task)] = _number(score)
    return row


def _number(value: object) -> float | int | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return value


def eval_csv_text(records: Sequence[Record]) -> str:
    """The table of ``records``: fixed columns, then every task's score in order of first appearance."""
    rows = [eval_row(r) for r in records]
    tasks = dict.fromkeys(c for row in rows for c in row if c not in FIXED_COLUMNS)
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\n")
    columns = [*FIXED_COLUMNS, *tasks]
    writer.writerow(columns)
    writer.writerows([_cell(row.get(c)) for c in columns] for row in rows)
    return out.getvalue()


def _cell(value: float | int | None) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return ""
    return repr(value) if isinstance(value, float) else str(value)


def write_eval_csv(run_root: Path, records: Sequence[Record]) -> bool:
    """Rewrite ``runs/<run>/eval.csv`` from ``records``; a failed write is one log line (False)."""
    return write_text_safely(run_root / EVAL_CSV_FILE, eval_csv_text(records), "the evaluation table")
