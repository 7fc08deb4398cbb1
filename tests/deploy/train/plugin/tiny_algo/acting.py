"""The plugin's acting half: the PID guide in the warm-up, else its policy plus Gaussian noise."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import numpy.typing as npt
import torch

from scenaug.common.algorithms.interface import Decision, controllers
from scenaug.common.algorithms.pid import pid_action
from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import Config
from scenaug.common.wire.vocabulary import Controller
from tiny_algo.networks import TinyPolicy


class TinyAgent:
    def __init__(self, cfg: Config, layout: ObsLayout, seed: int) -> None:
        self.cfg, self.layout, self.rng = cfg, layout, np.random.default_rng(seed)
        self.policy = TinyPolicy(layout)

    def load_weights(self, weights: Mapping[str, np.ndarray]) -> None:
        self.policy.load_weights(dict(weights))

    @torch.no_grad()
    def act(self, obs: npt.NDArray[np.floating], deterministic: bool) -> np.ndarray:
        action = self.policy(torch.as_tensor(np.asarray(obs, dtype=np.float32))).numpy()
        if not deterministic:
            action = np.clip(action + 0.1 * self.rng.standard_normal(action.shape), -1.0, 1.0)
        return action.astype(np.float32)

    def decide(self, obs: npt.NDArray[np.floating], warmup: bool) -> Decision:
        k = int(np.shape(obs)[0])
        if warmup:
            return Decision(pid_action(obs, self.layout, self.cfg.warmup), controllers(k, Controller.PID))
        return Decision(self.act(obs, deterministic=False), controllers(k, Controller.POLICY))

    def episodes_started(self, worlds: npt.NDArray[np.intp]) -> None:
        """Independent noise: no per-episode state."""
