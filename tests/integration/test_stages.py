"""SAC_PreT in the distributed runtime: the learner owns the stage, the actors follow it.

Learner and two actors in one process over real zenoh on loopback (as in
test_smoke.py), with a tiny ``pretrain.steps``: the learner switches once,
keeping or emptying its replay per ``pretrain.keep_replay``, its Control moves
both actors onto Env1, and a learner resumed from the final checkpoint is in
stage 2 without switching again.
"""

from __future__ import annotations

import logging
import subprocess
from pathlib import Path

import pytest

from scenaug.common.config.sections import load_config
from scenaug.common.runs import RunPaths
from scenaug.learner.summary import learner_stats

from .conftest import CLI, free_port, loopback, read_json
from .in_process import InProcessFleet

PRETRAIN = 300
BUDGET = 900


@pytest.mark.parametrize("keep", [True, False])
def test_actors_move_to_the_stage_two_map_after_the_learners_switch(
    keep: bool, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    endpoint = loopback(free_port())
    cfg = load_config("sac_pret", [
        f"pretrain.steps={PRETRAIN}", f"pretrain.keep_replay={str(keep).lower()}", f"train.steps={BUDGET}", "warmup.pid_episodes=2", "replay.min_size=64",
        "limiter.tolerance=100", "env.max_steps=60", "env.scale_max_steps_with_rho=false",
        "runtime.publish_every_updates=20", f'runtime.connect="{endpoint}"', f'runtime.listen="{endpoint}"',
    ])  # fmt: skip
    paths = RunPaths(tmp_path, "pret")
    with caplog.at_level(logging.INFO, "scenaug"), InProcessFleet(cfg, paths, endpoint, ("a0", "a1"), evaluator=False) as fleet:
        fleet.run(timeout_s=120)
        resumed = fleet.learner_again()
    fleet.assert_all_succeeded()
    learner, actors = fleet.learner, fleet.actors
    assert learner.ingest.inserted >= BUDGET and learner.ingest.rejections.total == 0
    # One switch, logged once, at the first drain that took the learner past PRETRAIN.
    assert learner.stages.switches == 1 and learner.stages.current.index == 1
    switches = [r.getMessage() for r in caplog.records if r.name == "scenaug.stages"]
    assert len(switches) == 1 and switches[0].startswith("stage 2/2 (main, env1) at ")
    switched_at = learner.stages.switched_at
    assert switched_at >= PRETRAIN
    if keep:  # Env4's transitions stay
        assert len(learner.replay) == learner.ingest.inserted
    else:  # emptied at the switch; what came after it (late Env4 steps included) is kept, and trained on
        assert len(learner.replay) == learner.ingest.inserted - switched_at
        assert learner.limiter.started and learner.algo.updates > 0
    # Every actor took its first transitions on Env4 and moved to Env1 once the learner said so;
    # nothing is lost at the switch: what they took on Env4 after it was still accepted.
    on_env4 = 0
    for actor in actors:
        summary = read_json(paths.root / "actors" / f"{actor.actor_id}-{actor.incarnation}.json")
        assert summary["stage"] == 1 and actor.envs.map_spec.name == "env1"
        steps = summary["env_steps_by_map"]
        assert set(steps) == {"env4", "env1"} and steps["env1"] > 0, steps
        on_env4 += steps["env4"]
    assert on_env4 >= PRETRAIN
    assert sum(a.sent for a in actors) == learner.ingest.inserted
    # A resumed learner recomputes its stage from its counters: stage 2, no second switch;
    # its replay, rebuilt from the replay log, is the one the learner ended with (emptied or not).
    assert resumed.stages.current.index == 1 and resumed.stages.switches == 0
    assert len(resumed.replay) == len(learner.replay) and resumed.ingest.inserted == learner.ingest.inserted
    assert learner_stats(resumed)["learner/stage"] == 1


def test_scenaug_launch_runs_the_pretraining_stage(tmp_path: Path) -> None:
    """The real command: `scenaug launch --config sac_pret` used to skip pre-training (the
    actors trained on Env1 from the start, with no warning); now they start on Env4."""
    argv = [*CLI, "launch", "--actors", "1", "--no-evaluator", "--config", "sac_pret", "--steps", "900",
            "--set", f"pretrain.steps={PRETRAIN}", "--set", "warmup.pid_episodes=2", "--set", "replay.min_size=64",
            "--set", "limiter.tolerance=100", "--set", "env.max_steps=60", "--listen", loopback(free_port()),
            "--run-dir", str(tmp_path), "--run-id", "launched", "--quiet"]  # fmt: skip
    done = subprocess.run(argv, capture_output=True, text=True, timeout=240, cwd=tmp_path)
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-2000:]
    (summary_path,) = (tmp_path / "launched" / "actors").glob("actor-0-*.json")
    summary = read_json(summary_path)
    assert summary["stage"] == 1 and summary["env_steps_by_map"]["env4"] >= PRETRAIN
    assert summary["env_steps_by_map"]["env1"] > 0
    assert "stage 2/2 (main, env1)" in (tmp_path / "launched" / "logs" / "learner.log").read_text()
