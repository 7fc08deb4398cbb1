"""DDPG_SG through the distributed runtime: learner, actor and evaluator in one process.

As tests/integration/test_smoke.py, with the ddpg_sg preset: prioritized replay
on the learner, the guided agent on the actor (its rows carry the controllers
the switch picked), the switch trained on the episodes the actor finishes, and
the schedule position travelling with the weights.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path

from scenaug.actors.ddpg_sg import DDPGSGAgent
from scenaug.actors.evaluator_service import EvaluatorService
from scenaug.actors.service import ActorService
from scenaug.common.config import load_config
from scenaug.common.lifecycle import Status
from scenaug.common.runs import RunPaths
from scenaug.common.transport.zenoh import ZenohTransport
from scenaug.learner.prioritized import PrioritizedReplay
from scenaug.learner.service import LearnerService

from .conftest import free_port, loopback

BUDGET = 400


def test_ddpg_sg_learner_actor_and_evaluator_in_one_process(tmp_path: Path) -> None:
    endpoint = loopback(free_port())
    cfg = load_config("ddpg_sg", [
        "replay.min_size=64", "limiter.tolerance=100", f"train.steps={BUDGET}", "env.max_steps=40",
        "train.eval_interval=200", "env.eval_max_steps=50", "runtime.publish_every_updates=20",
        "network.hidden_units=32", f'runtime.connect="{endpoint}"', f'runtime.listen="{endpoint}"',
    ])  # fmt: skip
    paths = RunPaths(tmp_path, "smoke")
    stop = threading.Event()
    results: dict[str, Status | BaseException] = {}

    def role(name: str, body: Callable[[], Status]) -> threading.Thread:
        def target() -> None:
            try:
                results[name] = body()
            except BaseException as exc:  # reported by the assertion below
                results[name] = exc
                stop.set()

        thread = threading.Thread(target=target, name=name, daemon=True)
        thread.start()
        return thread

    with (
        ZenohTransport.open("router", [endpoint]) as router,
        ZenohTransport.open("client", connect=[endpoint], connect_timeout_s=10) as actor_session,
        ZenohTransport.open("client", connect=[endpoint], connect_timeout_s=10) as eval_session,
    ):
        learner = LearnerService(cfg, paths, router, resume=False)
        actor = ActorService(cfg, "smoke", "a0", actor_session, summary_dir=paths.root / "actors")
        evaluator = EvaluatorService(cfg, "smoke", eval_session)
        threads = [
            role("evaluator", lambda: evaluator.run(stop)),
            role("actor", lambda: actor.run(stop)),
            role("learner", lambda: learner.run(stop)),
        ]
        threads[2].join(timeout=120)
        stop.set()
        for thread in threads:
            thread.join(timeout=10)
    assert results == {"learner": Status.SUCCESS, "actor": Status.SUCCESS, "evaluator": Status.SUCCESS}, results
    assert isinstance(learner.replay, PrioritizedReplay)
    assert learner.ingest.inserted == actor.sink.sent >= BUDGET
    assert learner.ingest.rejections.total == 0 and learner.algo.updates > 0
    state = learner.algo.state_dict()
    assert state["env_steps"] == learner.ingest.inserted and state["switch_updates"] > 0
    steps = actor.rollout.controller_steps
    assert (steps > 0).all(), steps  # policy, PID and OA all acted (switching is forced before 70k steps)
    assert isinstance(actor.agent, DDPGSGAgent) and actor.agent.env_steps > 0  # T arrived with the weights
    assert evaluator.evaluated, "the evaluator scored nothing"
