"""The distributed runtime scores no untrained policy (common/eval_gate.py): a run that
ends in the PID warm-up has the evaluator score nothing, and the learner records nothing."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

from scenaug.actors.evaluation.evaluator import EvaluatorService
from scenaug.common.config.sections import load_config
from scenaug.common.eval_gate import WARMUP_NOTICE
from scenaug.common.runs import RunPaths

from .conftest import free_port, loopback
from .in_process import InProcessFleet


def _weights(version: int, updates: int) -> Any:
    return SimpleNamespace(version=version, learner_updates=updates, env_steps=300)


def test_evaluator_scores_only_fresh_trained_weights(capsys: pytest.CaptureFixture[str]) -> None:
    evaluator = EvaluatorService.__new__(EvaluatorService)  # the decision needs no session
    evaluator._warmup_notice_said = False
    assert not evaluator.worth_scoring(_weights(-1, 0), fresh=True)  # nothing published yet
    assert not evaluator.worth_scoring(_weights(0, 0), fresh=True)  # the PID warm-up: untrained
    assert not evaluator.worth_scoring(_weights(0, 0), fresh=True)
    assert not evaluator.worth_scoring(_weights(3, 40), fresh=False)  # scored already
    assert evaluator.worth_scoring(_weights(3, 40), fresh=True)
    assert capsys.readouterr().out.count(WARMUP_NOTICE) == 1


def test_run_ending_in_warmup_is_not_evaluated(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """Before: the evaluator scored the final (untrained) weights and the learner logged them as a result."""
    endpoint = loopback(free_port())
    cfg = load_config("sac_saug", [
        "warmup.pid_episodes=50", "replay.min_size=64", "limiter.tolerance=100", "train.steps=300",
        "train.eval_interval=100", "env.eval_max_steps=50", f'runtime.connect="{endpoint}"',
        f'runtime.listen="{endpoint}"',
    ])  # fmt: skip
    paths = RunPaths(tmp_path, "warm")
    with InProcessFleet(cfg, paths, endpoint) as fleet:
        fleet.run(timeout_s=120)
    fleet.assert_all_succeeded()
    learner, evaluator = fleet.learner, fleet.evaluator
    assert evaluator is not None
    assert learner.algo.updates == 0 and learner.warmup()
    assert evaluator.evaluated == []
    assert not paths.eval_log.exists() and not (paths.root / "summary.json").exists()
    assert capsys.readouterr().out.count(WARMUP_NOTICE) == 1
