"""DDPG_SG through the distributed runtime: learner, actor and evaluator in one process.

As tests/integration/test_smoke.py, with the ddpg_sg preset: prioritized replay
on the learner, the guided agent on the actor (its rows carry the controllers
the switch picked), the switch trained on the episodes the actor finishes, and
the schedule position travelling with the weights.
"""

from __future__ import annotations

from pathlib import Path

from scenaug.common.algorithms.ddpg_sg.acting import DDPGSGAgent
from scenaug.common.config.sections import load_config
from scenaug.common.runs import RunPaths
from scenaug.learner.replay.prioritized import PrioritizedReplay

from .conftest import free_port, loopback
from .in_process import InProcessFleet

BUDGET = 400


def test_ddpg_sg_learner_actor_and_evaluator_in_one_process(tmp_path: Path) -> None:
    endpoint = loopback(free_port())
    cfg = load_config("ddpg_sg", [
        "replay.min_size=64", "limiter.tolerance=100", f"train.steps={BUDGET}", "env.max_steps=40",
        "train.eval_interval=200", "env.eval_max_steps=50", "runtime.publish_every_updates=20",
        "network.hidden_units=32", f'runtime.connect="{endpoint}"', f'runtime.listen="{endpoint}"',
    ])  # fmt: skip
    paths = RunPaths(tmp_path, "smoke")
    with InProcessFleet(cfg, paths, endpoint) as fleet:
        fleet.run(timeout_s=120)
    fleet.assert_all_succeeded()
    learner, (actor,), evaluator = fleet.learner, fleet.actors, fleet.evaluator
    assert evaluator is not None
    assert isinstance(learner.replay, PrioritizedReplay)
    assert learner.ingest.inserted == actor.sink.sent >= BUDGET
    assert learner.ingest.rejections.total == 0 and learner.algo.updates > 0
    state = learner.algo.state_dict()
    assert state["env_steps"] == learner.ingest.inserted and state["switch_updates"] > 0
    steps = actor.rollout.controller_steps
    assert (steps > 0).all(), steps  # policy, PID and OA all acted (switching is forced before 70k steps)
    assert isinstance(actor.agent, DDPGSGAgent) and actor.agent.env_steps > 0  # T arrived with the weights
    assert evaluator.evaluated, "the evaluator scored nothing"
