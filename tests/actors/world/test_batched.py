"""BatchedNavEnv's explicit world seeds, and its fixed-task episodes without auto-reset."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from scenaug.actors.world.batched import BatchedNavEnv, world_seeds_of
from scenaug.actors.world.env import NavEnv
from scenaug.common.config.sections import AugmentConfig, EnvConfig
from scenaug.common.maps.catalog import eval_tasks


def test_explicit_world_seeds_replay_the_derived_ones_in_any_grouping() -> None:
    cfg, aug = EnvConfig(max_steps=12), AugmentConfig(enabled=True, probability=1.0)
    pair = [BatchedNavEnv(2, cfg, aug, seed=s) for s in (3, 8)]
    joined = BatchedNavEnv(4, cfg, aug, world_seeds=world_seeds_of(3, 2) + world_seeds_of(8, 2))
    obs = joined.reset()
    np.testing.assert_array_equal(obs, np.concatenate([env.reset() for env in pair]))
    rng = np.random.default_rng(1)
    for _ in range(60):
        acts = rng.uniform(-1, 1, (4, 2))
        nxt, rew, te, tr, info = joined.step(acts)
        parts = [env.step(acts[2 * i : 2 * i + 2]) for i, env in enumerate(pair)]
        np.testing.assert_array_equal(nxt, np.concatenate([p[0] for p in parts]))
        np.testing.assert_array_equal(info["final_obs"], np.concatenate([p[4]["final_obs"] for p in parts]))
        np.testing.assert_array_equal(rew, np.concatenate([p[1] for p in parts]))
    np.testing.assert_array_equal(joined.rhos, np.concatenate([env.rhos for env in pair]))
    with pytest.raises(ValueError, match="world_seeds: 1 seeds for 2 worlds"):
        BatchedNavEnv(2, cfg, aug, world_seeds=[5])


def test_task_worlds_run_each_task_as_navenv_evaluates_it_and_stop_when_done() -> None:
    cfg = dataclasses.replace(EnvConfig(), map="env2", eval_max_steps=40)
    tasks = [t for m, t in eval_tasks(cfg.robot_radius_m) if m == "env2"] * 2  # each task twice
    envs = BatchedNavEnv(len(tasks), cfg, AugmentConfig(enabled=False), evaluation=True)
    singles = [NavEnv(cfg, AugmentConfig(enabled=False), evaluation=True) for _ in tasks]
    obs = envs.start_tasks(tasks)
    for i, (env, task) in enumerate(zip(singles, tasks)):
        np.testing.assert_array_equal(obs[i], env.reset(seed=0, options={"task": task, "rho": 1.0})[0])
    rng = np.random.default_rng(2)
    running = list(range(len(tasks)))
    steps = 0
    while running:
        acts = np.column_stack([np.full(len(running), 0.5), rng.uniform(-1, 1, len(running))])
        obs, rew, te, tr, info = envs.step_worlds(running, acts)
        for j, i in enumerate(running):
            o, r, t1, t2, single = singles[i].step(acts[j])
            np.testing.assert_array_equal(obs[j], o)
            got = (rew[j], te[j], tr[j], info["outcome"][j], info["steps"][j])
            assert got == (r, t1, t2, single["outcome"], single["steps"])
            assert envs.episodes[i].pose == singles[i].pose
        running = [i for j, i in enumerate(running) if not info["done"][j]]
        steps += 1
    assert steps <= 40 and {ep.rho for ep in envs.episodes} == {1.0}
    assert len({ep.steps for ep in envs.episodes}) > 1  # worlds ended at different steps: subsets were stepped
    with pytest.raises(RuntimeError, match="world 0's episode is over"):
        envs.step_worlds([0], np.zeros((1, 2)))


def test_step_worlds_rejects_bad_world_lists() -> None:
    cfg = dataclasses.replace(EnvConfig(), map="env1")
    envs = BatchedNavEnv(2, cfg, AugmentConfig(enabled=False), evaluation=True)
    envs.start_tasks([t for m, t in eval_tasks(cfg.robot_radius_m) if m == "env1"])
    with pytest.raises(ValueError, match="no world 2"):
        envs.step_worlds([2], np.zeros((1, 2)))
    with pytest.raises(ValueError, match="listed twice"):
        envs.step_worlds([1, 1], np.zeros((2, 2)))
    with pytest.raises(ValueError, match="no worlds to step"):
        envs.step_worlds([], np.zeros((0, 2)))
    with pytest.raises(ValueError, match="1 tasks for 2 worlds"):
        envs.start_tasks([eval_tasks()[0][1]])
