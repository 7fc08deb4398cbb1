"""What an actor runs of an algorithm: the acting half of Acme's learner/actor split.

An :class:`Agent` turns observations into actions from numpy, loads the
weights the learner publishes, and says which controller chose each action.
The learner's :class:`~scenaug.learner.algorithm.Algorithm` owns training;
the agent owns acting, with the same code in every process that acts:

* an actor builds one from the config (:func:`make_agent`) and loads each
  PolicyWeights message into it;
* the serial trainer asks its algorithm for an agent bound to the live
  networks (``algorithm.agent()``), so no weights are copied per update;
* evaluation uses ``act(obs, deterministic=True)``: the policy alone, no
  exploration noise and no guide.

Call sequence in a rollout over K worlds::

    agent = make_agent(cfg, layout, seed)
    agent.load_weights(weights)                      # name -> float32 array, from the wire
    decision = agent.decide(obs, warmup=False)       # (K, 2) actions and (K,) controllers
    agent.episodes_started(np.array([3]))            # world 3 began a new episode
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import NamedTuple, Protocol

import numpy as np
import numpy.typing as npt
import torch

from scenaug.actors.pid import pid_action
from scenaug.common.augment import ObsLayout
from scenaug.common.config import Config, WarmupConfig
from scenaug.common.networks import Policy, build_policy, load_policy_weights
from scenaug.common.wire.vocabulary import Controller


class Decision(NamedTuple):
    """What a rollout executes in K worlds, and who chose it."""

    action: npt.NDArray[np.float32]
    """(K, 2) normalised (v, ω) in [-1, 1]."""
    controller: npt.NDArray[np.int32]
    """(K,) :class:`Controller` values."""


class Agent(Protocol):
    """The acting side of an algorithm (see the module docstring)."""

    def load_weights(self, weights: Mapping[str, np.ndarray]) -> None:
        """Load published weights; raises WeightsError when they do not fit."""
        ...

    def act(self, obs: npt.NDArray[np.floating], deterministic: bool) -> np.ndarray:
        """The policy's own action(s) for obs (dim,) or (N, dim): tanh(μ) when deterministic."""
        ...

    def decide(self, obs: npt.NDArray[np.floating], warmup: bool) -> Decision:
        """The training-time actions for K worlds (exploration, guides, switches)."""
        ...

    def episodes_started(self, worlds: npt.NDArray[np.intp]) -> None:
        """Reset whatever per-episode state these worlds hold (noise processes, held switches)."""
        ...


def controllers(k: int, who: Controller) -> npt.NDArray[np.int32]:
    """K copies of one controller, as the ``controller`` column wants them."""
    return np.full(k, int(who), dtype=np.int32)


class SACAgent:
    """A SAC policy (delayed SAC and SAC-v2 alike): the PID guide during the
    warm-up, else a sample of π(·|s); deterministic acting gives tanh(μ)."""

    def __init__(self, policy: Policy, generator: torch.Generator, layout: ObsLayout, warmup: WarmupConfig) -> None:
        self.policy, self.generator, self.layout, self.warmup_cfg = policy, generator, layout, warmup

    def load_weights(self, weights: Mapping[str, np.ndarray]) -> None:
        load_policy_weights(self.policy, dict(weights))

    def act(self, obs: npt.NDArray[np.floating], deterministic: bool) -> np.ndarray:
        return self.policy.act(obs, deterministic, self.generator)

    def decide(self, obs: npt.NDArray[np.floating], warmup: bool) -> Decision:
        k = int(np.shape(obs)[0])
        if warmup:
            return Decision(pid_action(obs, self.layout, self.warmup_cfg), controllers(k, Controller.PID))
        return Decision(self.act(obs, deterministic=False), controllers(k, Controller.POLICY))

    def episodes_started(self, worlds: npt.NDArray[np.intp]) -> None:
        """SAC explores with independent Gaussian noise: no per-episode state."""


def make_agent(cfg: Config, layout: ObsLayout, seed: int) -> Agent:
    """The agent of ``cfg.algorithm.name`` with freshly initialised weights
    (an actor loads the learner's before its first policy step); ``seed``
    seeds its exploration noise."""
    if cfg.algorithm.name == "ddpg_sg":
        from scenaug.actors.ddpg_sg import make_ddpg_sg_agent  # the guided DDPG agent and its controllers

        return make_ddpg_sg_agent(cfg, layout, seed)
    policy = build_policy(layout, cfg.network).eval()
    return SACAgent(policy, torch.Generator().manual_seed(seed), layout, cfg.warmup)
