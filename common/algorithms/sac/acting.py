"""SAC's acting half (delayed SAC and SAC-v2 alike): the policy network and the PID
guide, nothing of the learning half (``interface.make_agent`` builds it)."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import numpy.typing as npt
import torch

from scenaug.common.algorithms.interface import Decision, controllers
from scenaug.common.algorithms.pid import pid_action
from scenaug.common.augment import ObsLayout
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


def make_agent(cfg: Config, layout: ObsLayout, seed: int) -> SACAgent:
    """A SAC agent with a freshly initialised policy; ``seed`` seeds its exploration noise."""
    policy = build_policy(layout, cfg.network).eval()
    return SACAgent(policy, torch.Generator().manual_seed(seed), layout, cfg.warmup)
