"""The hand-written passes of ``scenaug.learner.fused``, for K members at once.

Every tensor gains a leading member axis k = 0..K-1 and every matmul becomes a
batched one over it, so one kernel serves all members and the per-op
overhead that dominates a single learner's small layers is paid once per
update, not once per member. Member k's arithmetic is that of the single
learner: nothing here mixes members (no reduction over k), so a NaN in one
member's batch stays in that member.

* ``StackedPolicy``: per layer W (K, out, in) (nn.Linear's layout per member)
  and b (K, out); h_{l+1}[k] = leaky_relu(h_l[k] W_l[k]ᵀ + b_l[k]) ⊙ mask_l[k].
* ``StackedCritic``: Q1, Q2 and V of every member as one 3K-member network:
  per layer (K, 3, in, out), viewed (3K, in, out) member-major (row 3k + i is
  network i of member k), so ``layer[k]`` is the single ``CriticGroup`` layer;
  the action weights are (K, 2, A, H).

Gradients go straight into preallocated buffers shaped like the parameters
(``grads``), which ``scenaug.learner.stacked_adam.StackedAdam`` steps.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from scenaug.learner.fused import _leaky_relu_backward_


def _zeros(shapes: list[tuple[int, ...]], device: torch.device) -> list[torch.Tensor]:
    return [torch.zeros(shape, device=device) for shape in shapes]


def _as3(t: torch.Tensor) -> torch.Tensor:
    """(g, K, …) → (gK, …), a view."""
    return t.view(-1, *t.shape[2:])


class StackedPolicy:
    """K policies: ``params`` = [W_0, b_0, …, W_head, b_head] in ``Policy.parameters()``
    order, each with the member axis in front, and matching ``grads``."""

    def __init__(self, members: int, sizes: list[int], act_dim: int, slope: float, device: torch.device) -> None:
        outs = [*sizes[1:], 2 * act_dim]
        shapes: list[tuple[int, ...]] = []
        for fan_in, fan_out in zip(sizes, outs):
            shapes += [(members, fan_out, fan_in), (members, fan_out)]
        self.params, self.grads = _zeros(shapes, device), _zeros(shapes, device)
        self.slope, self.act_dim = slope, act_dim

    def forward(
        self, x: torch.Tensor, masks: torch.Tensor | None, log_std_min: float, log_std_max: float
    ) -> tuple[torch.Tensor, torch.Tensor, list[torch.Tensor]]:
        """(μ, log σ) of shape (K, B, A) from scaled observations x (K, B, D) and
        masks (K, L, B, H) or None, and the layer inputs for ``backward``."""
        h, saved = x, [x]
        weights, biases = self.params[0::2], self.params[1::2]
        for i, (w, b) in enumerate(zip(weights[:-1], biases[:-1])):
            h = F.leaky_relu_(torch.baddbmm(b.unsqueeze(1), h, w.transpose(1, 2)), self.slope)
            if masks is not None:
                h.mul_(masks[:, i])  # masks >= 0 keep the sign backward reads
            saved.append(h)
        out = torch.baddbmm(biases[-1].unsqueeze(1), h, weights[-1].transpose(1, 2))
        saved.append(out)
        mu, log_std = out.chunk(2, dim=-1)
        return mu, log_std.clamp(log_std_min, log_std_max), saved

    def backward(self, saved: list[torch.Tensor], masks: torch.Tensor | None, grad_out: torch.Tensor) -> None:
        """Gradient of Σ grad_out ⊙ [μ, log σ_raw] (K, B, 2A) into ``grads``."""
        g = grad_out
        for i in range(len(self.params) // 2 - 1, -1, -1):
            torch.bmm(g.transpose(1, 2), saved[i], out=self.grads[2 * i])
            torch.sum(g, 1, out=self.grads[2 * i + 1])
            if i == 0:
                break
            g = _leaky_relu_backward_(torch.bmm(g, self.params[2 * i]), saved[i], self.slope)
            if masks is not None:
                g.mul_(masks[:, i - 1])


class StackedCritic:
    """Q1, Q2, V of K members as one 3K-member network with a hand-written backward.

    Layers are stored role-major, (3, K, in, out) (row r·K + k of the (3K, in, out)
    view is network r of member k), so the Q rows [:2K] and the V rows [2K:]
    are views, never copies: ``params`` = [w_obs (3,K,D,H), b_in (3,K,1,H),
    w_act (2,K,A,H), w_1, b_1, …] in the order of the single ``CriticGroup``,
    ``grads`` alike. The Q networks take (s, a) and (s, ã) as one batch of 2B
    rows (rows [:B] and [B:]), so each layer reads their weights once for both.
    """

    def __init__(
        self, members: int, obs_dim: int, act_dim: int, units: list[int], slope: float, device: torch.device
    ) -> None:
        k = members
        shapes: list[tuple[int, ...]] = [(3, k, obs_dim, units[0]), (3, k, 1, units[0]), (2, k, act_dim, units[0])]
        for fan_in, fan_out in zip(units, [*units[1:], 1]):
            shapes += [(3, k, fan_in, fan_out), (3, k, 1, fan_out)]
        self.params, self.grads = _zeros(shapes, device), _zeros(shapes, device)
        self.members, self.slope = members, slope
        self._q3 = [_as3(p)[: 2 * k] for p in self.params]
        self._v3 = [_as3(p)[2 * k :] for p in self.params]
        self._gq3 = [_as3(g)[: 2 * k] for g in self.grads]
        self._gv3 = [_as3(g)[2 * k :] for g in self.grads]

    def forward(
        self, x: torch.Tensor, act: torch.Tensor, act_new: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, list[torch.Tensor]]:
        """([Q1, Q2, V](s, a) of shape (3, K, B), [Q1, Q2](s, ã) of shape (2, K, B),
        saved activations) from scaled observations x (K, B, D), actions (K, B, A)."""
        k, b = x.shape[0], x.shape[1]
        q, v = self._q3, self._v3
        xq = x.unsqueeze(0).unsqueeze(2).expand(2, k, 2, *x.shape[1:]).reshape(2 * k, 2 * b, -1)
        aq = torch.stack([act, act_new], 1).unsqueeze(0).expand(2, k, 2, *act.shape[1:]).reshape(2 * k, 2 * b, -1)
        hq = torch.baddbmm(q[1], xq, q[0]).baddbmm_(aq, q[2])  # rows [:B]: (s, a), [B:]: (s, ã)
        hv = torch.baddbmm(v[1], x, v[0])
        saved = [xq, aq, x]
        for i in range(3, len(q), 2):
            saved += [F.leaky_relu_(hq, self.slope), F.leaky_relu_(hv, self.slope)]
            hq, hv = torch.baddbmm(q[i + 1], hq, q[i]), torch.baddbmm(v[i + 1], hv, v[i])
        q_both = hq.view(2, k, 2, b)
        values = torch.cat([q_both[:, :, 0], hv.view(1, k, b)])
        return values, q_both[:, :, 1], saved

    def backward(
        self, saved: list[torch.Tensor], grad: torch.Tensor, grad_new: torch.Tensor | None
    ) -> torch.Tensor | None:
        """Write into ``grads`` the gradient of Σ grad ⊙ [Q1, Q2, V](s, a) (grad (3, K, B));
        with ``grad_new`` (2, K, B) also return the gradient of Σ grad_new ⊙ [Q1, Q2](s, ã)
        w.r.t. ã, (K, B, A), which adds nothing to the parameters' gradients (only
        rows [:B] of the Q networks enter them)."""
        k, b = self.members, grad.shape[2]
        q, v, gq3, gv3 = self._q3, self._v3, self._gq3, self._gv3
        xq, aq, x = saved[0], saved[1], saved[2]
        if grad_new is None:
            gq = grad[:2].reshape(2 * k, b, 1)
        else:
            gq = torch.stack([grad[:2], grad_new], 2).view(2 * k, 2 * b, 1)
        gv = grad[2].view(k, b, 1)
        rows = gq.shape[1]
        for i in range(len(q) - 2, 2, -2):
            hq_in, hv_in = saved[i], saved[i + 1]
            torch.bmm(hq_in[:, :b].transpose(1, 2), gq[:, :b], out=gq3[i])
            torch.sum(gq[:, :b], 1, keepdim=True, out=gq3[i + 1])
            torch.bmm(hv_in.transpose(1, 2), gv, out=gv3[i])
            torch.sum(gv, 1, keepdim=True, out=gv3[i + 1])
            gq = _leaky_relu_backward_(torch.bmm(gq, q[i].transpose(1, 2)), hq_in[:, :rows], self.slope)
            gv = _leaky_relu_backward_(torch.bmm(gv, v[i].transpose(1, 2)), hv_in, self.slope)
        torch.bmm(xq[:, :b].transpose(1, 2), gq[:, :b], out=gq3[0])
        torch.sum(gq[:, :b], 1, keepdim=True, out=gq3[1])
        torch.bmm(aq[:, :b].transpose(1, 2), gq[:, :b], out=gq3[2])
        torch.bmm(x.transpose(1, 2), gv, out=gv3[0])
        torch.sum(gv, 1, keepdim=True, out=gv3[1])
        if grad_new is None:
            return None
        return torch.bmm(gq[:, b:], q[2].transpose(1, 2)).view(2, k, b, -1).sum(0)

    def v_views(self) -> list[torch.Tensor]:
        """V's parameters of every member, (K, in, out) views: the source of the target step."""
        return [p[2] for i, p in enumerate(self.params) if i != 2]


def stacked_value(x: torch.Tensor, params: list[torch.Tensor], slope: float) -> torch.Tensor:
    """V(s) of K value nets with layers (K, in, out), (K, 1, out) (the critic's
    layout): x (K, B, D) scaled → (K, B)."""
    h = x
    for i, (w, b) in enumerate(zip(params[0::2], params[1::2])):
        if i:
            h = F.leaky_relu_(h, slope)
        h = torch.baddbmm(b, h, w)
    return h.squeeze(-1)
