"""The defining property of scenario augmentation, checked against a real scaled world.

Driving the 1/rho robot with policy-scaled actions (v / rho, w) in the real map
must produce exactly the observations, poses and outcomes of a full-size robot
driven by the unscaled actions in the map scaled by rho (up to the clipping
limits, which Eq. 10 applies on both sides).
"""

from __future__ import annotations

import math

import numpy as np
from hypothesis import event, given, settings
from hypothesis import strategies as st

from scenaug.actors.world.episode import advance, finish_step, new_episode, observe
from scenaug.actors.world.scene import World
from scenaug.common.augment import ObsLayout
from scenaug.common.wire.vocabulary import Outcome
from scenaug.common.algorithms.pid import pid_action
from scenaug.common.config.sections import AugmentConfig, EnvConfig, WarmupConfig
from scenaug.common.maps.catalog import load_map
from scenaug.common.maps.spec import Task

CFG = EnvConfig(reward="dense", max_steps=60, scale_max_steps_with_rho=False)
LAYOUT = ObsLayout.from_env(CFG)
WORLDS = {name: World(load_map(name), CFG) for name in ("env1", "env2", "env3")}


@settings(max_examples=40, deadline=None)
@given(
    map_name=st.sampled_from(sorted(WORLDS)),
    rho=st.floats(1.0, 3.0),
    seed=st.integers(0, 100_000),
    guided=st.booleans(),
)
def test_simulated_world_equals_scaled_world(map_name: str, rho: float, seed: int, guided: bool) -> None:
    real = WORLDS[map_name]
    imagined = World(real.spec.scaled(rho), CFG)
    rng = np.random.default_rng(seed)
    # A random task in the real map, the same task scaled in the imagined map.
    sim_ep = new_episode(real, rng, CFG, AugmentConfig(enabled=True), rho=rho)
    goal = sim_ep.goal
    if guided:  # a near goal, so that the guide reaches it within the step budget
        start = (sim_ep.pose[0], sim_ep.pose[1])
        goal = real.sample_free(rng, 0.2 / rho, center=start, half_window=0.8, avoid=start, min_avoid_dist=0.2)
    task = Task("t", (sim_ep.pose[0], sim_ep.pose[1]), sim_ep.pose[2], goal)
    sim_ep = new_episode(real, rng, CFG, AugmentConfig(), task=task, rho=rho)
    big = task.scaled(rho)
    img_ep = new_episode(imagined, np.random.default_rng(0), CFG, AugmentConfig(), task=big, rho=1.0)
    # Random actions biased forward, so that reaching and crashing both happen.
    actions = np.clip(rng.normal([0.6, 0.0], [0.5, 0.7], size=(60, 2)), -1, 1)
    obs_s = observe(sim_ep, real.scan(np.array([sim_ep.pose]))[0], LAYOUT, real.pool_window)
    for a in actions:
        if guided:  # the PID guide heads for the goal, so reaching happens too
            a = np.clip(pid_action(obs_s, LAYOUT, WarmupConfig()) + 0.2 * a, -1, 1)
        d_prev_s, _ = advance(real, sim_ep, a, CFG)
        d_prev_i, _ = advance(imagined, img_ep, a, CFG)
        obs_s = observe(sim_ep, real.scan(np.array([sim_ep.pose]))[0], LAYOUT, real.pool_window)
        obs_i = observe(img_ep, imagined.scan(np.array([img_ep.pose]))[0], LAYOUT, imagined.pool_window)
        np.testing.assert_allclose(obs_s, obs_i, atol=2e-4, rtol=1e-5)
        np.testing.assert_allclose(np.array(sim_ep.pose[:2]) * rho, img_ep.pose[:2], atol=1e-7)
        assert math.isclose(math.cos(sim_ep.pose[2] - img_ep.pose[2]), 1.0, abs_tol=1e-12)
        assert sim_ep.outcome is img_ep.outcome
        r_s = finish_step(sim_ep, d_prev_s, CFG)
        r_i = finish_step(img_ep, d_prev_i, CFG)
        np.testing.assert_allclose(r_s, r_i, atol=1e-7)
        if sim_ep.outcome is not Outcome.RUNNING:
            break
    event(f"outcome {sim_ep.outcome.value}")


def test_rho_one_is_the_plain_env() -> None:
    from scenaug.actors.world.env import NavEnv

    plain = NavEnv(map="env1", augment=False)
    forced = NavEnv(map="env1", augment=True)
    o1, _ = plain.reset(seed=3)
    o2, info = forced.reset(seed=3, options={"rho": 1.0})
    assert info["rho"] == 1.0
    np.testing.assert_array_equal(o1, o2)
    rng = np.random.default_rng(0)
    for _ in range(50):
        a = rng.uniform(-1, 1, 2).astype(np.float32)
        s1, s2 = plain.step(a), forced.step(a)
        np.testing.assert_array_equal(s1[0], s2[0])
        assert s1[1:4] == s2[1:4]
        if s1[2] or s1[3]:
            break
