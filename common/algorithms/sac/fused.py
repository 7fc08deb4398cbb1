"""The fast path of the delayed-SAC update: no autograd graph at all.

``scenaug.common.algorithms.sac.learning.DelayedSAC`` composes the losses of the paper from the
two passes here; everything in this module exists only to make that update
cheap on small layers, where per-op overhead, not arithmetic, is the cost:

* ``CriticGroup``: Q1, Q2 and V as one stacked 3-member network, so a layer of
  all three is one ``baddbmm`` and Q(s, ã) reuses the observation projection of
  Q(s, a); its parameters are views of one flat tensor.
* hand-written backward passes (``policy_backward``, ``CriticGroup.backward``)
  that write straight into preallocated flat gradient buffers, so one fused
  Adam steps the flat critic, policy and α tensors.
* ``FusedSAC``: the forward of the policy and the critics, and the backward of
  J_Q1 + J_Q2 + J_V (+ J_π and J(α) on policy calls) through them.

The modules (``Policy``, ``TwinQ``, ``ValueNet``) stay ordinary nn.Modules, so
acting, state dicts and ``scenaug.common.algorithms.sac.reference`` (plain autograd, which the
tests check this path against) use them unchanged.
"""

from __future__ import annotations

import math
from typing import NamedTuple, cast

import torch
import torch.nn.functional as F
from torch import nn

from scenaug.common.config.sections import SACConfig
from scenaug.common.networks import Policy, TwinQ, ValueNet


def _leaky_relu_backward_(grad: torch.Tensor, out: torch.Tensor, slope: float) -> torch.Tensor:
    """grad ⊙ leaky_relu'(x), in place in ``grad``, from the output out = leaky_relu(x)
    (same sign as x for slope >= 0): one kernel, no new tensor."""
    return torch.ops.aten.leaky_relu_backward.grad_input(grad, out, slope, True, grad_input=grad)


def _views(flat: torch.Tensor, shapes: list[tuple[int, ...]]) -> list[torch.Tensor]:
    sizes = [math.prod(shape) for shape in shapes]
    return [part.view(shape) for part, shape in zip(flat.split(sizes), shapes)]


def flatten_parameters(params: list[nn.Parameter]) -> nn.Parameter:
    """Move ``params`` into one flat parameter (with a preallocated ``.grad``):
    each becomes a view of it (``.data`` rebound) and its ``.grad`` the matching
    view of ``flat.grad``, so hand-written backward passes write gradients in
    place and one optimiser tensor steps them all. Modules keep working as
    before (forward, state_dict, load_state_dict write through)."""
    flat = nn.Parameter(torch.cat([p.detach().reshape(-1) for p in params]))
    flat.grad = torch.zeros_like(flat)
    shapes = [tuple(p.shape) for p in params]
    for p, data, grad in zip(params, _views(flat.detach(), shapes), _views(flat.grad, shapes)):
        p.data, p.grad = data, grad
    return flat


def policy_forward(
    policy: Policy, obs: torch.Tensor, masks: torch.Tensor | None
) -> tuple[torch.Tensor, torch.Tensor, list[torch.Tensor]]:
    """``Policy.forward`` without autograd, keeping the layer inputs for
    ``policy_backward``: (μ, log σ, [x, h1, …, hL, head output])."""
    h = obs * policy.obs_scale
    saved = [h]
    hidden = cast("list[nn.Linear]", list(policy.hidden))
    for i, layer in enumerate(hidden):
        h = F.leaky_relu_(torch.addmm(layer.bias, h, layer.weight.t()), policy.slope)
        if masks is not None:
            h.mul_(masks[i])  # masks >= 0 keep the sign policy_backward reads
        saved.append(h)
    out = torch.addmm(policy.head.bias, h, policy.head.weight.t())
    saved.append(out)
    mu, log_std = out.chunk(2, dim=-1)
    return mu, log_std.clamp(policy.log_std_min, policy.log_std_max), saved


def policy_backward(
    policy: Policy, saved: list[torch.Tensor], masks: torch.Tensor | None, grad_out: torch.Tensor
) -> None:
    """Write into every parameter's ``.grad`` (preallocated, see
    ``flatten_parameters``) the gradient of Σ grad_out ⊙ [μ, log σ_raw]
    (the head output before the clamp) through the pass ``saved`` came from."""
    layers = [*policy.hidden, policy.head]
    g = grad_out
    for i in range(len(layers) - 1, -1, -1):
        lin = layers[i]
        torch.mm(g.t(), saved[i], out=lin.weight.grad)
        torch.sum(g, 0, out=lin.bias.grad)
        if i == 0:
            break
        g = _leaky_relu_backward_(g @ lin.weight, saved[i], policy.slope)
        if masks is not None:
            g.mul_(masks[i - 1])


class CriticGroup:
    """Q_φ1, Q_φ2 and V_ψ as one 3-member stacked MLP with a hand-written backward.

    It takes over the parameters of a TwinQ and a ValueNet: per layer one stack
    (member 0, 1: Q1, Q2; member 2: V, stored (in, out)), all views of one flat
    parameter ``flat``; the modules' parameters become views of the stacks (and
    their ``.grad`` views of ``flat.grad``), as in ``flatten_parameters``. The
    action enters only the Q members (``w_act`` of the first layer). A layer of
    all three members is one ``baddbmm``; Q(s, ã) reuses the observation
    projection of Q(s, a). No autograd graph is built: ``backward`` writes the
    gradients of all three networks into ``flat.grad`` directly.
    """

    def __init__(self, q: TwinQ, v: ValueNet) -> None:
        self.slope, self.obs_scale = q.slope, q.obs_scale
        v_lins = [*v.hidden, v.out]
        pairs: list[tuple[torch.Tensor, torch.Tensor | None]] = [
            (q.w_obs, v_lins[0].weight), (q.b_in, v_lins[0].bias), (q.w_act, None)
        ]
        for w, b, lin in zip(q.weights, q.biases, v_lins[1:]):
            pairs += [(w, lin.weight), (b, lin.bias)]
        shapes = [(2 + (vp is not None), *qp.shape[1:]) for qp, vp in pairs]
        self.flat = nn.Parameter(torch.empty(sum(math.prod(sh) for sh in shapes), device=q.w_obs.device))
        self.flat.grad = torch.zeros_like(self.flat)
        self.params, self.grads = _views(self.flat.detach(), shapes), _views(self.flat.grad, shapes)
        with torch.no_grad():
            for (qp, vp), p, g in zip(pairs, self.params, self.grads):
                p[:2].copy_(qp)
                qp.data, qp.grad = p[:2], g[:2]
                if vp is not None:  # nn.Linear holds (out, in) weights, (out,) biases
                    member = (lambda t: t[2].t()) if vp.dim() == 2 else (lambda t: t[2, 0])
                    member(p).copy_(vp)
                    vp.data, vp.grad = member(p), member(g)

    def forward(
        self, obs: torch.Tensor, act: torch.Tensor, act_new: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, list[torch.Tensor]]:
        """([Q1, Q2, V](s, a) of shape (3, B), [Q1, Q2](s, ã) of shape (2, B), saved
        activations for ``backward``). No autograd (run under no_grad)."""
        w_obs, b_in, w_act, *layers = self.params
        x = obs * self.obs_scale
        h = torch.baddbmm(b_in, x.expand(3, *x.shape), w_obs)
        h_new = torch.baddbmm(h[:2], act_new.expand(2, *act_new.shape), w_act)
        h[:2].baddbmm_(act.expand(2, *act.shape), w_act)
        saved = [x, act]
        for w, b in zip(layers[0::2], layers[1::2]):
            saved += [F.leaky_relu_(h, self.slope), F.leaky_relu_(h_new, self.slope)]
            h, h_new = torch.baddbmm(b, h, w), torch.baddbmm(b[:2], h_new, w[:2])
        return h.squeeze(-1), h_new.squeeze(-1), saved

    def backward(
        self, saved: list[torch.Tensor], grad: torch.Tensor, grad_new: torch.Tensor | None
    ) -> torch.Tensor | None:
        """Write into ``flat.grad`` the gradient of Σ grad ⊙ [Q1, Q2, V](s, a) (grad
        of shape (3, B)); with ``grad_new`` (2, B) also return the gradient of
        Σ grad_new ⊙ [Q1, Q2](s, ã) w.r.t. ã, (B, 2), which adds nothing to the
        parameters' gradients (J_π must not train the critics)."""
        _, _, w_act, *layers = self.params
        gw_obs, gb_in, gw_act, *g_layers = self.grads
        x, act = saved[0], saved[1]
        g, g_new = grad.unsqueeze(-1), None if grad_new is None else grad_new.unsqueeze(-1)
        for i in range(len(layers) // 2 - 1, -1, -1):
            w, h_in, h_new = layers[2 * i], saved[2 + 2 * i], saved[3 + 2 * i]
            torch.bmm(h_in.transpose(1, 2), g, out=g_layers[2 * i])
            torch.sum(g, 1, keepdim=True, out=g_layers[2 * i + 1])
            g = _leaky_relu_backward_(torch.bmm(g, w.transpose(1, 2)), h_in, self.slope)
            if g_new is not None:
                g_new = _leaky_relu_backward_(torch.bmm(g_new, w[:2].transpose(1, 2)), h_new, self.slope)
        torch.bmm(x.expand(3, *x.shape).transpose(1, 2), g, out=gw_obs)
        torch.sum(g, 1, keepdim=True, out=gb_in)
        torch.bmm(act.expand(2, *act.shape).transpose(1, 2), g[:2], out=gw_act)
        return None if g_new is None else torch.bmm(g_new, w_act.transpose(1, 2)).sum(0)


class Forward(NamedTuple):
    """The network outputs of one update, and what ``FusedSAC.backward`` reads."""

    values: torch.Tensor
    """[Q1, Q2, V](s, a), shape (3, B)."""
    q_new: torch.Tensor
    """[Q1, Q2](s, ã), shape (2, B)."""
    a_new: torch.Tensor
    log_prob: torch.Tensor
    log_std: torch.Tensor
    masks: torch.Tensor | None
    zeta: torch.Tensor
    policy_saved: list[torch.Tensor]
    critic_saved: list[torch.Tensor]


class FusedSAC:
    """The policy and the critics of a learner, trained without autograd.

    Building it rebinds the parameters of ``policy``, ``q`` and ``v`` to views of
    flat tensors (``parameters()``, for the optimiser): load weights with
    load_state_dict afterwards, never ``.to()`` a module.
    """

    def __init__(
        self, policy: Policy, q: TwinQ, v: ValueNet, log_alpha: nn.Parameter, cfg: SACConfig
    ) -> None:
        self.policy, self.log_alpha, self.cfg = policy, log_alpha, cfg
        self.critic = CriticGroup(q, v)
        self.policy_flat = flatten_parameters(list(policy.parameters()))
        self._policy_grad = self.policy_flat.grad

    def parameters(self) -> list[nn.Parameter]:
        """The flat critic and policy tensors (and log α when auto_alpha)."""
        return [self.critic.flat, self.policy_flat] + ([self.log_alpha] if self.cfg.auto_alpha else [])

    def forward(self, obs: torch.Tensor, act: torch.Tensor, masks: torch.Tensor | None, zeta: torch.Tensor) -> Forward:
        """ã ~ π_θ(·|s) with the given noise, log π(ã|s), [Q1, Q2, V](s, a) and
        [Q1, Q2](s, ã); call under no_grad."""
        mu, log_std, policy_saved = policy_forward(self.policy, obs, masks)
        a_new, log_prob = self.policy.squash(mu, log_std, zeta)
        values, q_new, critic_saved = self.critic.forward(obs, act, a_new)
        return Forward(values, q_new, a_new, log_prob, log_std, masks, zeta, policy_saved, critic_saved)

    def backward(
        self,
        fwd: Forward,
        err: torch.Tensor,
        min_q_new: torch.Tensor,
        alpha: float | torch.Tensor,
        update_policy: bool,
    ) -> None:
        """Gradients of J_Q1 + J_Q2 + J_V = mean err² (err = [Q1, Q2, V](s, a) minus
        their targets, (3, B)), plus J_π = mean(α log π - min Q(s, ã)) and J(α)
        when ``update_policy``, into the ``.grad`` of every optimised tensor;
        policy and α get None on the other calls, so Adam skips them.

        J_π: dJ/dmin Q = -1/B goes to the minimising member (split on ties, like
        amin), back through Q(s, ã) to ã (``CriticGroup.backward``); then with
        ã = tanh(u), u = μ + σ ⊙ ζ and ∂log π/∂u = 2 tanh u (see ``Policy.squash``):
        ∂J/∂μ = ∂J/∂u = g_ã ⊙ (1 - ã²) + 2α ã / B and ∂J/∂log σ = ∂J/∂u ⊙ σζ - α / B
        (zero where log σ is clamped)."""
        n = err.shape[1]
        grad_new = None
        if update_policy:
            tie = (fwd.q_new == min_q_new).to(fwd.q_new.dtype)
            grad_new = tie.div_(tie.sum(0)).mul_(-1.0 / n)
        g_act = self.critic.backward(fwd.critic_saved, err * (2.0 / n), grad_new)
        if g_act is None:
            self.policy_flat.grad = self.log_alpha.grad = None
            return
        a_new, log_std = fwd.a_new, fwd.log_std
        g_u = torch.addcmul(g_act, g_act, a_new.square(), value=-1.0).add_(a_new * (2.0 * alpha / n))
        unclamped = log_std == fwd.policy_saved[-1][:, self.policy.act_dim :]
        g_log_std = (g_u * log_std.exp().mul_(fwd.zeta)).sub_(alpha / n).mul_(unclamped)
        policy_backward(self.policy, fwd.policy_saved, fwd.masks, torch.cat([g_u, g_log_std], 1))
        self.policy_flat.grad = self._policy_grad
        if self.cfg.auto_alpha:
            self.log_alpha.grad = -(fwd.log_prob.mean() + self.cfg.target_entropy)
