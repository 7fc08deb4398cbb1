"""Acting in K worlds: the one rollout path of the serial trainer and the actors.

Each :meth:`Rollout.step` asks the :class:`~scenaug.actors.agent.Agent` for
every world's action in the imagined space (SAC: the PID guide during the
warm-up, else the stochastic policy; DDPG_SG: whichever controller its switch
picks), steps the batched env once, and returns the K imagined transitions exactly as they must be
stored: (s_i, a_i, r_i, s'_i, d_i) with s'_i the true last observation of an
episode that just ended (not the first one of its successor) and d_i true
only for reach and crash, so that a timeout bootstraps.

    rollout = Rollout(envs, agent)
    steps = rollout.step(warmup=True, policy_version=-1)     # RolloutStep
    steps.columns                                            # TransitionColumns (K rows)
    for ep in steps.finished: ...                            # EpisodeSummary
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

import numpy as np

from scenaug.actors.agent import Agent
from scenaug.actors.batched import BatchedNavEnv
from scenaug.common.wire.columns import TransitionColumns
from scenaug.common.wire.vocabulary import Controller


@dataclass(frozen=True)
class EpisodeSummary:
    episode_id: int
    world: int
    rho: float
    episode_return: float
    length: int
    outcome: str


@dataclass
class RolloutStep:
    """What one step of all K worlds produced: K transitions, and the episodes they ended."""

    columns: TransitionColumns
    finished: list[EpisodeSummary] = field(default_factory=list)

    @property
    def count(self) -> int:
        """K, one transition per world."""
        return self.columns.count


class Rollout:
    """Steps a BatchedNavEnv with an agent's decisions; numbers episodes."""

    def __init__(self, envs: BatchedNavEnv, agent: Agent, success_window: int = 100) -> None:
        self.envs, self.agent = envs, agent
        self.obs = envs.reset()
        k = envs.k
        agent.episodes_started(np.arange(k))
        self.episode_id = np.arange(k, dtype=np.int64)
        self._next_episode = k
        self.step_in_episode = np.zeros(k, dtype=np.int32)
        self.returns = np.zeros(k)
        self.env_steps = 0
        self.episodes = 0
        self.controller_steps = np.zeros(len(Controller), dtype=np.int64)
        """Env steps taken so far by each :class:`Controller` (indexed by its value)."""
        self.recent: deque[EpisodeSummary] = deque(maxlen=success_window)

    def switch_envs(self, envs: BatchedNavEnv) -> None:
        """Go on in ``envs`` (a stage switch: the next stage's map), keeping the counters.

        The episodes in progress end here, unfinished: their transitions so far
        are valid (a cut episode bootstraps, as a timeout does), but no
        EpisodeSummary is made for them. The new worlds' episodes take the next
        episode ids, so ids stay unique within the incarnation."""
        if envs.k != self.envs.k:
            raise ValueError(f"switch_envs: {envs.k} worlds, this rollout steps {self.envs.k}")
        self.envs = envs
        self.obs = envs.reset()
        k = envs.k
        self.agent.episodes_started(np.arange(k))
        self.episode_id = np.arange(self._next_episode, self._next_episode + k, dtype=np.int64)
        self._next_episode += k
        self.step_in_episode[:] = 0
        self.returns[:] = 0.0

    def success_rate(self) -> float:
        if not self.recent:
            return 0.0
        return sum(e.outcome == "reached" for e in self.recent) / len(self.recent)

    def step(self, warmup: bool, policy_version: int) -> RolloutStep:
        """One step of every world; ``policy_version`` labels the rows the policy chose
        (the others get -1), and ``warmup`` asks the agent for its warm-up behaviour."""
        obs = self.obs
        decision = self.agent.decide(obs, warmup)
        action = np.clip(decision.action.astype(np.float32), -1.0, 1.0)
        by_policy = decision.controller == int(Controller.POLICY)
        next_obs, reward, terminated, truncated, info = self.envs.step(action)
        k = self.envs.k
        out = RolloutStep(TransitionColumns.of(
            observation=obs,
            action=action,
            reward=reward.astype(np.float32),
            next_observation=info["final_obs"],
            terminal=terminated,
            truncated=truncated,
            episode_id=self.episode_id.copy(),
            step=self.step_in_episode.copy(),
            rho=np.asarray(info["rho"], dtype=np.float32),
            policy_version=np.where(by_policy, policy_version, -1),
            controller=decision.controller,
        ))
        self.controller_steps += np.bincount(decision.controller, minlength=len(Controller))[: len(Controller)]
        self.returns += reward
        self.step_in_episode += 1
        self.env_steps += k
        for i in np.flatnonzero(info["done"]):
            out.finished.append(
                EpisodeSummary(
                    episode_id=int(self.episode_id[i]),
                    world=int(i),
                    rho=float(info["rho"][i]),
                    episode_return=float(self.returns[i]),
                    length=int(self.step_in_episode[i]),
                    outcome=str(info["outcome"][i]),
                )
            )
            self.episode_id[i] = self._next_episode
            self._next_episode += 1
            self.step_in_episode[i] = 0
            self.returns[i] = 0.0
            self.episodes += 1
        if out.finished:
            self.agent.episodes_started(np.array([ep.world for ep in out.finished]))
        self.recent.extend(out.finished)
        self.obs = next_obs
        return out
