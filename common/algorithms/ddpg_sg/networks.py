"""DDPG_SG's shared networks: the deterministic actor μ_θ and the switch π_ω (Xie et al. 2020).

Both sides need them: the learner trains them, the agent acts with them. Each
is an MLP like our other networks (``NetworkConfig.hidden_layers`` dense layers
of ``hidden_units``, leaky ReLU, input scaled by the layout's limits):

    μ_θ(s)      = tanh(W_out h_L(s) + b_out)          ∈ [-1, 1]²   (normalised (v, ω))
    π_ω(c | s)  = softmax(W_c h_L(s) + b_c)_c         c ∈ {POLICY, PID, OBSTACLE_AVOIDANCE}
    h_0(s) = s ⊙ (1 / upper_limits),  h_l = leaky_relu(W_l h_{l-1} + b_l)

Output layers start in U(-3e-3, 3e-3) (Lillicrap et al. 2016, and Xie's code),
so μ starts near (0, 0) and π_ω near uniform over the three controllers.

Wire format of the published weights (what ``DDPGSG.policy_weights`` gives and
``DDPGSGAgent.load_weights`` takes), every value float32::

    actor/<state-dict name>     μ_θ
    switch/<state-dict name>    π_ω
    schedule/env_steps          shape (1,): the learner's env-step count T, which the
                                agent's noise and forced-switching schedules read
                                (exact to 2^24 steps; beyond, off by a step or two)

    >>> import numpy as np
    >>> from scenaug.common.config.sections import EnvConfig, NetworkConfig
    >>> from scenaug.common.augment import ObsLayout
    >>> layout = ObsLayout.from_env(EnvConfig())
    >>> actor, switch = DDPGActor(layout, NetworkConfig()), SwitchNet(layout, NetworkConfig())
    >>> w = ddpg_weights(actor, switch, env_steps=7)
    >>> load_ddpg_weights(actor, switch, w)
    7
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as F
from torch import nn

from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import NetworkConfig
from scenaug.common.errors import WeightsError
from scenaug.common.networks import _obs_scale, load_policy_weights, policy_weights
from scenaug.common.wire.vocabulary import Controller
from scenaug.common.wire.columns import ACTION_DIM

N_CONTROLLERS = len(Controller)
ACTOR_PREFIX, SWITCH_PREFIX = "actor/", "switch/"
ENV_STEPS_KEY = "schedule/env_steps"
OUT_INIT = 3e-3
"""Half-width of the uniform init of output layers."""


class _Trunk(nn.Module):
    """Normalised input, then ``hidden_layers`` × (dense, leaky ReLU), then a small-init head."""

    def __init__(self, layout: ObsLayout, cfg: NetworkConfig, out_dim: int) -> None:
        super().__init__()
        self.obs_dim, self.slope = layout.dim, cfg.leaky_relu_slope
        self.obs_scale: torch.Tensor
        self.register_buffer("obs_scale", _obs_scale(layout))
        sizes = [layout.dim] + [cfg.hidden_units] * cfg.hidden_layers
        self.hidden = nn.ModuleList(nn.Linear(i, o) for i, o in zip(sizes[:-1], sizes[1:]))
        self.head = nn.Linear(cfg.hidden_units, out_dim)
        nn.init.uniform_(self.head.weight, -OUT_INIT, OUT_INIT)
        nn.init.uniform_(self.head.bias, -OUT_INIT, OUT_INIT)

    def features(self, obs: torch.Tensor) -> torch.Tensor:
        h = obs * self.obs_scale
        for layer in self.hidden:
            h = F.leaky_relu(layer(h), self.slope)
        return self.head(h)

    def as_input(self, obs: npt.NDArray[np.floating]) -> torch.Tensor:
        """obs (dim,) or (N, dim) as a float32 tensor on this module's device."""
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=self.obs_scale.device)
        if x.shape[-1] != self.obs_dim or x.dim() not in (1, 2):
            raise ValueError(f"obs must be ({self.obs_dim},) or (N, {self.obs_dim}), got {tuple(x.shape)}")
        return x


class DDPGActor(_Trunk):
    """The deterministic policy a = μ_θ(s) ∈ [-1, 1]²."""

    def __init__(self, layout: ObsLayout, cfg: NetworkConfig) -> None:
        super().__init__(layout, cfg, ACTION_DIM)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self.features(obs))

    @torch.no_grad()
    def act(self, obs: npt.NDArray[np.floating]) -> np.ndarray:
        """μ_θ(s) as float32 numpy, for obs (dim,) or (N, dim)."""
        return self(self.as_input(obs)).cpu().numpy()


class SwitchNet(_Trunk):
    """The switch π_ω(c | s) over :class:`Controller` values (logits in controller order)."""

    def __init__(self, layout: ObsLayout, cfg: NetworkConfig) -> None:
        super().__init__(layout, cfg, N_CONTROLLERS)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """log π_ω(· | s), shape (..., 3)."""
        return F.log_softmax(self.features(obs), dim=-1)

    @torch.no_grad()
    def probabilities(self, obs: npt.NDArray[np.floating]) -> np.ndarray:
        """π_ω(· | s) as float64 numpy (rows sum to 1 for numpy's sampler)."""
        p = self(self.as_input(obs)).exp().double().cpu().numpy()
        return p / p.sum(-1, keepdims=True)


def ddpg_weights(actor: DDPGActor, switch: SwitchNet, env_steps: int) -> dict[str, np.ndarray]:
    """The published tensors (see the module docstring)."""
    out = {ACTOR_PREFIX + k: v for k, v in policy_weights(actor).items()}
    out.update({SWITCH_PREFIX + k: v for k, v in policy_weights(switch).items()})
    out[ENV_STEPS_KEY] = np.array([env_steps], dtype=np.float32)
    return out


def load_ddpg_weights(actor: DDPGActor, switch: SwitchNet, weights: dict[str, np.ndarray]) -> int:
    """Validate and load both networks; returns the published env-step count T.
    Raises WeightsError (nothing loaded) when a name, shape, dtype or value does not fit."""
    parts: dict[str, dict[str, np.ndarray]] = {ACTOR_PREFIX: {}, SWITCH_PREFIX: {}}
    for name, arr in weights.items():
        prefix = next((p for p in parts if name.startswith(p)), None)
        if prefix is None and name != ENV_STEPS_KEY:
            raise WeightsError(f"ddpg_sg weights: unexpected tensor {name!r}")
        if prefix is not None:
            parts[prefix][name[len(prefix):]] = arr
    steps = weights.get(ENV_STEPS_KEY)
    if not isinstance(steps, np.ndarray) or steps.shape != (1,) or not np.isfinite(steps).all() or steps[0] < 0:
        raise WeightsError(f"ddpg_sg weights: {ENV_STEPS_KEY!r} must be a (1,) array of a count >= 0")
    # Each load validates before it copies; checking the switch first makes the pair all or nothing.
    _check_only(switch, parts[SWITCH_PREFIX], "switch")
    try:
        load_policy_weights(actor, parts[ACTOR_PREFIX])
    except WeightsError as err:
        raise WeightsError(f"ddpg_sg actor {err}") from None
    load_policy_weights(switch, parts[SWITCH_PREFIX])
    return int(steps[0])


def _check_only(module: nn.Module, weights: dict[str, np.ndarray], what: str) -> None:
    """Run the loader's validation on a throw-away copy, so that two modules load all or nothing."""
    scratch = {k: v.detach().clone() for k, v in module.state_dict().items()}
    try:
        load_policy_weights(module, weights)
    except WeightsError as err:
        raise WeightsError(f"ddpg_sg {what} {err}") from None
    finally:
        module.load_state_dict(scratch)
