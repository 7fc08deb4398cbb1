"""Learner, actor and evaluator wired together in one process, in seconds.

Three threads, three real zenoh sessions on loopback (the learner's is the
router), no subprocess: a wiring error (a key, a message field, a credit rule)
shows here before the multi-process tests spend a minute starting children.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from scenaug.common.config.sections import load_config
from scenaug.common.runs import RunPaths
from scenaug.common.checkpoint import load_checkpoint

from .conftest import free_port, loopback
from .in_process import InProcessFleet

BUDGET = 600


def test_learner_actor_and_evaluator_in_one_process(tmp_path: Path) -> None:
    endpoint = loopback(free_port())
    cfg = load_config("sac_saug", [
        "warmup.pid_episodes=2", "replay.min_size=64", "limiter.tolerance=100", f"train.steps={BUDGET}",
        "train.eval_interval=300", "env.eval_max_steps=50", "runtime.publish_every_updates=20",
        f'runtime.connect="{endpoint}"', f'runtime.listen="{endpoint}"',
    ])  # fmt: skip
    paths = RunPaths(tmp_path, "smoke")
    with InProcessFleet(cfg, paths, endpoint) as fleet:
        fleet.run(timeout_s=120)
    fleet.assert_all_succeeded()
    learner, (actor,), evaluator = fleet.learner, fleet.actors, fleet.evaluator
    assert evaluator is not None
    assert learner.ingest.inserted == actor.sink.sent >= BUDGET
    assert learner.ingest.rejections.total == 0 and learner.algo.updates > 0
    assert evaluator.evaluated, "the evaluator scored nothing"
    assert evaluator.evaluated[-1].policy_version == learner.policy_version  # the final weights were scored
    # Model selection on the validation suite: every result carries it, best.pt holds the best of them.
    ours = [r for r in evaluator.evaluated if r.learner_generation == learner.generation]
    assert all(len(r.validation_names) == cfg.validation.tasks for r in ours)
    best = load_checkpoint(paths.best_checkpoint)
    assert best["selected_on"] == "validation"
    assert best["validation_mean"] == pytest.approx(max(r.validation_mean for r in ours))
    assert learner.evals.best_validation == pytest.approx(best["validation_mean"])
    records = [json.loads(line) for line in paths.eval_log.read_text().splitlines()]
    summary = json.loads((paths.root / "summary.json").read_text())
    assert summary["evaluations"] == len(records) and summary["final_test_mean"] == records[-1]["mean"]
    assert records[-1]["validation"] == summary["final_validation_mean"]
