"""The stacked delayed-SAC update with plain torch autograd: K members of
``scenaug.common.algorithms.sac.reference.AutogradDelayedSAC`` at once.

The same networks as the single learner written with a leading member axis
(batched matmuls, ``torch.matmul`` broadcasting for the twin Qs), the same
losses per member, and ``backward()`` on their sum over members: member k's
loss depends only on member k's parameters, so ∂(Σ_k J_k)/∂θ_k = ∂J_k/∂θ_k
exactly. Nothing here knows how the gradients are formed, which makes it the
learner to use after changing the networks (``sac.impl = "autograd"``) and the
oracle ``scenaug.learner.stacked.sac.StackedSAC`` is tested against.

    learner = StackedAutogradSAC(layout, net_cfg, sac_cfg, seeds=[s0, s1])
    metrics = learner.update(batch, active)      # as StackedSAC.update
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from scenaug.common.networks import Policy
from scenaug.common.algorithms.sac.reference import AutogradDelayedSAC
from scenaug.common.algorithms.interface import Batch
from scenaug.common.algorithms.sac.learning import Losses, SACBase, sac_targets
from scenaug.learner.stacked.adam import StackedAdam
from scenaug.learner.stacked.base import MODULES, StackedBase


def _stack_like(params: list[torch.nn.Parameter], members: int, grad: bool) -> list[torch.Tensor]:
    """Zero (K, *p.shape) leaves for the parameters of one single-learner module."""
    return [torch.zeros((members, *p.shape), device=p.device, requires_grad=grad) for p in params]


def _grads(params: list[torch.Tensor]) -> list[list[torch.Tensor]]:
    """Each parameter's ``.grad`` as the one piece of its Adam slot (backward set them all)."""
    grads = [p.grad for p in params]
    assert all(g is not None for g in grads)
    return [[g] for g in grads if g is not None]


class StackedAutogradSAC(StackedBase):
    """K ``AutogradDelayedSAC`` members; gradients from ``loss.backward()``.

    Parameters are leaves shaped like the single learner's modules with the
    member axis in front (``policy_params``, ``q_params``, ``v_params``,
    ``v_targ_params``); three ``StackedAdam`` (critic = Q then V, policy, α)
    mirror the single learner's three optimizers.
    """

    SINGLE = AutogradDelayedSAC

    def _allocate(self, single: SACBase) -> None:
        assert isinstance(single, AutogradDelayedSAC)
        k = self.members
        self.policy_params = _stack_like(single.policy_params, k, True)
        self.q_params = _stack_like(list(single.q.parameters()), k, True)
        self.v_params = _stack_like(list(single.v.parameters()), k, True)
        self.v_targ_params = _stack_like(list(single.v_targ.parameters()), k, False)
        self.log_alpha.requires_grad_(True)
        self.critic_params = [*self.q_params, *self.v_params]

        def adam(params: list[torch.Tensor], opt: torch.optim.Adam) -> StackedAdam:
            pieces = [[(p, 0)] for p in params]
            return StackedAdam(pieces, [tuple(p.shape[1:]) for p in params], k, opt.state_dict()["param_groups"])

        self.critic_adam = adam(self.critic_params, single.critic_opt)
        self.policy_adam = adam(self.policy_params, single.policy_opt)
        self.alpha_adam = adam([self.log_alpha], single.alpha_opt) if single.alpha_opt is not None else None

    def _member_views(self, k: int) -> dict[str, list[torch.Tensor]]:
        return {name: [p.detach()[k] for p in getattr(self, f"{name}_params")] for name in MODULES}

    # --- the networks, batched over members --------------------------------------

    def _policy(self, x: torch.Tensor, masks: torch.Tensor | None) -> tuple[torch.Tensor, torch.Tensor]:
        """(μ, log σ) (K, B, A) of every member's policy on scaled x (K, B, D)."""
        h, params, net = x, self.policy_params, self.net_cfg
        for i in range(len(params) // 2):
            h = torch.baddbmm(params[2 * i + 1].unsqueeze(1), h, params[2 * i].transpose(1, 2))
            if i < len(params) // 2 - 1:
                h = F.leaky_relu(h, net.leaky_relu_slope)
                h = h if masks is None else h * masks[:, i]
        mu, log_std = h.chunk(2, dim=-1)
        return mu, log_std.clamp(net.log_std_min, net.log_std_max)

    def _q(self, x: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """Q_i(s, a) of every member, (K, 2, B), as ``TwinQ.forward`` per member."""
        w_obs, w_act, b_in, *rest = self.q_params
        n = len(rest) // 2
        h = x.unsqueeze(1) @ w_obs + act.unsqueeze(1) @ w_act + b_in
        for w, b in zip(rest[:n], rest[n:]):
            h = F.leaky_relu(h, self.net_cfg.leaky_relu_slope) @ w + b
        return h.squeeze(-1)

    def _v(self, x: torch.Tensor, params: list[torch.Tensor]) -> torch.Tensor:
        """V(s) of every member, (K, B), as ``ValueNet.forward`` per member."""
        h = x
        for i in range(len(params) // 2):
            if i:
                h = F.leaky_relu(h, self.net_cfg.leaky_relu_slope)
            h = torch.baddbmm(params[2 * i + 1].unsqueeze(1), h, params[2 * i].transpose(1, 2))
        return h.squeeze(-1)

    # --- one update --------------------------------------------------------------------

    def compute_losses(
        self, batch: Batch, masks: torch.Tensor | None, zeta: torch.Tensor, update_policy: bool
    ) -> Losses:
        """``AutogradDelayedSAC.compute_losses`` of every member: each loss is (K,)
        (q_data (K, 2, B)), with the graphs J_π and J(α) need when ``update_policy``."""
        s, a, r, s2, d = batch.transitions
        x, x2, alpha = s * self.obs_scale, s2 * self.obs_scale, self._alpha_now()
        with torch.set_grad_enabled(update_policy):
            mu, log_std = self._policy(x, masks)
            a_new, log_prob = Policy.squash(mu, log_std, zeta)
            min_q_new = self._q(x, a_new).amin(1)
        with torch.no_grad():
            q_target, v_target = sac_targets(r, d, self._v(x2, self.v_targ_params), min_q_new, log_prob, self.cfg.gamma, alpha)
        q_data = self._q(x, a)
        loss_q1 = (q_data[:, 0] - q_target).square().mean(1)
        loss_q2 = (q_data[:, 1] - q_target).square().mean(1)
        loss_v = (self._v(x, self.v_params) - v_target).square().mean(1)
        loss_policy = (alpha * log_prob - min_q_new).mean(1)
        loss_alpha = None
        if self.cfg.auto_alpha and update_policy:
            loss_alpha = -(self.log_alpha.unsqueeze(1) * (log_prob.detach() + self.cfg.target_entropy)).mean(1)
        return Losses(q_data, q_target, v_target, log_prob, loss_q1, loss_q2, loss_v, loss_policy, loss_alpha)

    def update(self, batch: Batch, active: np.ndarray | None = None) -> list[dict[str, float] | None]:
        """As ``StackedSAC.update``: one step of every active member, metrics per member."""
        batch, plan = self._plan(batch, active)
        update_policy = bool(plan.policy.any())
        out = self.compute_losses(batch, *self._draw_noise(plan.active, batch.obs.shape[1]), update_policy)
        for p in [*self.critic_params, *self.policy_params, self.log_alpha]:
            p.grad = None
        # All gradients before any step, so J_π sees the critics as y^V did.
        (out.loss_q1 + out.loss_q2 + out.loss_v).sum().backward(inputs=self.critic_params)
        if update_policy:
            out.loss_policy.sum().backward(inputs=self.policy_params)  # J_π trains θ only
            if self.alpha_adam is not None and out.loss_alpha is not None:
                out.loss_alpha.sum().backward(inputs=[self.log_alpha])
                self.alpha_adam.step(_grads([self.log_alpha]), [plan.policy])
            self.policy_adam.step(_grads(self.policy_params), [plan.policy] * len(self.policy_params))
        self.critic_adam.step(_grads(self.critic_params), [plan.active] * len(self.critic_params))
        sources = [p.detach() for p in self.v_params]
        self._step_target(self.v_targ_params, sources, plan.target)
        q_mean, entropy = out.q_data.mean((1, 2)), -out.log_prob.mean(1)
        columns = [out.loss_q1, out.loss_q2, out.loss_v, out.loss_policy, q_mean, entropy]
        return self._metrics([c.detach() for c in columns], plan)

    def _optim_state(self, k: int) -> dict[str, Any]:
        state = {"critic": self.critic_adam.member_state_dict(k), "policy": self.policy_adam.member_state_dict(k)}
        if self.alpha_adam is not None:
            state["alpha"] = self.alpha_adam.member_state_dict(k)
        return state

    def _load_optim_state(self, k: int, state: dict[str, Any]) -> None:
        self.critic_adam.check_member_state_dict(state["critic"])
        self.policy_adam.check_member_state_dict(state["policy"])  # all checked before any is loaded
        if self.alpha_adam is not None:
            self.alpha_adam.check_member_state_dict(state["alpha"])
        self.critic_adam.load_member_state_dict(k, state["critic"])
        self.policy_adam.load_member_state_dict(k, state["policy"])
        if self.alpha_adam is not None:
            self.alpha_adam.load_member_state_dict(k, state["alpha"])
