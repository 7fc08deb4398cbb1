"""Rollout.switch_envs: an actor's move to the next stage's map keeps its counters and episode ids."""

from __future__ import annotations

import pytest

from scenaug.common.algorithms.interface import make_agent
from scenaug.actors.world.batched import BatchedNavEnv
from scenaug.actors.rollout import Rollout
from scenaug.common.config.sections import load_config
from scenaug.common.stages import Stages, stage_seed


def test_switch_envs_keeps_counters_and_numbers_episodes_on() -> None:
    cfg = load_config("sac_pret", ["env.max_steps=10", "env.scale_max_steps_with_rho=false"])
    first, second = Stages.from_config(cfg)
    make = lambda stage: BatchedNavEnv(  # noqa: E731
        3, stage.env_config(cfg.env), cfg.augment, seed=stage_seed(cfg.train.seed, stage, "actor", "a0")
    )
    envs = make(first)
    rollout = Rollout(envs, make_agent(cfg, envs.layout, seed=1))
    ids: list[int] = []
    for _ in range(25):
        ids.extend(rollout.step(warmup=True, policy_version=-1).columns.episode_id.tolist())
    steps, episodes = rollout.env_steps, rollout.episodes
    rollout.switch_envs(make(second))
    assert rollout.envs.map_spec.name == "env1" and (rollout.env_steps, rollout.episodes) == (steps, episodes)
    after = rollout.step(warmup=True, policy_version=-1).columns
    assert after.step.tolist() == [0, 0, 0]  # fresh episodes on the new map
    assert min(after.episode_id) > max(ids) and len(set(after.episode_id.tolist())) == 3
    assert after.observation.shape == (3, envs.layout.dim)
    with pytest.raises(ValueError, match="2 worlds"):
        rollout.switch_envs(BatchedNavEnv(2, second.env_config(cfg.env), cfg.augment, seed=0))
