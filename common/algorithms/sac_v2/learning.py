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
``scenaug.common.algorithms.sac.learning`` are exactly the ones SB3 and CleanRL made: no V net,
a soft target on the twin Qs, the entropy term inside the Q target, and the
policy step seeing the freshly stepped critics. The gradients come from
autograd; dropout masks (``network.policy_dropout``) are honoured in the
training passes, as in the delayed learner. Counters, α, acting, weights and
the checkpoint format are delayed SAC's (``SACBase``), with SAC-v2's networks.

    >>> learner = SACv2(layout, NetworkConfig(), SACConfig(policy_delay=1), seed=0)  # doctest: +SKIP
    >>> metrics = learner.update(replay.sample(100))                                 # doctest: +SKIP
"""

from __future__ import annotations

import copy

import torch
import torch.nn.functional as F

from scenaug.common.algorithms.interface import Batch
from scenaug.common.algorithms.sac.learning import METRIC_NAMES, SACBase
from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import Config, NetworkConfig, SACConfig
from scenaug.common.networks import Policy, TwinQ

SAC_V2_METRICS: tuple[str, ...] = tuple(name for name in METRIC_NAMES if name != "learner/loss/v")
"""Delayed SAC's metric names less the value loss (the names are defined once, in sac/learning.py)."""


class SACv2(SACBase):
    """SAC with twin target critics and no value net (see the module docstring)."""

    IMPL = IMPL_UNSAID = ""
    name = "sac_v2"
    metric_names = SAC_V2_METRICS
    MODULES = ("policy", "q", "q_targ")

    def __init__(self, layout: ObsLayout, net_cfg: NetworkConfig, sac_cfg: SACConfig, seed: int) -> None:
        super().__init__(layout, net_cfg, sac_cfg, seed)
        self._make_optimisers(list(self.q.parameters()))

    def _build_networks(self) -> None:
        """π_θ and twin Q_φ (in this order from the init seed) and the twin target Q_φ̄."""
        self.policy = Policy(self.layout, self.net_cfg).train().to(self.device)
        self.q = TwinQ(self.layout, self.net_cfg).to(self.device)
        self.q_targ = copy.deepcopy(self.q).requires_grad_(False)
        self._src_params: list[torch.Tensor] = list(self.q.parameters())  # what _update_target tracks
        self._targ_params: list[torch.Tensor] = list(self.q_targ.parameters())

    def _sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """ã ~ π_θ(·|s) with dropout masks and ζ from the update generator."""
        masks, zeta = self.draw_noise(obs.shape[0])
        mu, log_std = self.policy(obs, masks)
        return self.policy.squash(mu, log_std, zeta)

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
        batch, update_policy = self._begin_update(batch)
        alpha = self._alpha_now()
        q_data, (loss_q1, loss_q2) = self._critic_step(batch, alpha)
        loss_policy, log_prob = (
            self._policy_step(batch.obs, alpha) if update_policy else (torch.zeros(()), torch.zeros(1))
        )
        self._update_target()  # φ̄ ← τ φ + (1 - τ) φ̄ every target_update_every-th call
        return self._report([loss_q1, loss_q2, loss_policy, q_data.mean(), -log_prob.mean()], update_policy)


def make_learner(cfg: Config, layout: ObsLayout, seed: int) -> SACv2:
    """The registry's factory (``sac_v2``'s learning half)."""
    return SACv2(layout, cfg.network, cfg.sac, seed)
