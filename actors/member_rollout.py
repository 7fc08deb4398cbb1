"""K independent training runs acting in one process: one env, K agents, K ledgers.

``scenaug train --seeds K`` trains runs with seeds S, S+1, ..., S+K-1 side by
side. Member k must be run S+k exactly as a serial trainer would make it: its
W worlds seeded as ``BatchedNavEnv(W, env_cfg, augment, seed=derive_seed(S+k,
"trainer", e_k))`` would seed them (e_k: member k's episode count when the
worlds are built), its agent ``make_agent(cfg, layout, derive_seed(S+k,
"trainer-agent", e_k))``. What the members share is the stepping: all K·W
worlds live in one :class:`BatchedNavEnv` on one map, so one LiDAR call scans
every pose, and member k owns worlds ``k·W .. k·W + W - 1`` (a mixed fleet pins the
first round(pinned_fraction · W) of each member's, as its serial run pins its own)::

    agents = [make_agent(cfg, layout, trainer_agent_seed(S + k, 0)) for k in range(K)]
    rollout = MemberRollout(env_cfg, cfg.augment, agents, [trainer_env_seed(S + k, 0) for k in range(K)], W)
    for k, agent in enumerate(rollout.agents):
        agent.load_weights(weights[k])                       # as the serial trainer's _sync_agent
    steps = rollout.step(warmup=[True, False, ...], policy_versions=[-1, 3, ...])
    steps[k].columns                                         # member k's W transitions (TransitionColumns)
    steps[k].finished                                        # its ended episodes, worlds 0 .. W-1
    rollout.success_rates()                                  # [k] over member k's recent episodes

Nothing but the scan is shared: every world keeps its own episode stream
(``world_seeds``), and member k's agent decides from member k's (W, dim)
observations alone, so its actions, policy noise included, are the ones its
serial run draws. A SAC_PreT stage switch, and a resume, build every member
afresh at its current episode count (the seeds above with e_k), as the serial
trainer's ``_build_rollout`` does (new worlds, new agents, episode ids from 0)::

    rollout.rebuild_with(next_env_cfg, agents, env_seeds)   # then load weights again
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from scenaug.common.algorithms.interface import Agent
from scenaug.actors.world.batched import BatchedNavEnv, world_seeds_of
from scenaug.actors.rollout import EpisodeLedger, RolloutStep, WorldsStep, choose
from scenaug.common.augment import pinned_worlds
from scenaug.common.config.sections import AugmentConfig, EnvConfig
from scenaug.common.seeding import derive_seed
from scenaug.common.wire.vocabulary import Role


def trainer_env_seed(run_seed: int, episodes: int) -> int:
    """The env seed of a serial run's worlds built after ``episodes`` episodes (deploy/train/serial.py)."""
    return derive_seed(run_seed, Role.TRAINER, episodes)


def trainer_agent_seed(run_seed: int, episodes: int) -> int:
    """The agent seed of a serial run's rollout built after ``episodes`` episodes (deploy/train/serial.py)."""
    return derive_seed(run_seed, "trainer-agent", episodes)


class MemberRollout:
    """K members × W worlds in one env; see the module docstring for the protocol.

    ``agents[k]`` acts for member k, ``env_seeds[k]`` seeds its W worlds as
    ``BatchedNavEnv(W, ..., seed=env_seeds[k])`` would."""

    def __init__(
        self,
        env_cfg: EnvConfig,
        augment_cfg: AugmentConfig,
        agents: Sequence[Agent],
        env_seeds: Sequence[int],
        worlds: int = 1,
        success_window: int = 100,
    ) -> None:
        if worlds <= 0:
            raise ValueError(f"worlds must be > 0, got {worlds}")
        self.worlds, self.augment_cfg, self.success_window = worlds, augment_cfg, success_window
        self.rebuild_with(env_cfg, agents, env_seeds)

    def rebuild_with(self, env_cfg: EnvConfig, agents: Sequence[Agent], env_seeds: Sequence[int]) -> None:
        """New worlds on ``env_cfg``'s map, member k's seeded from ``env_seeds[k]``, acted
        on by ``agents[k]``; every member's counters and episode ids start again from 0."""
        if not agents or len(agents) != len(env_seeds):
            raise ValueError(f"members: {len(agents)} agents for {len(env_seeds)} env seeds (one each, at least one)")
        w = self.worlds
        seeds = [s for seed in env_seeds for s in world_seeds_of(int(seed), w)]
        pinned = pinned_worlds(self.augment_cfg, w) * len(env_seeds)  # per member's W, as its serial run
        self.envs = BatchedNavEnv(len(seeds), env_cfg, self.augment_cfg, world_seeds=seeds, pinned=pinned)
        self.agents = list(agents)
        self.ledgers = [EpisodeLedger(w, self.success_window) for _ in agents]
        self.obs = self.envs.reset()
        for agent, ledger in zip(self.agents, self.ledgers):
            agent.episodes_started(np.arange(w))
            ledger.begin()

    @property
    def members(self) -> int:
        """K."""
        return len(self.agents)

    @property
    def map_name(self) -> str:
        return self.envs.map_spec.name

    def worlds_of(self, member: int) -> slice:
        """Member ``member``'s rows of the shared env: worlds k·W .. k·W + W - 1."""
        if not 0 <= member < self.members:
            raise IndexError(f"member {member}: there are {self.members}")
        return slice(member * self.worlds, (member + 1) * self.worlds)

    def success_rates(self) -> list[float]:
        """Each member's share of reached goals over its recent episodes."""
        return [ledger.success_rate() for ledger in self.ledgers]

    def step(self, warmup: Sequence[bool], policy_versions: Sequence[int]) -> list[RolloutStep]:
        """One step of every world: member k's agent acts on its W worlds (its warm-up
        behaviour when ``warmup[k]``), rows the policy chose are labelled
        ``policy_versions[k]``; element k is member k's :class:`RolloutStep`."""
        k_count = self.members
        if len(warmup) != k_count or len(policy_versions) != k_count:
            raise ValueError(
                f"step: {len(warmup)} warm-up flags and {len(policy_versions)} policy versions for {k_count} members"
            )
        parts = [self.worlds_of(k) for k in range(k_count)]
        chosen = [choose(agent, self.obs[part], bool(warm)) for agent, part, warm in zip(self.agents, parts, warmup)]
        next_obs, reward, terminated, truncated, info = self.envs.step(np.concatenate([c.action for c in chosen]))
        every = WorldsStep.of(reward, terminated, truncated, info)
        out = []
        for k, part in enumerate(parts):
            step = self.ledgers[k].record(self.obs[part], chosen[k], every.part(part), int(policy_versions[k]))
            if step.finished:
                self.agents[k].episodes_started(np.array([ep.world for ep in step.finished]))
            out.append(step)
        self.obs = next_obs
        return out
