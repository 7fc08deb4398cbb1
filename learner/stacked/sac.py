"""K independent delayed-SAC learners in one: the update of ``scenaug.common.algorithms.sac.learning``
for seeds s_0, …, s_{K-1} at once, stacked along a leading member axis.

Why: a multi-seed study (``scenaug train --seeds K``) runs K learners; one
update of all K pays the per-op cost of the small layers (batch 100, 100
units) once instead of K times, and runs each kernel K times larger
(bench/stacked_update.py has the figures). Member k is exactly the
single learner of seed s_k (``DelayedSAC(layout, net_cfg, sac_cfg, s_k)``):
the same initial networks, noise, schedule and Adam; members share nothing
but the kernels. For member k and its own batch {(s_kj, a_kj, r_kj, s'_kj, d_kj)}:

    y^Q_kj = r_kj + γ (1 - d_kj) V_ψ̄k(s'_kj)
    y^V_kj = min_i Q_φik(s_kj, ã_kj) - α_k log π_θk(ã_kj|s_kj)
    J_Q(φ_ik), J_V(ψ_k), J_π(θ_k), J(α_k): the single learner's losses, per k

and member k counts its own calls t_k (only the calls where it is active):
θ_k and α_k step when t_k % policy_delay == 0, ψ̄_k moves when
t_k % target_update_every == 0.

    learner = make_stacked_sac(layout, net_cfg, sac_cfg, seeds=[s0, s1, s2])
    metrics = learner.update(batch)              # batch.obs (K, B, D), …; one dict per member
    metrics = learner.update(batch, active)      # bool (K,): the others change in nothing
    policy = learner.member_policy(k)            # acts with member k's current weights
    single.load_state_dict(learner.member_state_dict(k))   # a DelayedSAC goes on from here

``StackedSAC`` (``sac.impl = "fused"``) uses the hand-written passes of
``scenaug.learner.stacked.passes``; ``StackedAutogradSAC``
(``scenaug.learner.stacked.reference``, ``"autograd"``) the same update with
autograd. Inactive members are computed along (their rows are discarded): the
kernels stay batched, and a member's rows never reach another's.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
import torch

from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import NetworkConfig, SACConfig
from scenaug.common.networks import Policy
from scenaug.common.wire.columns import ACTION_DIM
from scenaug.common.algorithms.interface import Batch
from scenaug.common.algorithms.sac.learning import DelayedSAC, SACBase, sac_targets
from scenaug.learner.stacked.adam import StackedAdam
from scenaug.learner.stacked.base import StackedBase
from scenaug.learner.stacked.passes import StackedCritic, StackedPolicy, Workspace, stacked_value
from scenaug.common.wire.columns import ACTION_DIM


class StackedForward(NamedTuple):
    """The network outputs of one stacked update, and what the backward pass reads."""

    values: torch.Tensor
    """[Q1, Q2, V](s, a), (3, K, B)."""
    q_new: torch.Tensor
    """[Q1, Q2](s, ã), (2, K, B)."""
    min_q_new: torch.Tensor
    err: torch.Tensor
    """values minus their targets [y^Q, y^Q, y^V], (3, K, B)."""
    a_new: torch.Tensor
    log_std: torch.Tensor
    log_prob: torch.Tensor
    zeta: torch.Tensor
    masks: torch.Tensor | None
    policy_saved: list[torch.Tensor]
    critic_saved: list[torch.Tensor]
    alpha: float | torch.Tensor
    """α_k as (K, 1) under auto_alpha, else the constant."""


def linear_views(layers: Sequence[torch.Tensor], k: int) -> list[torch.Tensor]:
    """Member k of [w, b, w, b, …] stored (K, in, out), (K, 1, out) as nn.Linear's
    (out, in) weight and (out,) bias views."""
    return [t[k].t() if i % 2 == 0 else t[k, 0] for i, t in enumerate(layers)]


class StackedSAC(StackedBase):
    """K ``DelayedSAC`` members, trained by batched hand-written passes.

    Parameters: ``pol.params`` (policy, (K, out, in) per layer),
    ``critic.params`` (Q1, Q2, V, (3, K, in, out) per layer) and ``v_targ``
    ((K, in, out) per layer); one ``StackedAdam`` steps [critic, policy,
    (log α)] per member, the slots of the single learner's Adam.
    """

    SINGLE = DelayedSAC

    def _allocate(self, single: SACBase) -> None:
        assert isinstance(single, DelayedSAC)
        cfg, k, device = self.net_cfg, self.members, self.device
        units = [cfg.hidden_units] * cfg.hidden_layers
        self.ws = Workspace(device)
        self.pol = StackedPolicy(k, [self.layout.dim, *units], ACTION_DIM, cfg.leaky_relu_slope, self.ws)
        self.critic = StackedCritic(k, self.layout.dim, ACTION_DIM, units, cfg.leaky_relu_slope, self.ws)
        self._v_src = self.critic.v_views()
        self.v_targ = [torch.zeros(v.shape, device=device) for v in self._v_src]
        self._alpha_grad = torch.zeros(k, device=device)
        pieces = [[(p, 1) for p in self.critic.params], [(p, 0) for p in self.pol.params]]
        pieces += [[(self.log_alpha, 0)]] if self.cfg.auto_alpha else []
        self._grads = [self.critic.grads, self.pol.grads, [self._alpha_grad]]
        shapes = [(single.fused.critic.flat.numel(),), (single.fused.policy_flat.numel(),), ()][: len(pieces)]
        self.adam = StackedAdam(pieces, shapes, k, single.opt.state_dict()["param_groups"])

    def _member_views(self, k: int) -> dict[str, list[torch.Tensor]]:
        w_obs, b_in, w_act, *layers = self.critic.params
        q_views = [w_obs[:2, k], w_act[:, k], b_in[:2, k]]
        q_views += [w[:2, k] for w in layers[0::2]] + [b[:2, k] for b in layers[1::2]]
        return {
            "policy": [p[k] for p in self.pol.params],
            "q": q_views,
            "v": linear_views(self._v_src, k),
            "v_targ": linear_views(self.v_targ, k),
        }

    @torch.no_grad()
    def update(self, batch: Batch, active: np.ndarray | None = None) -> list[dict[str, float] | None]:
        """One delayed-SAC step of every active member on its rows of ``batch``
        (obs (K, B, D), act (K, B, A), rew, done (K, B)); metrics per member
        (None for an inactive one), with one device sync."""
        batch, plan = self._plan(batch, active)
        fwd = self._forward(batch, *self._draw_noise(plan.active, batch.obs.shape[1]))
        self._backward(fwd, bool(plan.policy.any()))
        self.adam.step(self._grads, [plan.active, plan.policy] + ([plan.policy] if self.cfg.auto_alpha else []))
        self._step_target(self.v_targ, self._v_src, plan.target)
        loss_policy = (fwd.alpha * fwd.log_prob - fwd.min_q_new).mean(1)
        losses = fwd.err.square().mean(2)  # (3, K): J_Q1, J_Q2, J_V per member
        q_mean, entropy = fwd.values[:2].mean((0, 2)), -fwd.log_prob.mean(1)
        return self._metrics([losses[0], losses[1], losses[2], loss_policy, q_mean, entropy], plan)

    def _forward(self, batch: Batch, masks: torch.Tensor | None, zeta: torch.Tensor) -> StackedForward:
        """The network outputs and targets of one update for noise (masks, ζ); under no_grad."""
        s, a, r, s2, d = batch.transitions
        cfg, net, alpha = self.cfg, self.net_cfg, self._alpha_now()
        x = torch.mul(s, self.obs_scale, out=self.ws("x", *s.shape))
        mu, log_std, policy_saved = self.pol.forward(x, masks, net.log_std_min, net.log_std_max)
        a_new, log_prob = Policy.squash(mu, log_std, zeta)  # ã ~ π_θk(·|s), log π(ã|s): (K, B, A), (K, B)
        values, q_new, critic_saved = self.critic.forward(x, a, a_new)  # (3, K, B), (2, K, B)
        min_q_new = q_new.amin(0)
        x2 = torch.mul(s2, self.obs_scale, out=self.ws("x2", *s2.shape))
        v_next = stacked_value(x2, self.v_targ, net.leaky_relu_slope, self.ws)
        q_target, v_target = sac_targets(r, d, v_next, min_q_new, log_prob, cfg.gamma, alpha)
        err = values - torch.stack([q_target, q_target, v_target])
        return StackedForward(
            values, q_new, min_q_new, err, a_new, log_std, log_prob, zeta, masks, policy_saved, critic_saved, alpha
        )

    def _backward(self, fwd: StackedForward, update_policy: bool) -> None:
        """Gradients of J_Q1 + J_Q2 + J_V (mean err²) into the critic's buffers and,
        when any member steps θ now, of J_π and J(α) into the policy's and α's
        (for every member: only the stepping ones are applied)."""
        n = fwd.err.shape[2]
        grad_new = None
        if update_policy:  # dJ_π/dmin Q = -1/B to the minimising network (ties split, like amin)
            tie = (fwd.q_new == fwd.min_q_new).to(fwd.q_new.dtype)
            grad_new = tie.div_(tie.sum(0)).mul_(-1.0 / n)
        g_act = self.critic.backward(fwd.critic_saved, fwd.err * (2.0 / n), grad_new)
        if g_act is not None:
            self._policy_backward(g_act, fwd)

    def _policy_backward(self, g_act: torch.Tensor, fwd: StackedForward) -> None:
        """∂J_π/∂θ_k and ∂J(α_k)/∂log α_k from g_ã = ∂J_π/∂ã (K, B, A), as
        ``FusedSAC.backward``: with ã = tanh(u), u = μ + σ ⊙ ζ,
        ∂J/∂μ = g_ã ⊙ (1 - ã²) + 2α ã / B and ∂J/∂log σ = ∂J/∂μ ⊙ σζ - α / B
        (zero where log σ is clamped)."""
        a_new, log_std, n = fwd.a_new, fwd.log_std, fwd.a_new.shape[1]
        alpha = fwd.alpha.unsqueeze(-1) if isinstance(fwd.alpha, torch.Tensor) else fwd.alpha  # (K, 1, 1)
        g_u = torch.addcmul(g_act, g_act, a_new.square(), value=-1.0).add_(a_new * (2.0 * alpha / n))
        unclamped = log_std == fwd.policy_saved[-1][..., ACTION_DIM:]
        g_log_std = (g_u * log_std.exp().mul_(fwd.zeta)).sub_(alpha / n).mul_(unclamped)
        self.pol.backward(fwd.policy_saved, fwd.masks, torch.cat([g_u, g_log_std], -1))
        if self.cfg.auto_alpha:
            torch.neg(fwd.log_prob.mean(1).add_(self.cfg.target_entropy), out=self._alpha_grad)

    def _optim_state(self, k: int) -> dict[str, Any]:
        return self.adam.member_state_dict(k)

    def _load_optim_state(self, k: int, state: dict[str, Any]) -> None:
        self.adam.load_member_state_dict(k, state)


def make_stacked_sac(
    layout: ObsLayout, net_cfg: NetworkConfig, sac_cfg: SACConfig, seeds: Sequence[int]
) -> StackedBase:
    """The stacked learner ``sac_cfg.impl`` names, like ``scenaug.common.algorithms.sac.reference.make_sac``."""
    if sac_cfg.impl == "autograd":
        from scenaug.learner.stacked.reference import StackedAutogradSAC

        return StackedAutogradSAC(layout, net_cfg, sac_cfg, seeds)
    return StackedSAC(layout, net_cfg, sac_cfg, seeds)
