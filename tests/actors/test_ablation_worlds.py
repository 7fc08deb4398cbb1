"""The two ablations in real worlds (actors/world/batched.py, actors/member_rollout.py): pinned worlds
act at rho = 1 on every episode while the others draw Eq. 12; pinning nothing changes
nothing; the goal-distance cap is what every env and evaluation world observes; and the
cap of the sac_sr_goalcap preset is the training sampler's largest start-goal distance."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from scenaug.actors.world.batched import BatchedNavEnv
from scenaug.actors.world.env import NavEnv
from scenaug.actors.world.episode import new_episode
from scenaug.actors.member_rollout import trainer_env_seed
from tests.actors.test_members import for_trainer
from scenaug.actors.world.scene import World
from scenaug.common.augment import pinned_worlds
from scenaug.common.config.sections import AugmentConfig, EnvConfig, load_config
from scenaug.common.maps.catalog import load_map
from scenaug.common.maps.spec import Task

SHORT = EnvConfig(max_steps=1)
"""Episodes of ceil(rho) steps (the cap scales with rho): many episodes in few steps."""


def episode_rhos(envs: BatchedNavEnv, episodes: int, seed: int = 0) -> list[list[float]]:
    """The rho of each world's first ``episodes`` finished episodes, under random actions
    (from the episodes already started, if the env's owner started them)."""
    rng = np.random.default_rng(seed)
    rhos: list[list[float]] = [[] for _ in range(envs.k)]
    if not envs.episodes:
        envs.reset()
    while min(len(r) for r in rhos) < episodes:
        _, _, _, _, info = envs.step(rng.uniform(-1, 1, (envs.k, 2)))
        for i in np.flatnonzero(info["done"]):
            rhos[i].append(float(info["rho"][i]))
    return [r[:episodes] for r in rhos]


def test_pinned_worlds_see_rho_1_on_every_episode_and_the_others_draw_eq_12() -> None:
    aug = AugmentConfig(enabled=True, probability=0.5, max_scale=3.0, pinned_fraction=0.5)
    flags = pinned_worlds(aug, 4)
    assert flags == [True, True, False, False]
    rhos = episode_rhos(BatchedNavEnv(4, SHORT, aug, seed=11, pinned=flags), 200)
    assert rhos[0] == [1.0] * 200 and rhos[1] == [1.0] * 200
    drawn = np.array(rhos[2] + rhos[3])
    augmented = drawn[drawn > 1.0]
    # P = 0.5: about half the 400 episodes augmented (binomial sd 10 episodes); those ~ U[1, 3].
    assert abs(augmented.size / drawn.size - 0.5) < 0.1
    assert augmented.max() <= 3.0 and abs(augmented.mean() - 2.0) < 0.15
    assert abs(float(np.mean(augmented < 2.0)) - 0.5) < 0.1


def test_a_pinned_world_runs_exactly_as_a_world_without_augmentation() -> None:
    aug = AugmentConfig(enabled=True, probability=1.0, max_scale=3.0)
    pinned = BatchedNavEnv(2, SHORT, aug, seed=5, pinned=[True, False])
    off = BatchedNavEnv(2, SHORT, dataclasses.replace(aug, enabled=False), seed=5)
    assert_same_rollouts(pinned, off, steps=150, worlds=[0])


def test_pinning_nothing_is_bit_identical_to_the_default_config() -> None:
    """pinned_fraction = 0 (every trainer's default) must leave every stream as it was."""
    default = load_config("sac_saug")
    zero = load_config("sac_saug", ["augment.pinned_fraction=0"])
    plain = BatchedNavEnv(3, default.env, default.augment, seed=9)
    unpinned = BatchedNavEnv(3, zero.env, zero.augment, seed=9, pinned=pinned_worlds(zero.augment, 3))
    assert_same_rollouts(plain, unpinned, steps=300, worlds=[0, 1, 2])


def assert_same_rollouts(a: BatchedNavEnv, b: BatchedNavEnv, steps: int, worlds: list[int]) -> None:
    rng = np.random.default_rng(3)
    np.testing.assert_array_equal(a.reset()[worlds], b.reset()[worlds])
    ended = 0
    for _ in range(steps):
        acts = rng.uniform(-1, 1, (a.k, 2))
        (oa, ra, ta, _, ia), (ob, rb, tb, _, ib) = a.step(acts), b.step(acts)
        np.testing.assert_array_equal(oa[worlds], ob[worlds])
        np.testing.assert_array_equal(ra[worlds], rb[worlds])
        np.testing.assert_array_equal(ta[worlds], tb[worlds])
        np.testing.assert_array_equal(ia["final_obs"][worlds], ib["final_obs"][worlds])
        np.testing.assert_array_equal(a.rhos[worlds], b.rhos[worlds])
        ended += int(ia["done"][worlds].sum())
    assert ended >= 10  # the comparison spans many episodes, not one


def test_multi_seed_members_pin_their_first_worlds_as_their_serial_runs_do() -> None:
    cfg = load_config("sac_saug_mixed", ["env.max_steps=1"])  # W = 2: world 0 of each member pinned
    rollout = for_trainer(cfg, cfg.env, [4, 5], [0, 0])
    assert [a.pinned for a in rollout.envs.world_augment] == [True, False, True, False]
    joined = episode_rhos(rollout.envs, 40)
    for k, seed in enumerate((4, 5)):
        serial = BatchedNavEnv(2, cfg.env, cfg.augment, seed=trainer_env_seed(seed, 0), pinned=[True, False])
        assert episode_rhos(serial, 40) == joined[2 * k : 2 * k + 2]
        assert joined[2 * k] == [1.0] * 40 and min(joined[2 * k + 1]) > 1.0  # P = 1 on the unpinned


def far_and_near_tasks() -> list[Task]:
    """On Env4 (16 x 16 m): a goal 15 m from the start and one 3 m from it."""
    return [Task("far", (1.5, 1.5), 0.0, (13.5, 10.5)), Task("near", (1.5, 1.5), 0.0, (4.5, 1.5))]


def test_every_world_observes_the_goal_distance_capped_and_nearer_goals_untouched() -> None:
    goalcap = load_config("sac_sr_goalcap", ['env.map="env4"'])
    plain = dataclasses.replace(goalcap.env, goal_distance_cap_m=0.0)
    cap = goalcap.env.goal_distance_cap_m
    seen = {}
    for name, env_cfg in (("cap", goalcap.env), ("plain", plain)):
        envs = BatchedNavEnv(2, env_cfg, AugmentConfig(enabled=False), evaluation=True)  # as the evaluators build it
        seen[name] = envs.start_tasks(far_and_near_tasks())
        d = envs.layout.goal_dist
    assert seen["cap"][0, d] == np.float32(cap) and seen["plain"][0, d] == np.float32(10.0)  # 15 m away
    assert seen["cap"][1, d] == np.float32(3.0)
    np.testing.assert_array_equal(seen["cap"][1], seen["plain"][1])
    single = NavEnv(goalcap.env, AugmentConfig(enabled=False), evaluation=True)  # actors/evaluation/paper_tasks.py's env
    for i, task in enumerate(far_and_near_tasks()):
        np.testing.assert_array_equal(single.reset(options={"task": task})[0], seen["cap"][i])
    # In training the cap clips what rho scaled: 3 m at rho = 2.5 is seen at the cap, not at 7.5 m.
    rho_env = BatchedNavEnv(1, goalcap.env, AugmentConfig(enabled=True, probability=1.0))
    task = far_and_near_tasks()[1]
    ep = new_episode(rho_env.world, rho_env.rngs[0], goalcap.env, rho_env.augment_cfg, task=task, rho=2.5)
    rho_env.episodes = [ep]
    obs = rho_env.step_worlds([0], np.zeros((1, 2)))[0]
    assert obs[0, d] == np.float32(cap)


def test_the_goalcap_presets_cap_is_the_largest_distance_the_env1_sampler_draws() -> None:
    cfg = load_config("sac_sr_goalcap")
    plain = dataclasses.replace(cfg.env, goal_distance_cap_m=0.0)
    world = World(load_map(plain.map, plain.robot_radius_m), plain)
    rng = np.random.default_rng(0)
    dists = []
    for _ in range(4000):
        ep = new_episode(world, rng, plain, cfg.augment)
        dists.append(math.hypot(ep.goal[0] - ep.pose[0], ep.goal[1] - ep.pose[1]))
    # Bounded by the goal window's half-diagonal, and the sampler comes close to it on env1.
    assert max(dists) <= cfg.env.goal_distance_cap_m
    assert max(dists) > cfg.env.goal_distance_cap_m - 0.5
    assert cfg.env.goal_distance_cap_m == round(0.5 * plain.goal_window_m * math.sqrt(2), 3)
