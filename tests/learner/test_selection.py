"""Model selection and the reported figures (learner/selection.py), on hand-made histories."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from scenaug.common.config.sections import Config
from scenaug.common.monitor.eval_csv import eval_row
from scenaug.learner.selection import (
    EvalPoint,
    append_eval_record,
    best_index,
    eval_points,
    eval_record,
    policy_checkpoint,
    read_eval_log,
    summarize,
    summary_lines,
    write_summary,
)

# Test means rise to a peak at step 4000 and fall; validation peaks at 6000.
POINTS = [
    EvalPoint(2000, -1.0, -0.9),
    EvalPoint(4000, 0.8, 0.1),
    EvalPoint(6000, 0.2, 0.6),
    EvalPoint(8000, -0.2, 0.6),  # ties the validation best: the earlier one stays
    EvalPoint(10000, 0.0, 0.3),
    EvalPoint(12000, 0.4, 0.2),
]


def test_best_is_the_highest_validation_mean_never_the_test_mean() -> None:
    assert best_index(POINTS) == 2  # test alone would pick index 1 (0.8)
    with pytest.raises(ValueError):
        best_index([])


def test_summary_reports_final_and_last_five_test_means() -> None:
    s = summarize(POINTS)
    assert s.evaluations == 6 and s.final_env_steps == 12000
    assert s.final_test_mean == 0.4 and s.final_validation_mean == 0.2
    assert s.last5_test_mean == pytest.approx(np.mean([0.8, 0.2, -0.2, 0.0, 0.4]))
    assert (s.best_validation_mean, s.best_validation_env_steps, s.best_validation_test_mean) == (0.6, 6000, 0.2)
    short = summarize(POINTS[:2])  # fewer than 5 evaluations: the mean of those there are
    assert short.last5_test_mean == pytest.approx(-0.1)
    assert "last 2 evaluations: -0.100" in summary_lines(short)


def test_no_figure_is_a_maximum_over_test_scores() -> None:
    s = summarize(POINTS)
    assert max(p.test_mean for p in POINTS) not in (s.final_test_mean, s.last5_test_mean, s.best_validation_test_mean)
    assert "best on test" not in summary_lines(s)


def test_summary_json_holds_the_figures_the_study_tools_read(tmp_path: Path) -> None:
    path = tmp_path / "summary.json"
    assert write_summary(path, summarize(POINTS))
    data = json.loads(path.read_text())
    for key in ("final_test_mean", "last5_test_mean", "final_validation_mean", "best_validation_mean",
                "best_validation_env_steps"):  # fmt: skip
        assert key in data, key
    assert data["best_validation_env_steps"] == 6000


def test_eval_log_reader_skips_only_a_torn_last_line(tmp_path: Path) -> None:
    log = tmp_path / "eval.jsonl"
    assert read_eval_log(log) == []
    log.write_text('{"env_steps": 1}\n{"env_steps": 2}\n{"env_st')
    assert read_eval_log(log) == [{"env_steps": 1}, {"env_steps": 2}]
    log.write_text('{"env_steps": 1}\nnot json\n{"env_steps": 2}\n')
    with pytest.raises(ValueError, match="line 2"):
        read_eval_log(log)


def test_policy_checkpoint_records_what_chose_it() -> None:
    state = policy_checkpoint(
        Config(), {"w": np.ones(2, np.float32)}, policy_version=3, env_steps=600,
        validation_scores={"val/00": 0.5, "val/01": -1.0}, test_scores={"env1/task1": 1.0, "env1/task2": 0.0},
        learner_updates=40,
    )  # fmt: skip
    assert state["kind"] == "scenaug-policy" and state["selected_on"] == "validation"
    assert state["validation_mean"] == -0.25 and state["mean_score"] == 0.5
    assert state["learner_updates"] == 40 and state["config"]["validation"]["tasks"] == 16


def test_one_eval_record_schema_and_old_learner_records_still_read(tmp_path: Path) -> None:
    """Every trainer writes eval.jsonl through eval_record; a learner service's run written
    before the one schema (``mean_score``, ``learner_updates``) still gives its points."""
    log = tmp_path / "eval.jsonl"
    new = eval_record(env_steps=200, updates=20, policy_version=3, mean=0.5, scores={"a": 0.5},
                      validation=0.25, validation_scores={"v": 0.25})  # fmt: skip
    old = {"policy_version": 1, "learner_updates": 10, "env_steps": 100, "mean_score": -0.5,
           "scores": {"a": -0.5}, "validation": 0.75, "validation_scores": {"v": 0.75}}  # fmt: skip
    untrained = {**old, "learner_updates": 0}
    log.write_text(json.dumps(untrained) + "\n" + json.dumps(old) + "\n")
    append_eval_record(log, new)
    records = read_eval_log(log)
    assert set(records[-1]) == {"env_steps", "updates", "policy_version", "mean", "scores", "validation",
                                "validation_scores"}  # fmt: skip
    assert eval_points(records) == [EvalPoint(100, -0.5, 0.75), EvalPoint(200, 0.5, 0.25)]
    assert [eval_row(r)["learner_step"] for r in records] == [0, 10, 20]
    assert [eval_row(r)["evaluator/score/mean"] for r in records] == [-0.5, -0.5, 0.5]
