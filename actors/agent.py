"""The agents: what an actor runs of each algorithm (the acting half of Acme's
learner/actor split; the interface is :class:`scenaug.common.agent.Agent`).

Every process that acts builds its agent here, from the config, and loads the
learner's published weights into it: the actors, the evaluator, ``scenaug
eval`` and the serial trainer, which loads its own learner's weights whenever
the policy version changes, exactly as an actor does. Evaluation uses
``act(obs, deterministic=True)``: the policy alone, no noise and no guide.

    agent = make_agent(cfg, layout, seed)
    agent.load_weights(algorithm.policy_weights())
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import numpy.typing as npt
import torch

from scenaug.actors.pid import pid_action
from scenaug.common.augment import ObsLayout
from scenaug.common.agent import Agent, Decision, controllers
from scenaug.common.config.sections import Config, WarmupConfig
from scenaug.common.networks import Policy, build_policy, load_policy_weights
from scenaug.common.wire.vocabulary import Controller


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
