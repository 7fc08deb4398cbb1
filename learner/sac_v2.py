"""SAC-v2 (Haarnoja et al. 2018b, as in Stable-Baselines3 and CleanRL): the
modern reference point beside the paper's delayed SAC.

Networks: policy π_θ, twin critics Q_φ1, Q_φ2 and their targets Q_φ̄1, Q_φ̄2;
no value network. For a batch {(s_j, a_j, r_j, s'_j, d_j)}_{j=1..B}, with
ã'_j ~ π_θ(·|s'_j) and ã_j ~ π_θ(·|s_j) drawn by reparameterisation:

    y_j      = r_j + γ (1 - d_j) [min_{i=1,2} Q_φ̄i(s'_j, ã'_j) - α log π_θ(ã'_j|s'_j)]
    J_Q(φ_i) = 1/B Σ_j (Q_φi(s_j, a_j) - y_j)²                     i = 1, 2
    J_π(θ)   = 1/B Σ_j [α log π_θ(ã_j|s_j) - min_i Q_φi(s_j, ã_j)]   (critics after their step)
    J(α)     = -1/B Σ_j log α · (log π_θ(ã_j|s_j) + H̄)                (auto_alpha only)

    φ̄_i ← τ φ_i + (1 - τ) φ̄_i

Every call steps φ1, φ2, then θ and α (``sac.policy_delay`` = 1 in the
sacv2_* presets; a larger value delays θ like TD3 and CleanRL's default), then
the targets every ``sac.target_update_every``-th call. The differences from
``scenaug.learner.sac`` are exactly the ones SB3 and CleanRL made: no V net,
a soft target on the twin Qs, the entropy term inside the Q target, and the
policy step seeing the freshly stepped critics. The gradients come from
autograd; dropout masks (``network.policy_dropout``) are honoured in the
training passes, as in the delayed learner.

    >>> learner = SACv2(layout, NetworkConfig(), SACConfig(policy_delay=1), seed=0)  # doctest: +SKIP
    >>> metrics = learner.update(replay.sample(100))                                 # doctest: +SKIP
"""

from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import NetworkConfig, SACConfig
from scenaug.common.errors import CheckpointError
from scenaug.common.networks import Policy, TwinQ, policy_weights, resolve_device
from scenaug.common.seeding import derive_seed
from scenaug.common.wire.columns import TransitionColumns
from scenaug.learner.replay.uniform import Batch
from scenaug.learner.sac import METRIC_NAMES, make_adam

SAC_V2_METRICS: tuple[str, ...] = tuple(name for name in METRIC_NAMES if name != "learner/loss/v")
"""Delayed SAC's metric names less the value loss (the names are defined once, in learner/sac.py)."""


class SACv2:
    """SAC with twin target critics and no value net (see the module docstring)."""

    name = "sac_v2"
    metric_names = SAC_V2_METRICS

    def __init__(self, layout: ObsLayout, net_cfg: NetworkConfig, sac_cfg: SACConfig, seed: int) -> None:
        self.layout, self.net_cfg, self.cfg = layout, net_cfg, sac_cfg
        self.device = resolve_device(sac_cfg.device)
        with torch.random.fork_rng(devices=[]):  # seeded init without touching global RNG
            torch.manual_seed(derive_seed(seed, "init"))
            self.policy = Policy(layout, net_cfg).train().to(self.device)
            self.q = TwinQ(layout, net_cfg).to(self.device)
        self.q_targ = copy.deepcopy(self.q).requires_grad_(False)
        self._q_params: list[torch.Tensor] = list(self.q.parameters())
        self._q_targ_params: list[torch.Tensor] = list(self.q_targ.parameters())
        self.log_alpha = torch.nn.Parameter(torch.tensor(math.log(sac_cfg.alpha), device=self.device))
        self.critic_opt = make_adam(list(self.q.parameters()), sac_cfg.lr)
        self.policy_opt = make_adam(list(self.policy.parameters()), sac_cfg.lr)
        self.alpha_opt = make_adam([self.log_alpha], sac_cfg.lr) if sac_cfg.auto_alpha else None
        self.gen = torch.Generator(self.device).manual_seed(derive_seed(seed, "update"))
        self._updates = 0

    # ---- counters the loops read ---------------------------------------
    @property
    def updates(self) -> int:
        return self._updates

    @property
    def policy_version(self) -> int:
        return self._updates // self.cfg.policy_delay

    @property
    def alpha(self) -> float:
        return float(self.log_alpha.detach().exp()) if self.cfg.auto_alpha else self.cfg.alpha

    def priorities(self) -> None:
        return None

    def observe(self, columns: TransitionColumns, source: str) -> dict[str, float]:
        return {}

    def policy_weights(self) -> dict[str, np.ndarray]:
        return policy_weights(self.policy)

    # ---- the update --------------------------------------------------------
    def _sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """ã ~ π_θ(·|s) with dropout masks and ζ from the update generator."""
        masks = self.policy.dropout_masks(obs.shape[0], self.gen)
        zeta = torch.randn((obs.shape[0], self.policy.act_dim), generator=self.gen, device=self.device)
        mu, log_std = self.policy(obs, masks)
        return self.policy.squash(mu, log_std, zeta)

    def _alpha_now(self) -> float | torch.Tensor:
        return self.log_alpha.detach().exp() if self.cfg.auto_alpha else self.cfg.alpha

    def _critic_step(self, batch: Batch, alpha: float | torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Step φ1, φ2 on J_Q; returns (Q(s, a) of both members, (J_Q1, J_Q2))."""
        s, a, r, s2, d = batch.transitions
        with torch.no_grad():
            a2, log_prob2 = self._sample(s2)
            soft_next = self.q_targ(s2, a2).amin(0) - alpha * log_prob2
            y = r + self.cfg.gamma * (1.0 - d) * soft_next
        q_data = self.q(s, a)
        losses = torch.stack([F.mse_loss(q_data[0], y), F.mse_loss(q_data[1], y)])
        self.critic_opt.zero_grad(set_to_none=True)
        losses.sum().backward()
        self.critic_opt.step()
        return q_data.detach(), losses.detach()

    def _policy_step(self, obs: torch.Tensor, alpha: float | torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Step θ (and α) on J_π (and J(α)); returns (J_π, log π(ã|s))."""
        a_new, log_prob = self._sample(obs)
        loss_policy = (alpha * log_prob - self.q(obs, a_new).amin(0)).mean()
        self.policy_opt.zero_grad(set_to_none=True)
        loss_policy.backward(inputs=list(self.policy.parameters()))
        self.policy_opt.step()
        if self.alpha_opt is not None:
            loss_alpha = -(self.log_alpha * (log_prob.detach() + self.cfg.target_entropy)).mean()
            self.alpha_opt.zero_grad(set_to_none=True)
            loss_alpha.backward()
            self.alpha_opt.step()
        return loss_policy.detach(), log_prob.detach()

    def update(self, batch: Batch) -> dict[str, float]:
        """One SAC-v2 step; returns metrics (one device sync)."""
        if batch.obs.device != self.device:
            batch = batch.to(self.device)
        self._updates += 1
        alpha = self._alpha_now()
        q_data, (loss_q1, loss_q2) = self._critic_step(batch, alpha)
        update_policy = self._updates % self.cfg.policy_delay == 0
        loss_policy, log_prob = (
            self._policy_step(batch.obs, alpha) if update_policy else (torch.zeros(()), torch.zeros(1))
        )
        if self._updates % self.cfg.target_update_every == 0:
            with torch.no_grad():
                torch._foreach_lerp_(self._q_targ_params, self._q_params, self.cfg.tau)
        values = [loss_q1, loss_q2, loss_policy, q_data.mean(), -log_prob.mean(), self.log_alpha.detach().exp()]
        metrics = dict(zip(SAC_V2_METRICS, torch.stack(values).tolist()))
        if not self.cfg.auto_alpha:
            metrics["learner/alpha"] = self.cfg.alpha
        metrics["learner/policy/updated"] = 1.0 if update_policy else 0.0
        return metrics

    # ---- checkpoints ---------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Networks, optimisers, α, the counter and the generator (weights_only-loadable)."""
        optim = {"critic": self.critic_opt.state_dict(), "policy": self.policy_opt.state_dict()}
        if self.alpha_opt is not None:
            optim["alpha"] = self.alpha_opt.state_dict()
        return {
            "algorithm": self.name,
            "policy": self.policy.state_dict(),
            "q": self.q.state_dict(),
            "q_targ": self.q_targ.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "optim": optim,
            "updates": self._updates,
            "gen": self.gen.get_state(),
            "auto_alpha": self.cfg.auto_alpha,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore ``state_dict()`` output; one-line CheckpointError on any mismatch."""
        try:
            if state.get("algorithm") != self.name:
                raise CheckpointError(f"sac_v2: checkpoint is of algorithm {state.get('algorithm', 'delayed_sac')!r}")
            if bool(state["auto_alpha"]) != self.cfg.auto_alpha:
                raise CheckpointError(f"sac_v2: checkpoint has auto_alpha={state['auto_alpha']}, config has {self.cfg.auto_alpha}")
            for name in ("policy", "q", "q_targ"):
                getattr(self, name).load_state_dict(state[name])
            with torch.no_grad():
                self.log_alpha.copy_(state["log_alpha"])
            self.critic_opt.load_state_dict(state["optim"]["critic"])
            self.policy_opt.load_state_dict(state["optim"]["policy"])
            if self.alpha_opt is not None:
                self.alpha_opt.load_state_dict(state["optim"]["alpha"])
            self.gen.set_state(state["gen"].cpu())
            self._updates = int(state["updates"])
        except KeyError as exc:
            raise CheckpointError(f"sac_v2: checkpoint lacks {exc}") from exc
        except (RuntimeError, ValueError) as exc:
            if isinstance(exc, CheckpointError):
                raise
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise CheckpointError(f"sac_v2: checkpoint does not fit this learner: {first}") from exc
