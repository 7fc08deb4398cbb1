"""SAC_PreT in the distributed runtime: the learner owns the stage, the actors follow it.

Learner and two actors in one process over real zenoh on loopback (as in
test_smoke.py), with a tiny ``pretrain.steps``: the learner switches once,
keeping or emptying its replay per ``pretrain.keep_replay``, its Control moves
both actors onto Env1, and a learner resumed from the final checkpoint is in
stage 2 without switching again.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable
from pathlib import Path

import pytest

from scenaug.actors.service import ActorService
from scenaug.common.config import load_config
from scenaug.common.lifecycle import Status
from scenaug.common.runs import RunPaths
from scenaug.common.transport.zenoh import ZenohTransport
from scenaug.learner.service import LearnerService

from .conftest import free_port, loopback, read_json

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
        caplog.at_level(logging.INFO, "scenaug"),
        ZenohTransport.open("router", [endpoint]) as router,
        ZenohTransport.open("client", connect=[endpoint], connect_timeout_s=10) as a0_session,
        ZenohTransport.open("client", connect=[endpoint], connect_timeout_s=10) as a1_session,
    ):
        learner = LearnerService(cfg, paths, router, resume=False)
        actors = [
            ActorService(cfg, "pret", ident, session, summary_dir=paths.root / "actors")
            for ident, session in (("a0", a0_session), ("a1", a1_session))
        ]
        threads = [role(a.actor_id, lambda a=a: a.run(stop)) for a in actors]  # type: ignore[misc]
        threads.append(role("learner", lambda: learner.run(stop)))
        threads[-1].join(timeout=120)
        stop.set()
        for thread in threads:
            thread.join(timeout=10)
        resumed = LearnerService(cfg, paths, router, resume=True)
    assert results == {"learner": Status.SUCCESS, "a0": Status.SUCCESS, "a1": Status.SUCCESS}, results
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
    # A resumed learner recomputes its stage from its counters: stage 2, no second switch.
    assert resumed.stages.current.index == 1 and resumed.stages.switches == 0
    assert resumed.stats()["learner/stage"] == 1
