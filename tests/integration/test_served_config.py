"""One source of truth for a run's config, end to end: real processes, real zenoh on loopback.

One learner (``sac_saug`` with the dense reward on Env2: neither the default preset's
reward nor its map) and three actors, started by their real commands:

* ``bare`` gives only ``--connect`` and ``--run-id``: it takes the learner's config;
* ``wide`` brings the learner's config with ``augment.max_scale=2.5``: accepted, and the
  override is in the learner's summary;
* ``actor-3`` brings the sparse reward: refused at join, one line on both sides.

A fourth test points an actor at a router whose ``config`` answer is garbage.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from scenaug.common.config.sections import load_config
from scenaug.common.lifecycle import Status
from scenaug.common.runs import config_fingerprint
from scenaug.common.transport.zenoh import ZenohTransport
from scenaug.common.wire.topics import Topics

from .conftest import Processes, free_port, loopback, read_json, wait_for

RUN_ID = "served"
BUDGET = 600
LEARNERS = ["--config", "sac_saug", "--set", "env.reward=dense", "--set", "env.map=env2"]
"""The run's config as only the learner is given it."""
FAST = ["--seed", "7", "--set", "warmup.pid_episodes=3", "--set", "replay.min_size=100", "--set", "limiter.tolerance=150"]
FINGERPRINT = config_fingerprint(load_config("sac_saug", ["env.reward=dense", "env.map=env2"]))


@dataclass
class Scenario:
    learner_rc: int
    learner_log: str
    actor_rc: dict[str, int]
    actor_log: dict[str, str]
    summary: dict[str, Any]
    actor_summaries: dict[str, dict[str, Any]]


@pytest.fixture(scope="module")
def scenario(tmp_path_factory: pytest.TempPathFactory) -> Scenario:
    root = tmp_path_factory.mktemp("served")
    ep = loopback(free_port())
    run = ["--run-id", RUN_ID, "--run-dir", str(root)]
    client = ["--connect", ep, *run]
    with Processes() as procs:
        learner = procs.start("learner", ["learner", "--listen", ep, "--steps", str(BUDGET), *LEARNERS, *FAST, *run], root)
        refused = procs.start("actor-3", ["actor", "--actor-id", "actor-3", *client, "--config", "sac_saug",
                                          "--set", "env.map=env2", *FAST], root)  # fmt: skip
        refused_rc = refused.wait(120)  # the join's verdict ends it
        bare = procs.start("bare", ["actor", "--actor-id", "bare", *client], root)
        wide = procs.start("wide", ["actor", "--actor-id", "wide", *client, *LEARNERS, *FAST,
                                    "--set", "augment.max_scale=2.5"], root)  # fmt: skip
        learner_rc = learner.wait(180)
        rcs = {"actor-3": refused_rc, "bare": bare.wait(30), "wide": wide.wait(30)}
        logs = {p.name: p.output() for p in (refused, bare, wide)}
        learner_log = learner.output()
    actors = {}
    for path in (root / RUN_ID / "actors").glob("*.json"):
        data = read_json(path)
        actors[data["actor_id"]] = data
    summary = read_json(root / RUN_ID / "learner_summary.json")
    assert summary is not None, learner_log[-3000:]
    return Scenario(learner_rc, learner_log, rcs, logs, summary, actors)


def test_an_actor_with_only_connect_and_run_id_trains_with_the_learners_config(scenario: Scenario) -> None:
    assert scenario.actor_rc["bare"] == Status.SUCCESS, scenario.actor_log["bare"][-2000:]
    assert f"using the learner's config (sac_saug, fingerprint {FINGERPRINT})" in scenario.actor_log["bare"]
    bare = scenario.actor_summaries["bare"]
    ident = f"bare:{bare['incarnation']}"
    # Accepted, all of it: the batches carried the learner's fingerprint (the dense reward;
    # the default preset's sparse one would have been refused), and it drove the learner's map.
    assert bare["sent"] > 0 and scenario.summary["learner/accepted_by_identity"][ident] == bare["sent"]
    assert set(bare["env_steps_by_map"]) == {"env2"}
    assert scenario.summary["learner/joins"]["actor/bare"] == {
        "config": "learner", "accepted": True, "overrides": {}, "ignored": [],
    }  # fmt: skip
    assert scenario.learner_rc == Status.SUCCESS


def test_a_different_reward_is_refused_at_join_with_one_line_on_both_sides(scenario: Scenario) -> None:
    assert scenario.actor_rc["actor-3"] == Status.USER_ERROR
    named = 'env.reward: "dense" (learner) vs "sparse" (actor-3)'
    errors = [line for line in scenario.actor_log["actor-3"].splitlines() if "error:" in line]
    assert len(errors) == 1 and named in errors[0], scenario.actor_log["actor-3"][-2000:]
    line = errors[0].split("scenaug actor: error: ", 1)[1]
    assert line.startswith(f"actor actor-3 refused by the learner of run {RUN_ID}")
    assert [ln for ln in scenario.learner_log.splitlines() if "actor-3" in ln and "refused" in ln] == [
        ln for ln in scenario.learner_log.splitlines() if ln.endswith(line)
    ]
    assert len([ln for ln in scenario.learner_log.splitlines() if ln.endswith(line)]) == 1
    assert scenario.summary["learner/joins"]["actor/actor-3"]["accepted"] is False
    assert "actor-3" not in scenario.actor_summaries  # it never started
    assert not any(k.startswith("actor-3:") for k in scenario.summary["learner/accepted_by_identity"])


def test_a_different_augment_max_scale_is_accepted_and_recorded(scenario: Scenario) -> None:
    assert scenario.actor_rc["wide"] == Status.SUCCESS, scenario.actor_log["wide"][-2000:]
    join = scenario.summary["learner/joins"]["actor/wide"]
    assert join["config"] == "sac_saug" and join["accepted"] is True
    assert join["overrides"] == {"augment.max_scale": 2.5}
    wide = scenario.actor_summaries["wide"]
    assert scenario.summary["learner/accepted_by_identity"][f"wide:{wide['incarnation']}"] == wide["sent"] > 0
    rhos = [r for world in wide["rho_by_world"].values() for r in world]
    assert rhos and max(rhos) <= 2.5  # it ran with its own override
    assert re.search(r"actor wide: config accepted, its own \(sac_saug\).*augment\.max_scale=2\.5", scenario.learner_log)


def test_a_garbled_config_reply_is_a_one_line_error(tmp_path: Path) -> None:
    ep = loopback(free_port())
    with ZenohTransport.open("router", [ep]) as router, Processes() as procs:
        asked: list[str] = []
        router.declare_queryable(Topics("g").config, lambda key: asked.append(key) or b"\x93not a config")
        actor = procs.start("actor", ["actor", "--actor-id", "a0", "--connect", ep, "--run-id", "g",
                                      "--run-dir", str(tmp_path)], tmp_path)  # fmt: skip
        rc = actor.wait(60)
        wait_for(lambda: asked, 1, "the actor's query")
        output = actor.output()
    assert rc == Status.USER_ERROR
    errors = [line for line in output.splitlines() if "error:" in line]
    assert errors == [
        "scenaug actor: error: the config served for run g: not a valid RunConfig "
        "(garbage: not a msgpack message (expected a map, got type byte 0x93))"
    ], output[-2000:]
    assert "Traceback" not in output
