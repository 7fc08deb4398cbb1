"""The plugin's learning half: one SGD step of behaviour cloning, min_θ 1/B Σ_j |tanh(W s_j + b) - a_j|²."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from scenaug.common.algorithms.interface import Batch
from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import Config
from scenaug.common.errors import CheckpointError
from scenaug.common.wire.columns import TransitionColumns
from tiny_algo.networks import TinyPolicy


class TinyLinear:
    name = "tiny_linear"
    metric_names = ("learner/loss/imitation",)

    def __init__(self, cfg: Config, layout: ObsLayout, seed: int) -> None:
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            self.policy = TinyPolicy(layout)
        self.opt = torch.optim.SGD(self.policy.parameters(), lr=cfg.sac.lr)
        self._updates = 0

    @property
    def updates(self) -> int:
        return self._updates

    @property
    def policy_version(self) -> int:
        return self._updates

    def update(self, batch: Batch) -> dict[str, float]:
        loss = (self.policy(batch.obs) - batch.act).square().mean()
        self.opt.zero_grad()
        loss.backward()
        self.opt.step()
        self._updates += 1
        return {"learner/loss/imitation": float(loss)}

    def priorities(self) -> np.ndarray | None:
        return None

    def observe(self, columns: TransitionColumns, source: str) -> dict[str, float]:
        return {}

    def policy_weights(self) -> dict[str, np.ndarray]:
        return self.policy.weights()

    def state_dict(self) -> dict[str, Any]:
        return {"algorithm": self.name, "policy": self.policy.state_dict(), "opt": self.opt.state_dict(),
                "updates": self._updates}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if state.get("algorithm") != self.name:
            raise CheckpointError(f"tiny_linear: checkpoint is of algorithm {state.get('algorithm')!r}")
        self.policy.load_state_dict(state["policy"])
        self.opt.load_state_dict(state["opt"])
        self._updates = int(state["updates"])
