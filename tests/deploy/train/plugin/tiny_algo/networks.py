"""The plugin's one network: a ← tanh(W (s / upper limits) + b), shared by both halves."""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from scenaug.common.augment import ObsLayout
from scenaug.common.errors import WeightsError


class TinyPolicy(nn.Module):
    def __init__(self, layout: ObsLayout) -> None:
        super().__init__()
        self.scale: torch.Tensor
        self.register_buffer("scale", torch.from_numpy(1.0 / layout.upper_limits()).float())
        self.linear = nn.Linear(layout.dim, 2)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.linear(obs * self.scale))

    def weights(self) -> dict[str, np.ndarray]:
        return {k: v.detach().cpu().numpy().astype(np.float32).copy() for k, v in self.state_dict().items()}

    def load_weights(self, weights: dict[str, np.ndarray]) -> None:
        if set(weights) != set(self.state_dict()):
            raise WeightsError(f"tiny_linear weights: tensors {sorted(weights)}")
        self.load_state_dict({k: torch.from_numpy(np.asarray(v, dtype=np.float32)) for k, v in weights.items()})
