"""Policy, value and twin-Q networks of delayed SAC (paper §IV-A, Fig. 2).

Every network has ``NetworkConfig.hidden_layers`` (3) dense hidden layers of
``hidden_units`` (100) with leaky ReLU, as in the authors' code. Inputs are
normalised inside the network by the observation layout's known limits (a
registered buffer), so no raw metres reach the first layer and actors and the
learner cannot disagree on the scaling.

Only what an actor needs too lives here: module definitions, acting,
sampling and the weight wire format. The learner's fast path
(``scenaug.common.algorithms.sac.fused``) trains these same modules with hand-written
backward passes; the plain autograd learner (``scenaug.common.algorithms.sac.reference``)
trains them as they are.

The policy lives in ``common/`` because both sides need it: actors act with it
from numpy, the learner trains it. Call sequence on an actor::

    policy = build_policy(layout, net_cfg)
    load_policy_weights(policy, weights)           # from the wire
    action = policy.act(obs, deterministic=False, generator=gen)

Acting always runs with dropout off (eval behaviour), stochastic or not:
dropout is a regulariser of the training forward passes (the authors' TF code
feeds it only in training ops), and exploration comes from the Gaussian noise.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
import torch
import torch.nn.functional as F
from torch import nn

from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import NetworkConfig
from scenaug.common.errors import WeightsError
from scenaug.common.wire.columns import ACTION_DIM


_LOG_2 = math.log(2.0)
_HALF_LOG_2PI = 0.5 * math.log(2.0 * math.pi)


def resolve_device(device: str) -> torch.device:
    """'auto' picks CUDA when available; 'cpu' and 'cuda' are taken literally."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


def _obs_scale(layout: ObsLayout) -> torch.Tensor:
    return torch.from_numpy(1.0 / layout.upper_limits()).to(torch.float32)


def _init_linear_(weight: torch.Tensor, bias: torch.Tensor, fan_in: int) -> None:
    """torch.nn.Linear's default init, U(-1/sqrt(fan_in), 1/sqrt(fan_in)), so the
    stacked twin-Q layers start exactly like two separate nn.Linear stacks."""
    bound = 1.0 / math.sqrt(fan_in)
    with torch.no_grad():
        weight.uniform_(-bound, bound)
        bias.uniform_(-bound, bound)


def draw_dropout_words(
    n_words: int, generator: torch.Generator | None, device: torch.device, out: torch.Tensor | None = None
) -> torch.Tensor:
    """⌈n_words / 4⌉ uniform int64 draws (4 random 16-bit words each) from
    ``generator``, into ``out`` when given: the one RNG call of
    ``Policy.dropout_masks``, shared with the learners that stack many seeds and
    must consume each seed's generator exactly as the single learner does."""
    return torch.randint(
        -(2**63), 2**63 - 1, (-(-n_words // 4),), dtype=torch.int64, device=device, generator=generator, out=out
    )


def dropout_masks_from_words(
    words: torch.Tensor, n_words: int, dropout: float, out: torch.Tensor | None = None
) -> torch.Tensor:
    """Masks (..., n_words) of 0 or 1/keep from ``draw_dropout_words`` output
    (..., ⌈n_words / 4⌉), into float32 ``out`` when given: a unit is kept when
    its word is below round(keep * 2^16)."""
    keep = 1.0 - dropout
    bits = words.view(torch.int16)[..., :n_words]
    masks = bits.float() if out is None else out.copy_(bits)  # exact; a float compare is ~4x an int16 one
    return masks.lt_(round(keep * 65536) - 32768).mul_(1.0 / keep)


class Policy(nn.Module):
    """Squashed Gaussian policy a = tanh(μ_θ(s) + σ_θ(s) ⊙ ζ), ζ ~ N(0, I).

    log π(a|s) = Σ_j [log N(u_j; μ_j, σ_j) - log(1 - tanh² u_j)],  u = μ + σ ⊙ ζ.

    Dropout (``policy_dropout``) follows each hidden activation when the module
    is in training mode. It draws its mask from the caller's generator, so a
    training step is a pure function of the generator state.
    """

    def __init__(self, layout: ObsLayout, cfg: NetworkConfig) -> None:
        super().__init__()
        self.obs_dim = layout.dim
        self.act_dim = ACTION_DIM
        self.dropout = cfg.policy_dropout
        self.slope = cfg.leaky_relu_slope
        self.log_std_min = cfg.log_std_min
        self.log_std_max = cfg.log_std_max
        self.units = cfg.hidden_units
        self.obs_scale: torch.Tensor
        self.register_buffer("obs_scale", _obs_scale(layout))
        sizes = [layout.dim] + [cfg.hidden_units] * cfg.hidden_layers
        self.hidden = nn.ModuleList(nn.Linear(i, o) for i, o in zip(sizes[:-1], sizes[1:]))
        self.head = nn.Linear(cfg.hidden_units, 2 * ACTION_DIM)
        """One layer gives [μ, log σ]: one matmul instead of two."""

    def forward(self, obs: torch.Tensor, masks: torch.Tensor | None = None) -> tuple[torch.Tensor, torch.Tensor]:
        """(μ, log σ) of the pre-tanh Gaussian; ``masks`` from ``dropout_masks``
        (None: no dropout) multiply the hidden activations."""
        h = obs * self.obs_scale
        for i, layer in enumerate(self.hidden):
            h = F.leaky_relu(layer(h), self.slope)
            if masks is not None:
                h = h * masks[i]
        mu, log_std = self.head(h).chunk(2, dim=-1)
        return mu, log_std.clamp(self.log_std_min, self.log_std_max)

    def dropout_masks(self, batch: int, generator: torch.Generator | None = None) -> torch.Tensor | None:
        """Inverted-dropout masks (layers, batch, units) of values 0 or 1/keep, or
        None when policy_dropout is 0.

        One draw of random 16-bit words for all layers instead of a Bernoulli
        call per layer: about 4x cheaper on CPU, where per-element RNG cost
        dominates these small layers. A unit is kept when its word is below
        round(keep * 2^16), so the keep probability is exact to 2^-17.
        """
        if self.dropout <= 0.0:
            return None
        n_words = len(self.hidden) * batch * self.units
        words = draw_dropout_words(n_words, generator, self.obs_scale.device)
        return dropout_masks_from_words(words, n_words, self.dropout).view(len(self.hidden), batch, self.units)

    @staticmethod
    def squash(mu: torch.Tensor, log_std: torch.Tensor, zeta: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """a = tanh(u), u = μ + σ ⊙ ζ, and log π(a|s) by change of variables.

        Per dimension j, with ζ_j = (u_j - μ_j)/σ_j known exactly and the stable
        log(1 - tanh² u) = 2 (log 2 - u - softplus(-2u)):

            log N(u_j; μ_j, σ_j) - log(1 - tanh² u_j)
              = 2 (u_j + softplus(-2 u_j) - log σ_j / 2 - ζ_j² / 4) - log(2π)/2 - 2 log 2

        Written this way it is 8 small kernels instead of ~15: per-op overhead,
        not arithmetic, is what a batch of 100 pays on CPU.
        """
        u = torch.addcmul(mu, log_std.exp(), zeta)
        t = torch.addcmul(u + F.softplus(-2.0 * u), zeta, zeta, value=-0.25) - 0.5 * log_std
        log_prob = 2.0 * t.sum(-1) - mu.shape[-1] * (_HALF_LOG_2PI + 2.0 * _LOG_2)
        return torch.tanh(u), log_prob

    def sample(
        self, obs: torch.Tensor, generator: torch.Generator | None = None, dropout: bool | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Reparameterised (a, log π(a|s)); a has grad w.r.t. θ. ``dropout``
        defaults to self.training; all randomness comes from ``generator``."""
        use_dropout = self.training if dropout is None else dropout
        masks = self.dropout_masks(obs.shape[0], generator) if use_dropout and obs.dim() == 2 else None
        mu, log_std = self(obs, masks)
        zeta = torch.randn(mu.shape, generator=generator, device=mu.device, dtype=mu.dtype)
        return self.squash(mu, log_std, zeta)

    @torch.no_grad()
    def act(
        self,
        obs: npt.NDArray[np.floating],
        deterministic: bool,
        generator: torch.Generator | None = None,
    ) -> np.ndarray:
        """Action(s) in [-1, 1] for obs of shape (dim,) or (N, dim), as float32 numpy.

        Dropout is always off here (see the module docstring). ``deterministic``
        gives tanh(μ) (evaluation); otherwise a sample using ``generator``, which
        must live on the policy's device.
        """
        device = self.obs_scale.device
        x = torch.as_tensor(np.asarray(obs, dtype=np.float32), device=device)
        if x.shape[-1] != self.obs_dim or x.dim() not in (1, 2):
            raise ValueError(f"obs must be ({self.obs_dim},) or (N, {self.obs_dim}), got {tuple(x.shape)}")
        if deterministic:
            a = torch.tanh(self(x)[0])
        else:
            a = self.sample(x, generator, dropout=False)[0]
        return a.cpu().numpy()


class ValueNet(nn.Module):
    """State value V_ψ(s): normalised s → 3 × (dense, leaky ReLU) → scalar."""

    def __init__(self, layout: ObsLayout, cfg: NetworkConfig) -> None:
        super().__init__()
        self.slope = cfg.leaky_relu_slope
        self.obs_scale: torch.Tensor
        self.register_buffer("obs_scale", _obs_scale(layout))
        sizes = [layout.dim] + [cfg.hidden_units] * cfg.hidden_layers
        self.hidden = nn.ModuleList(nn.Linear(i, o) for i, o in zip(sizes[:-1], sizes[1:]))
        self.out = nn.Linear(cfg.hidden_units, 1)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """V(s), shape (B,)."""
        h = obs * self.obs_scale
        for layer in self.hidden:
            h = F.leaky_relu(layer(h), self.slope)
        return self.out(h).squeeze(-1)


class TwinQ(nn.Module):
    """Both Q_φ1 and Q_φ2 in one module with stacked weights.

    Member i of layer l holds W_l[i] (in, out), so a layer of both members is one
    ``torch.baddbmm`` on (2, B, in). The first layer is split into an observation
    part and an action part, so that the learner's fused critic can share
    s·W_s + b between Q(s, a) and Q(s, ã).
    """

    def __init__(self, layout: ObsLayout, cfg: NetworkConfig, members: int = 2) -> None:
        super().__init__()
        self.members = members
        self.slope = cfg.leaky_relu_slope
        self.obs_dim = layout.dim
        self.obs_scale: torch.Tensor
        self.register_buffer("obs_scale", _obs_scale(layout))
        h, g = cfg.hidden_units, members
        fan_in = layout.dim + ACTION_DIM
        w_in, b_in = torch.empty(g, fan_in, h), torch.empty(g, 1, h)
        _init_linear_(w_in, b_in, fan_in)
        self.w_obs = nn.Parameter(w_in[:, : layout.dim].contiguous())
        self.w_act = nn.Parameter(w_in[:, layout.dim :].contiguous())
        self.b_in = nn.Parameter(b_in)
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for out_units in [h] * (cfg.hidden_layers - 1) + [1]:
            w, b = torch.empty(g, h, out_units), torch.empty(g, 1, out_units)
            _init_linear_(w, b, h)
            self.weights.append(nn.Parameter(w))
            self.biases.append(nn.Parameter(b))

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """Q_i(s, a) for every member i, shape (g, B)."""
        x = (obs * self.obs_scale).expand(self.members, *obs.shape)
        h = torch.baddbmm(torch.baddbmm(self.b_in, x, self.w_obs), act.expand(self.members, *act.shape), self.w_act)
        for w, b in zip(self.weights, self.biases):
            h = torch.baddbmm(b, F.leaky_relu(h, self.slope), w)
        return h.squeeze(-1)

    def member(self, i: int, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """Q_i(s, a) of one member with plain matmuls (a reference for tests)."""
        h = torch.cat([obs * self.obs_scale, act], -1)
        w = torch.cat([self.w_obs[i], self.w_act[i]], 0)
        h = F.leaky_relu(h @ w + self.b_in[i], self.slope)
        for j, (w, b) in enumerate(zip(self.weights, self.biases)):
            h = h @ w[i] + b[i]
            if j < len(self.weights) - 1:
                h = F.leaky_relu(h, self.slope)
        return h.squeeze(-1)


def build_policy(layout: ObsLayout, cfg: NetworkConfig) -> Policy:
    """The policy network actors and the learner share, on CPU in eval mode."""
    return Policy(layout, cfg).eval()


def policy_weights(policy: nn.Module) -> dict[str, np.ndarray]:
    """Every tensor of the policy (parameters and the obs-scale buffer) as float32
    numpy, keyed by state-dict name: the wire format of weights, nothing pickled."""
    return {k: v.detach().to("cpu", torch.float32).numpy().copy() for k, v in policy.state_dict().items()}


def load_policy_weights(policy: nn.Module, weights: dict[str, np.ndarray]) -> None:
    """Validate then copy weights into ``policy``; nothing is copied on error.

    Raises WeightsError naming the bad tensor: a missing or unexpected name, a
    wrong shape or dtype, a non-finite value, or an obs_scale that differs from
    this side's layout (actor and learner built from different configs).
    """
    own = policy.state_dict()
    missing = sorted(set(own) - set(weights))
    extra = sorted(set(weights) - set(own))
    if missing:
        raise WeightsError(f"policy weights: missing tensor {missing[0]!r} ({len(missing)} missing)")
    if extra:
        raise WeightsError(f"policy weights: unexpected tensor {extra[0]!r}")
    for name, target in own.items():
        arr = weights[name]
        if not isinstance(arr, np.ndarray):
            raise WeightsError(f"policy weights: {name!r} is {type(arr).__name__}, expected a numpy array")
        if arr.dtype != np.float32:
            raise WeightsError(f"policy weights: {name!r} has dtype {arr.dtype}, expected float32")
        if tuple(arr.shape) != tuple(target.shape):
            raise WeightsError(
                f"policy weights: {name!r} has shape {tuple(arr.shape)}, expected {tuple(target.shape)}"
            )
        if not np.isfinite(arr).all():
            raise WeightsError(f"policy weights: {name!r} has non-finite values")
    if not np.array_equal(weights["obs_scale"], own["obs_scale"].cpu().numpy()):
        raise WeightsError("policy weights: 'obs_scale' differs: actor and learner use different observation limits")
    with torch.no_grad():
        for name, target in own.items():
            target.copy_(torch.tensor(weights[name]))  # a copy: arrays from the wire are read-only
