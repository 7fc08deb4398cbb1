"""MemberRollout: member k of K runs in one env replays the serial run with seed S + k.

Each reference is built literally as deploy/train/serial.py's SerialTrainer builds its
rollout (``BatchedNavEnv(W, env_cfg, augment, seed=derive_seed(seed, "trainer",
episodes))``, ``make_agent(cfg, layout, derive_seed(seed, "trainer-agent",
episodes))``), so these tests fail if either side's seeding drifts.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from scenaug.common.algorithms.interface import Agent, make_agent
from scenaug.actors.world.batched import BatchedNavEnv
from scenaug.actors.member_rollout import MemberRollout, trainer_agent_seed, trainer_env_seed
from scenaug.common.algorithms.pid import pid_action
from scenaug.actors.rollout import Rollout, RolloutStep
from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import Config, EnvConfig, load_config
from scenaug.common.networks import build_policy, policy_weights
from scenaug.common.seeding import derive_seed
from scenaug.common.stages import Stages
from scenaug.common.wire.vocabulary import Controller

S = 4
Weights = dict[str, np.ndarray]


def serial_rollout(cfg: Config, env_cfg: EnvConfig, seed: int, episodes: int, weights: Weights) -> Rollout:
    """The rollout of run ``seed``'s serial trainer built after ``episodes`` episodes."""
    w = cfg.runtime.worlds_per_actor
    envs = BatchedNavEnv(w, env_cfg, cfg.augment, seed=derive_seed(seed, "trainer", episodes))
    agent = make_agent(cfg, ObsLayout.from_env(env_cfg), derive_seed(seed, "trainer-agent", episodes))
    agent.load_weights(weights)
    return Rollout(envs, agent)


def trainer_members(cfg: Config, env_cfg: EnvConfig, seeds: list[int], episodes: list[int]) -> tuple[list[Agent], list[int]]:
    """Member k's agent and env seed as run ``seeds[k]``'s serial trainer makes them after ``episodes[k]`` episodes."""
    layout = ObsLayout.from_env(env_cfg)
    pairs = list(zip(seeds, episodes, strict=True))
    return [make_agent(cfg, layout, trainer_agent_seed(s, e)) for s, e in pairs], [trainer_env_seed(s, e) for s, e in pairs]


def for_trainer(cfg: Config, env_cfg: EnvConfig, seeds: list[int], episodes: list[int]) -> MemberRollout:
    """K members on ``env_cfg`` as their serial trainers build their rollouts (``runtime.worlds_per_actor`` each)."""
    return MemberRollout(env_cfg, cfg.augment, *trainer_members(cfg, env_cfg, seeds, episodes), cfg.runtime.worlds_per_actor)


def member_weights(cfg: Config, k: int) -> Weights:
    torch.manual_seed(100 + k)
    return policy_weights(build_policy(ObsLayout.from_env(cfg.env), cfg.network))


def assert_same_step(got: RolloutStep, want: RolloutStep) -> None:
    for name, column in want.columns.column_dict().items():
        np.testing.assert_array_equal(getattr(got.columns, name), column, err_msg=name)
    assert got.finished == want.finished


def assert_same_worlds(members: MemberRollout, k: int, single: Rollout) -> None:
    """rho, pose and goal of member k's worlds are its serial run's."""
    mine = members.envs.episodes[members.worlds_of(k)]
    for ep, ref in zip(mine, single.envs.episodes, strict=True):
        assert (ep.rho, ep.pose, ep.goal, ep.steps, ep.cap) == (ref.rho, ref.pose, ref.goal, ref.steps, ref.cap)


@pytest.mark.slow
def test_each_member_replays_its_serial_run_through_warmup_policy_and_episode_ends() -> None:
    cfg = load_config("sac_saug", ["runtime.worlds_per_actor=2", "env.max_steps=25", "warmup.pid_episodes=40"])
    episodes0 = [24, 30, 37]  # each member built at its own episode count (a resume)
    seeds = [S + k for k in range(3)]
    members = for_trainer(cfg, cfg.env, seeds, episodes0)
    singles = [serial_rollout(cfg, cfg.env, seeds[k], episodes0[k], member_weights(cfg, k)) for k in range(3)]
    for k, agent in enumerate(members.agents):
        agent.load_weights(member_weights(cfg, k))
    assert (members.members, members.worlds, members.envs.k) == (3, 2, 6)
    episodes = list(episodes0)
    seen_pid, seen_policy, mixed = [0] * 3, [0] * 3, 0
    for t in range(320):
        warm = [e < cfg.warmup.pid_episodes for e in episodes]  # the serial trainer's rule, per member
        mixed += len(set(warm)) > 1
        versions = [t // 40 + k for k in range(3)]
        got = members.step(warm, versions)
        for k, single in enumerate(singles):
            assert_same_step(got[k], single.step(warm[k], versions[k]))
            assert_same_worlds(members, k, single)
            episodes[k] += len(got[k].finished)
            seen_pid[k] += int(np.sum(got[k].columns.controller == int(Controller.PID)))
            seen_policy[k] += int(np.sum(got[k].columns.controller == int(Controller.POLICY)))
        np.testing.assert_array_equal(members.obs, np.concatenate([s.obs for s in singles]))
    assert members.success_rates() == [s.success_rate() for s in singles]
    assert [ledger.episodes for ledger in members.ledgers] == [s.episodes for s in singles]
    assert min(e - e0 for e, e0 in zip(episodes, episodes0)) >= 10  # many episode ends in every member
    assert min(seen_pid) > 0 and min(seen_policy) > 0 and mixed > 0


def test_members_with_different_warmup_flags_act_differently_in_the_same_step() -> None:
    cfg = load_config("sac_sr", ["runtime.worlds_per_actor=2"])
    weights = member_weights(cfg, 0)
    # Two members on the same run seed see the same worlds: only the flag differs.
    members = for_trainer(cfg, cfg.env, [S, S], [0, 0])
    for agent in members.agents:
        agent.load_weights(weights)
    reference = serial_rollout(cfg, cfg.env, S, 0, weights)
    obs = members.obs.copy()
    guided, by_policy = members.step([True, False], [-1, 5])
    np.testing.assert_array_equal(guided.columns.observation, by_policy.columns.observation)
    np.testing.assert_array_equal(guided.columns.action, pid_action(obs[:2], ObsLayout.from_env(cfg.env), cfg.warmup))
    assert_same_step(by_policy, reference.step(False, 5))  # the policy sample its serial run draws
    assert not np.allclose(guided.columns.action, by_policy.columns.action)
    assert guided.columns.controller.tolist() == [int(Controller.PID)] * 2
    assert by_policy.columns.controller.tolist() == [int(Controller.POLICY)] * 2
    assert guided.columns.policy_version.tolist() == [-1, -1] and by_policy.columns.policy_version.tolist() == [5, 5]


def test_a_map_switch_gives_the_episodes_of_serial_rollouts_rebuilt_there() -> None:
    overrides = ["runtime.worlds_per_actor=2", "env.max_steps=20", "env.scale_max_steps_with_rho=false"]
    cfg = load_config("sac_pret", overrides)
    first, second = Stages.from_config(cfg)
    seeds, episodes = [S, S + 1, S + 2], [0, 3, 9]
    members = for_trainer(cfg, first.env_config(cfg.env), seeds, episodes)
    for agent in members.agents:
        agent.load_weights(member_weights(cfg, 0))
    assert members.map_name == "env4"
    for _ in range(50):
        for k, step in enumerate(members.step([True] * 3, [-1] * 3)):
            episodes[k] += len(step.finished)
    assert episodes != [0, 3, 9]
    # The stage switch: what SerialTrainer._build_rollout builds at this step, per member.
    stage_two = second.env_config(cfg.env)
    members.rebuild_with(stage_two, *trainer_members(cfg, stage_two, seeds, episodes))
    singles = [serial_rollout(cfg, stage_two, seeds[k], episodes[k], member_weights(cfg, k)) for k in range(3)]
    for k, agent in enumerate(members.agents):
        agent.load_weights(member_weights(cfg, k))
    assert members.map_name == "env1"
    ended = 0
    for t in range(120):
        warm = [t < 60, t < 30, False]
        got = members.step(warm, [7, 8, 9])
        for k, single in enumerate(singles):
            assert_same_step(got[k], single.step(warm[k], [7, 8, 9][k]))
            assert_same_worlds(members, k, single)
            ended += len(got[k].finished)
        if t == 0:  # fresh episodes, numbered from 0 again as in a new serial Rollout
            assert [s.columns.step.tolist() for s in got] == [[0, 0]] * 3
            assert [s.columns.episode_id.tolist() for s in got] == [[0, 1]] * 3
    assert ended >= 10


def test_bad_member_arguments_are_one_line_errors() -> None:
    cfg = Config()
    members = for_trainer(cfg, cfg.env, [S, S + 1], [0, 0])
    with pytest.raises(ValueError, match="1 warm-up flags and 2 policy versions for 2 members"):
        members.step([True], [0, 0])
    with pytest.raises(ValueError, match="1 agents for 2 env seeds"):
        members.rebuild_with(cfg.env, members.agents[:1], [0, 1])
    with pytest.raises(IndexError, match="member 2: there are 2"):
        members.worlds_of(2)
