"""Model selection on the validation suite, and the figures a run reports.

Both trainers (the serial one and the learner service) keep ``best.pt`` by
the same rule and report the same figures, so that their runs compare:

* ``best.pt`` holds the policy of the evaluation with the highest
  *validation* mean S (the first of equals); the test tasks never choose.
* The reported test figures are the final policy's mean S and the mean of
  the last :data:`LAST_K` evaluations' test means, never a maximum over
  evaluations, which would select on the test tasks.

    record = eval_record(env_steps=..., updates=..., policy_version=..., mean=..., scores=...,
                         validation=..., validation_scores=...)
    append_eval_record(paths.eval_log, record)        # the one writer of eval.jsonl
    points = eval_points(read_eval_log(paths.eval_log))   # one EvalPoint per trained evaluation
    summary = summarize(points)
    write_summary(paths.root / "summary.json", summary)
    print(summary_lines(summary))
"""

from __future__ import annotations

import json
import logging
import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from scenaug.common.checkpoint import save_checkpoint
from scenaug.common.config.sections import Config, to_dict
from scenaug.common.eval_gate import is_trained
from scenaug.common.monitor.eval_csv import write_eval_csv
from scenaug.common.runs import RunPaths, describe_os_error, write_text_safely

log = logging.getLogger("scenaug.learner")

LAST_K = 5
"""The reported mean covers this many final evaluations: one evaluation of 8
tasks is noisy, and averaging the last few is the figure that does not select."""
SUMMARY_FILE = "summary.json"


class EvalPoint(NamedTuple):
    """One evaluation as selection and reporting see it."""

    env_steps: int
    test_mean: float
    """Mean S over the 8 test tasks."""
    validation_mean: float
    """Mean S over the validation suite (the selection score)."""


class RunSummary(NamedTuple):
    """The figures a run reports (``summary.json``); means of S."""

    evaluations: int
    final_env_steps: int
    final_test_mean: float
    """The final policy on the 8 test tasks."""
    last5_test_mean: float
    """Mean of the last LAST_K evaluations' test means (fewer if fewer were run)."""
    final_validation_mean: float
    best_validation_mean: float
    """The best.pt policy's validation mean."""
    best_validation_env_steps: int
    best_validation_test_mean: float
    """The best.pt policy's test mean: chosen without looking at it, so an honest figure."""


def best_index(points: Sequence[EvalPoint]) -> int:
    """The evaluation best.pt holds: highest validation mean, the earliest of equals."""
    if not points:
        raise ValueError("no evaluations to select from")
    return max(range(len(points)), key=lambda i: (points[i].validation_mean, -i))


def summarize(points: Sequence[EvalPoint]) -> RunSummary:
    """The reported figures of a run's evaluations, in the order they were made."""
    if not points:
        raise ValueError("no evaluations to summarize")
    final, best = points[-1], points[best_index(points)]
    return RunSummary(
        evaluations=len(points),
        final_env_steps=final.env_steps,
        final_test_mean=final.test_mean,
        last5_test_mean=float(np.mean([p.test_mean for p in points[-LAST_K:]])),
        final_validation_mean=final.validation_mean,
        best_validation_mean=best.validation_mean,
        best_validation_env_steps=best.env_steps,
        best_validation_test_mean=best.test_mean,
    )


def summary_lines(summary: RunSummary) -> str:
    """The run's reported figures as console lines (under the final table)."""
    k = min(LAST_K, summary.evaluations)
    return "\n".join([
        f"final policy ({summary.final_env_steps} env steps): test S {summary.final_test_mean:+.3f}, "
        f"validation S {summary.final_validation_mean:+.3f}",
        f"mean test S of the last {k} evaluations: {summary.last5_test_mean:+.3f}",
        f"best.pt (chosen on validation): validation S {summary.best_validation_mean:+.3f} at "
        f"{summary.best_validation_env_steps} env steps, test S {summary.best_validation_test_mean:+.3f}",
    ])  # fmt: skip


def write_summary(path: Path, summary: RunSummary) -> bool:
    """``runs/<run>/summary.json`` for the study tooling; a failed write is one log line."""
    return write_text_safely(path, json.dumps(summary._asdict(), indent=1, sort_keys=True), "the run summary")


def read_eval_log(path: Path) -> list[dict[str, Any]]:
    """The records of ``eval.jsonl`` (none if it is missing); a torn last line
    (a crash mid-append) is skipped, any other bad line raises ValueError."""
    if not path.is_file():
        return []
    lines = path.read_text().splitlines()
    records: list[dict[str, Any]] = []
    for i, line in enumerate(lines):
        try:
            records.append(json.loads(line))
        except json.JSONDecodeError as exc:
            if i == len(lines) - 1:
                break
            raise ValueError(f"{path}: line {i + 1} is not JSON: {exc}") from exc
    return records


def eval_record(
    *,
    env_steps: int,
    updates: int,
    policy_version: int,
    mean: float,
    scores: Mapping[str, float],
    validation: float,
    validation_scores: Mapping[str, float],
    **details: object,
) -> dict[str, object]:
    """One ``eval.jsonl`` record, the same from every trainer (the one schema).

    ``updates`` are the learner's updates when the policy was taken, ``mean`` and
    ``scores`` the test tasks' S, ``validation`` and ``validation_scores`` the
    validation suite's; ``details`` are a trainer's extras (the serial trainers'
    ``suite``, ``outcomes``, ``steps``, ``path_m`` and ``wall_s``, the learner's
    ``learner_generation``)."""
    return {
        "env_steps": env_steps, "updates": updates, "policy_version": policy_version, "mean": mean,
        "scores": dict(scores), "validation": validation, "validation_scores": dict(validation_scores), **details,
    }  # fmt: skip


def append_eval_record(path: Path, record: Mapping[str, object]) -> None:
    """Add ``record`` as a line of ``eval.jsonl``; a full disk costs the line (one error line), not the run."""
    try:
        with path.open("a") as f:
            f.write(json.dumps(record) + "\n")
    except OSError as exc:
        log.error("could not append to %s: %s", path, describe_os_error(exc))


OLD_LEARNER_KEYS = {"mean": "mean_score", "updates": "learner_updates"}
"""The keys a learner service wrote before issue 24 gave eval.jsonl one schema; read, never written."""


def record_value(record: Mapping[str, object], key: str) -> object:
    """``record[key]``, or the old learner key it replaced (a run written before the one schema)."""
    if key in record or key not in OLD_LEARNER_KEYS:
        return record.get(key)
    return record.get(OLD_LEARNER_KEYS[key])


def eval_points(records: Sequence[Mapping[str, object]]) -> list[EvalPoint]:
    """eval.jsonl records as selection sees them. Records without a validation score
    (from before it existed) take no part, nor do scores of an untrained policy
    (0 updates: older runs evaluated during the PID warm-up)."""
    return [EvalPoint(int(record_number(r, "env_steps")), record_number(r, "mean"), record_number(r, "validation"))
            for r in records if "validation" in r and is_trained(int(record_number(r, "updates", 1)))]  # fmt: skip


def record_number(record: Mapping[str, object], key: str, default: float | None = None) -> float:
    """A number of an eval.jsonl record (:func:`record_value`); ``default`` if it has none."""
    value = record_value(record, key)
    if value is None and default is not None:
        return default
    assert isinstance(value, (int, float)), f"eval record {key}: {value!r}"  # we wrote it
    return float(value)


def save_policy_file(path: Path, state: dict[str, object], what: str) -> bool:
    """Write one policy file (best.pt, a snapshot); a full disk costs that file (one error line), not the run."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        save_checkpoint(path, state)
    except OSError as exc:
        log.error("%s %s failed: %s", what, path, describe_os_error(exc))
        return False
    return True


def policy_checkpoint(
    cfg: Config,
    policy: Mapping[str, np.ndarray],
    *,
    policy_version: int,
    env_steps: int,
    validation_scores: Mapping[str, float],
    test_scores: Mapping[str, float],
    **extra: object,
) -> dict[str, object]:
    """The ``best.pt`` state (kind "scenaug-policy"), the same from either trainer.

    ``validation_mean`` is what chose it; ``mean_score`` and ``scores`` are the
    test tasks', kept for ``scenaug eval`` and people, never compared.
    """
    validation_mean = float(np.mean(list(validation_scores.values())))
    test_mean = float(np.mean(list(test_scores.values())))
    assert math.isfinite(validation_mean) and math.isfinite(test_mean), "scores are checked finite upstream"
    return {
        "kind": "scenaug-policy",
        "policy": {k: np.array(v) for k, v in policy.items()},
        "policy_version": policy_version,
        "env_steps": env_steps,
        "selected_on": "validation",
        "validation_mean": validation_mean,
        "validation_scores": dict(validation_scores),
        "mean_score": test_mean,
        "scores": dict(test_scores),
        "config": to_dict(cfg),
        **extra,
    }


class Selection:
    """best.pt chosen on validation and the run's eval files, the same for every trainer
    (deploy/train/evaluation.py and learner/evaluations.py build on it)::

        sel.log(evals, record)                    # eval.jsonl, and eval.csv of the whole history
        sel.keep_best(validation_mean, state)     # best.pt if it beats best_validation (so the first of equals)
        sel.write_summary(evals)                  # summary.json; None before any trained evaluation
    """

    def __init__(self, paths: RunPaths) -> None:
        self.paths = paths
        self.best_validation = -float("inf")

    def log(self, records: list[dict[str, object]], record: dict[str, object]) -> None:
        """Add ``record`` to the run's history: ``records``, a line of eval.jsonl and the
        rewritten eval.csv. A full disk costs the log line (said once), not the run."""
        records.append(record)
        append_eval_record(self.paths.eval_log, record)
        write_eval_csv(self.paths.root, records)

    def keep_best(self, validation_mean: float, state: Callable[[], dict[str, object] | None]) -> bool:
        """Write ``state()`` (:func:`policy_checkpoint`) as best.pt if ``validation_mean`` beats
        the best so far; whether it did. ``state`` is called only then; it returns None when the
        policy is no longer at hand (it says why). A full disk costs best.pt, not the run."""
        if validation_mean <= self.best_validation or (policy := state()) is None:
            return False
        if not save_policy_file(self.paths.best_checkpoint, policy, "best checkpoint"):
            return False
        self.best_validation = validation_mean
        return True

    def write_summary(self, records: Sequence[Mapping[str, object]]) -> RunSummary | None:
        """``summary.json`` from the run's eval history (None, and no file, before any trained evaluation)."""
        if not (points := eval_points(records)):
            return None
        summary = summarize(points)
        write_summary(self.paths.root / SUMMARY_FILE, summary)
        return summary
