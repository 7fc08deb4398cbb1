"""Acting in K worlds: the one rollout path of the serial trainer and the actors.

Each :meth:`Rollout.step` asks the :class:`~scenaug.common.algorithms.interface.Agent` for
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

The bookkeeping of a group of worlds (episode ids, steps, returns, counters,
recent outcomes) is an :class:`EpisodeLedger`: a Rollout keeps one for its K
worlds, and the multi-seed :class:`~scenaug.actors.member_rollout.MemberRollout` one
per member over that member's slice of a shared env.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from scenaug.common.algorithms.interface import Agent
from scenaug.actors.world.batched import BatchedNavEnv
from scenaug.common.wire.columns import TransitionColumns
from scenaug.common.wire.vocabulary import Controller, Outcome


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


class Chosen(NamedTuple):
    """The actions a rollout executes (float32, clipped to [-1, 1]) and who chose them."""

    action: np.ndarray
    controller: np.ndarray


def choose(agent: Agent, obs: np.ndarray, warmup: bool) -> Chosen:
    """The agent's training-time decision for obs (N, dim), as the env gets it."""
    decision = agent.decide(obs, warmup)
    return Chosen(np.clip(decision.action.astype(np.float32), -1.0, 1.0), decision.controller)


class WorldsStep(NamedTuple):
    """What :meth:`BatchedNavEnv.step` reported for a run of worlds, as a ledger reads it."""

    reward: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    final_obs: np.ndarray
    rho: np.ndarray
    outcome: list[str]

    @classmethod
    def of(cls, reward: np.ndarray, terminated: np.ndarray, truncated: np.ndarray, info: dict[str, Any]) -> WorldsStep:
        return cls(reward, terminated, truncated, info["final_obs"], np.asarray(info["rho"]), list(info["outcome"]))

    def part(self, worlds: slice) -> WorldsStep:
        """The same for the worlds ``worlds`` (one member's)."""
        r, te, tr, final, rho, outcome = self
        return WorldsStep(r[worlds], te[worlds], tr[worlds], final[worlds], rho[worlds], outcome[worlds])


class EpisodeLedger:
    """Episode ids, step counts, returns and counters of W worlds (world indices local to them).

    Call sequence: ``begin()`` when every world starts afresh (the first
    episodes, or a switch to new worlds), then ``record(...)`` once per step."""

    def __init__(self, worlds: int, success_window: int = 100) -> None:
        self.worlds = worlds
        self.episode_id = np.zeros(worlds, dtype=np.int64)
        self._next_episode = 0
        self.step_in_episode = np.zeros(worlds, dtype=np.int32)
        self.returns = np.zeros(worlds)
        self.env_steps = 0
        self.episodes = 0
        self.controller_steps = np.zeros(len(Controller), dtype=np.int64)
        """Env steps taken so far by each :class:`Controller` (indexed by its value)."""
        self.recent: deque[EpisodeSummary] = deque(maxlen=success_window)

    def begin(self) -> None:
        """Every world starts a new episode: they take the next W episode ids, so ids stay unique."""
        w = self.worlds
        self.episode_id = np.arange(self._next_episode, self._next_episode + w, dtype=np.int64)
        self._next_episode += w
        self.step_in_episode[:] = 0
        self.returns[:] = 0.0

    def success_rate(self) -> float:
        if not self.recent:
            return 0.0
        return sum(e.outcome == Outcome.REACHED for e in self.recent) / len(self.recent)

    def record(self, obs: np.ndarray, chosen: Chosen, env: WorldsStep, policy_version: int) -> RolloutStep:
        """The W transitions of the step just taken from ``obs``; numbers the episodes it ended."""
        by_policy = chosen.controller == int(Controller.POLICY)
        out = RolloutStep(TransitionColumns.of(
            observation=obs,
            action=chosen.action,
            reward=env.reward.astype(np.float32),
            next_observation=env.final_obs,
            terminal=env.terminated,
            truncated=env.truncated,
            episode_id=self.episode_id.copy(),
            step=self.step_in_episode.copy(),
            rho=np.asarray(env.rho, dtype=np.float32),
            policy_version=np.where(by_policy, policy_version, -1),
            controller=chosen.controller,
        ))  # fmt: skip
        self.controller_steps += np.bincount(chosen.controller, minlength=len(Controller))[: len(Controller)]
        self.returns += env.reward
        self.step_in_episode += 1
        self.env_steps += self.worlds
        for i in np.flatnonzero(env.terminated | env.truncated):
            out.finished.append(self._finish(int(i), env))
        self.recent.extend(out.finished)
        return out

    def _finish(self, i: int, env: WorldsStep) -> EpisodeSummary:
        summary = EpisodeSummary(
            episode_id=int(self.episode_id[i]),
            world=i,
            rho=float(env.rho[i]),
            episode_return=float(self.returns[i]),
            length=int(self.step_in_episode[i]),
            outcome=str(env.outcome[i]),
        )
        self.episode_id[i] = self._next_episode
        self._next_episode += 1
        self.step_in_episode[i] = 0
        self.returns[i] = 0.0
        self.episodes += 1
        return summary


class Rollout:
    """Steps a BatchedNavEnv with an agent's decisions; numbers episodes."""

    def __init__(self, envs: BatchedNavEnv, agent: Agent, success_window: int = 100) -> None:
        self.envs, self.agent = envs, agent
        self.ledger = EpisodeLedger(envs.k, success_window)
        self.obs = envs.reset()
        agent.episodes_started(np.arange(envs.k))
        self.ledger.begin()

    # The ledger's counters, under the names the trainer, the actors and telemetry read.
    @property
    def env_steps(self) -> int:
        return self.ledger.env_steps

    @property
    def episodes(self) -> int:
        return self.ledger.episodes

    @property
    def controller_steps(self) -> np.ndarray:
        """Env steps taken so far by each :class:`Controller` (indexed by its value)."""
        return self.ledger.controller_steps

    @property
    def recent(self) -> deque[EpisodeSummary]:
        return self.ledger.recent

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
        self.agent.episodes_started(np.arange(envs.k))
        self.ledger.begin()

    def success_rate(self) -> float:
        return self.ledger.success_rate()

    def step(self, warmup: bool, policy_version: int) -> RolloutStep:
        """One step of every world; ``policy_version`` labels the rows the policy chose
        (the others get -1), and ``warmup`` asks the agent for its warm-up behaviour."""
        obs = self.obs
        chosen = choose(self.agent, obs, warmup)
        next_obs, reward, terminated, truncated, info = self.envs.step(chosen.action)
        out = self.ledger.record(obs, chosen, WorldsStep.of(reward, terminated, truncated, info), policy_version)
        if out.finished:
            self.agent.episodes_started(np.array([ep.world for ep in out.finished]))
        self.obs = next_obs
        return out
