"""The episode kernel (actors/world/episode.py) that NavEnv and BatchedNavEnv both run."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scenaug.actors.world.episode import (
    advance,
    check_action,
    finish_step,
    new_episode,
    observe,
    resolve_configs,
    step_info,
)
from scenaug.actors.world.scene import World
from scenaug.common.augment import ObsLayout
from scenaug.common.wire.vocabulary import Outcome
from scenaug.common.config.sections import AugmentConfig, EnvConfig
from scenaug.common.errors import ActionError
from scenaug.common.maps.catalog import load_map
from scenaug.common.maps.spec import Task

CFG = EnvConfig(reward="dense", max_steps=3, scale_max_steps_with_rho=True)
WORLD = World(load_map("env1"), CFG)
LAYOUT = ObsLayout.from_env(CFG)


@pytest.mark.parametrize(
    "bad", [[np.nan, 0.0], [0.0, np.inf], [1.5, 0.0], [0.0, -1.01], [0.0], [[0.0, 0.0]], "go"]
)
def test_check_action_names_the_problem(bad: object) -> None:
    with pytest.raises(ActionError, match="action"):
        check_action(bad)


def test_check_action_clips_within_tolerance() -> None:
    assert check_action([1.0 + 1e-9, -1.0 - 1e-9]).tolist() == [1.0, -1.0]


def test_forced_rho_still_draws_so_the_stream_stays_aligned() -> None:
    aug = AugmentConfig(enabled=True)
    free, forced = np.random.default_rng(4), np.random.default_rng(4)
    drawn = new_episode(WORLD, free, CFG, aug)
    fixed = new_episode(WORLD, forced, CFG, aug, rho=1.0)
    assert fixed.rho == 1.0 and drawn.rho >= 1.0
    assert free.bit_generator.state == forced.bit_generator.state
    with pytest.raises(ValueError, match="rho must be"):
        new_episode(WORLD, np.random.default_rng(0), CFG, aug, rho=0.5)


def test_a_stopped_robot_times_out_after_the_rho_scaled_cap() -> None:
    task = Task("t", (6.0, 3.0), 0.0, (9.0, 3.0))
    ep = new_episode(WORLD, np.random.default_rng(0), CFG, AugmentConfig(), task=task, rho=2.0)
    assert (ep.cap, ep.task, ep.d_imagined) == (6, "t", pytest.approx(6.0))
    for _ in range(ep.cap):
        d_prev, collided = advance(WORLD, ep, np.array([-1.0, 0.0]), CFG)
        reward, terminated, truncated = finish_step(ep, d_prev, CFG)
    assert not collided and ep.outcome is Outcome.TIMEOUT
    assert (reward, terminated, truncated) == (0.0, False, True)
    info = step_info(ep)
    assert (info["outcome"], info["steps"], info["max_steps"], info["is_success"]) == ("timeout", 6, 6, False)
    obs = observe(ep, WORLD.scan(np.array([ep.pose]))[0], LAYOUT, WORLD.pool_window)
    assert obs.dtype == np.float32 and obs.shape == (LAYOUT.dim,)
    assert math.isfinite(float(obs.sum()))


def test_resolve_configs_applies_the_keywords() -> None:
    env_cfg, aug_cfg, spec = resolve_configs(None, None, "env2", "sparse", True)
    assert (env_cfg.map, env_cfg.reward, aug_cfg.enabled, spec.name) == ("env2", "sparse", True, "env2")
