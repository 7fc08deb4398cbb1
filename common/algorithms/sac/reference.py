"""Delayed SAC with plain torch autograd: the update of ``scenaug.common.algorithms.sac.learning``,
written the obvious way.

Same networks (``Policy``, ``TwinQ``, ``ValueNet``), same seeded init and noise
streams (``SACBase``), same losses; only the gradients come from autograd
instead of hand-written passes. That makes it three things:

* the learner to use after changing the networks (``sac.impl = "autograd"``):
  nothing here knows their shapes;
* the oracle the fused learner is tested against (same seed and batches give
  the same losses and parameters);
* the tuned autograd baseline of bench/learner.py. "Tuned" stays readable: one
  fused Adam per role (critics, policy, α), one backward pass for
  J_Q1 + J_Q2 + J_V, one policy sample shared by y^V and J_π, a foreach Polyak
  step, no policy graph on the calls that do not step θ, one sync for metrics.

``make_sac``, the choice between the two learners, lives here because it builds on both.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import Config, NetworkConfig, SACConfig
from scenaug.common.algorithms.interface import Batch
from scenaug.common.algorithms.sac.learning import DelayedSAC, Losses, SACBase, sac_targets


class AutogradDelayedSAC(SACBase):
    """Delayed SAC whose gradients come from ``loss.backward()``."""

    IMPL = "autograd"

    def __init__(self, layout: ObsLayout, net_cfg: NetworkConfig, sac_cfg: SACConfig, seed: int) -> None:
        super().__init__(layout, net_cfg, sac_cfg, seed)
        self.critic_params = [*self.q.parameters(), *self.v.parameters()]
        self.policy_params = list(self.policy.parameters())
        self._make_optimisers(self.critic_params)

    def compute_losses(
        self, batch: Batch, masks: torch.Tensor | None, zeta: torch.Tensor, update_policy: bool = True
    ) -> Losses:
        """The losses of one update for the noise (masks, ζ), with autograd graphs
        (J_π's and J(α)'s only when ``update_policy``; ``loss_alpha`` is None
        unless auto_alpha and ``update_policy``)."""
        s, a, r, s2, d = batch.transitions
        alpha = self._alpha_now()
        with torch.set_grad_enabled(update_policy):  # only J_π needs the graph through ã
            mu, log_std = self.policy(s, masks)
            a_new, log_prob = self.policy.squash(mu, log_std, zeta)  # ã ~ π_θ(·|s), reparameterised
            min_q_new = self.q(s, a_new).amin(0)  # min_i Q_φi(s, ã)
        with torch.no_grad():
            q_target, v_target = sac_targets(
                r, d, self.v_targ(s2), min_q_new, log_prob, self.cfg.gamma, alpha
            )
        q_data = self.q(s, a)
        loss_q1 = F.mse_loss(q_data[0], q_target)
        loss_q2 = F.mse_loss(q_data[1], q_target)
        loss_v = F.mse_loss(self.v(s), v_target)
        loss_policy = (alpha * log_prob - min_q_new).mean()
        loss_alpha = None
        if self.cfg.auto_alpha and update_policy:
            loss_alpha = -(self.log_alpha * (log_prob.detach() + self.cfg.target_entropy)).mean()
        return Losses(q_data, q_target, v_target, log_prob, loss_q1, loss_q2, loss_v, loss_policy, loss_alpha)

    def update(self, batch: Batch) -> dict[str, float]:
        """One delayed-SAC step on ``batch``; returns metrics (one device sync).

        All gradients are taken before any step, so J_π sees the critics as
        y^V did (the update of the module docstring of ``scenaug.common.algorithms.sac.learning``).
        """
        batch, update_policy = self._begin_update(batch)
        out = self.compute_losses(batch, *self.draw_noise(batch.obs.shape[0]), update_policy)
        self.critic_opt.zero_grad(set_to_none=True)
        (out.loss_q1 + out.loss_q2 + out.loss_v).backward(inputs=self.critic_params)
        if update_policy:
            self.policy_opt.zero_grad(set_to_none=True)
            out.loss_policy.backward(inputs=self.policy_params)  # J_π trains θ only
            if self.alpha_opt is not None and out.loss_alpha is not None:
                self.alpha_opt.zero_grad(set_to_none=True)
                out.loss_alpha.backward()
                self.alpha_opt.step()
            self.policy_opt.step()
        self.critic_opt.step()
        self._update_target()
        with torch.no_grad():
            return self._metrics(out, update_policy)


def make_sac(layout: ObsLayout, net_cfg: NetworkConfig, sac_cfg: SACConfig, seed: int) -> SACBase:
    """The delayed-SAC learner ``sac_cfg.impl`` names."""
    if sac_cfg.impl == "autograd":
        return AutogradDelayedSAC(layout, net_cfg, sac_cfg, seed)
    return DelayedSAC(layout, net_cfg, sac_cfg, seed)


def make_learner(cfg: Config, layout: ObsLayout, seed: int) -> SACBase:
    """The registry's factory (``delayed_sac``'s learning half)."""
    return make_sac(layout, cfg.network, cfg.sac, seed)
