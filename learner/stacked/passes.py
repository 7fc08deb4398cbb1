"""The hand-written passes of ``scenaug.common.algorithms.sac.fused``, for K members at once.

Every tensor gains a member axis k = 0..K-1 and every matmul becomes a
batched one over it, so one kernel serves all members and the per-op cost of
a single learner's small layers is paid once per update, not once per
member. Member k's arithmetic is that of the single learner: nothing here
mixes members (no reduction over k), so a NaN in one member's batch stays in
that member.

* ``StackedPolicy``: per layer W (K, out, in) (nn.Linear's layout per member)
  and b (K, out); h_{l+1}[k] = leaky_relu(h_l[k] W_l[k]ᵀ + b_l[k]) ⊙ mask_l[k].
* ``StackedCritic``: Q1, Q2 and V of every member as one 3K-network group,
  stored role-major: per layer (3, K, in, out), viewed (3K, in, out), so the
  Q networks of all members (rows [:2K]) and the V networks (rows [2K:]) are
  views, and ``layer[:, k]`` is member k's single ``CriticGroup`` layer; the
  action weights are (2, K, A, H). Q(s, a) and Q(s, ã) run as one batch of
  2B rows, so each layer's Q weights are read once for both. (Member-major
  (K, 3, …) layers would copy the Q rows out of every layer on every pass;
  this layout took K = 5 from about 1.2x to 1.4x the single learner's rate on
  the 2-core dev box, bench/stacked_update.py.)

Gradients go straight into preallocated buffers shaped like the parameters
(``grads``), which ``scenaug.learner.stacked.adam.StackedAdam`` steps.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F

from scenaug.common.algorithms.sac.fused import _leaky_relu_backward_


def _zeros(shapes: list[tuple[int, ...]], device: torch.device) -> list[torch.Tensor]:
    return [torch.zeros(shape, device=device) for shape in shapes]


def _as3(t: torch.Tensor) -> torch.Tensor:
    """(g, K, …) → (gK, …), a view."""
    return t.view(-1, *t.shape[2:])


class Workspace:
    """Named buffers for the large intermediates of an update, reused by every
    update: a fresh (K, B, H) tensor per op lets the allocator hand the memory
    back to the OS between updates and fault it in again (at K = 5 about 900
    page faults and an eighth of the update's time, none for a single learner,
    whose tensors are small); reused, they also stay warm in cache.

    A buffer lives until the same name is asked for again: one update's
    activations are read by its backward pass and overwritten by the next.
    """

    def __init__(self, device: torch.device) -> None:
        self.device = device
        self._buffers: dict[str, torch.Tensor] = {}

    def __call__(self, name: str, *shape: int) -> torch.Tensor:
        buf = self._buffers.get(name)
        if buf is None or buf.shape != shape:
            buf = self._buffers[name] = torch.empty(shape, device=self.device)
        return buf


class StackedPolicy:
    """K policies: ``params`` = [W_0, b_0, …, W_head, b_head] in ``Policy.parameters()``
    order, each with the member axis in front, and matching ``grads``."""

    def __init__(self, members: int, sizes: list[int], act_dim: int, slope: float, ws: Workspace) -> None:
        outs = [*sizes[1:], 2 * act_dim]
        shapes: list[tuple[int, ...]] = []
        for fan_in, fan_out in zip(sizes, outs):
            shapes += [(members, fan_out, fan_in), (members, fan_out)]
        self.params, self.grads = _zeros(shapes, ws.device), _zeros(shapes, ws.device)
        self.slope, self.act_dim, self.ws = slope, act_dim, ws

    def forward(
        self, x: torch.Tensor, masks: torch.Tensor | None, log_std_min: float, log_std_max: float
    ) -> tuple[torch.Tensor, torch.Tensor, list[torch.Tensor]]:
        """(μ, log σ) of shape (K, B, A) from scaled observations x (K, B, D) and
        masks (K, L, B, H) or None, and the layer inputs for ``backward``."""
        h, saved = x, [x]
        weights, biases = self.params[0::2], self.params[1::2]
        k, b = x.shape[0], x.shape[1]
        for i, (w, bias) in enumerate(zip(weights, biases)):
            out = self.ws(f"pi.h{i}", k, b, w.shape[1])
            h = torch.baddbmm(bias.unsqueeze(1), h, w.transpose(1, 2), out=out)
            if i < len(weights) - 1:
                F.leaky_relu_(h, self.slope)
                if masks is not None:
                    h.mul_(masks[:, i])  # masks >= 0 keep the sign backward reads
            saved.append(h)
        mu, log_std = h.chunk(2, dim=-1)
        return mu, log_std.clamp(log_std_min, log_std_max), saved

    def backward(self, saved: list[torch.Tensor], masks: torch.Tensor | None, grad_out: torch.Tensor) -> None:
        """Gradient of Σ grad_out ⊙ [μ, log σ_raw] (K, B, 2A) into ``grads``."""
        g = grad_out
        for i in range(len(self.params) // 2 - 1, -1, -1):
            torch.bmm(g.transpose(1, 2), saved[i], out=self.grads[2 * i])
            torch.sum(g, 1, out=self.grads[2 * i + 1])
            if i == 0:
                break
            w = self.params[2 * i]
            g_in = torch.bmm(g, w, out=self.ws(f"pi.g{i}", g.shape[0], g.shape[1], w.shape[2]))
            g = _leaky_relu_backward_(g_in, saved[i], self.slope)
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

    def __init__(self, members: int, obs_dim: int, act_dim: int, units: list[int], slope: float, ws: Workspace) -> None:
        k = members
        shapes: list[tuple[int, ...]] = [(3, k, obs_dim, units[0]), (3, k, 1, units[0]), (2, k, act_dim, units[0])]
        for fan_in, fan_out in zip(units, [*units[1:], 1]):
            shapes += [(3, k, fan_in, fan_out), (3, k, 1, fan_out)]
        self.params, self.grads = _zeros(shapes, ws.device), _zeros(shapes, ws.device)
        self.members, self.slope, self.ws = members, slope, ws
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
        q, v, ws = self._q3, self._v3, self.ws
        xq = ws("q.x", 2 * k, 2 * b, x.shape[2]).view(2, k, 2, b, -1)
        xq.copy_(x.unsqueeze(0).unsqueeze(2).expand_as(xq))
        xq = xq.view(2 * k, 2 * b, -1)
        aq = ws("q.a", 2 * k, 2 * b, act.shape[2]).view(2, k, 2, b, -1)
        aq[:, :, 0], aq[:, :, 1] = act, act_new  # rows [:B]: (s, a), [B:]: (s, ã)
        aq = aq.view(2 * k, 2 * b, -1)
        hq = torch.baddbmm(q[1], xq, q[0], out=ws("q.h0", 2 * k, 2 * b, q[0].shape[2])).baddbmm_(aq, q[2])
        hv = torch.baddbmm(v[1], x, v[0], out=ws("v.h0", k, b, v[0].shape[2]))
        saved = [xq, aq, x]
        for i in range(3, len(q), 2):
            saved += [F.leaky_relu_(hq, self.slope), F.leaky_relu_(hv, self.slope)]
            hq = torch.baddbmm(q[i + 1], hq, q[i], out=ws(f"q.h{i}", 2 * k, 2 * b, q[i].shape[2]))
            hv = torch.baddbmm(v[i + 1], hv, v[i], out=ws(f"v.h{i}", k, b, v[i].shape[2]))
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
        q, v, gq3, gv3, ws = self._q3, self._v3, self._gq3, self._gv3, self.ws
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
            gq_in = torch.bmm(gq, q[i].transpose(1, 2), out=ws(f"q.g{i}.{rows}", 2 * k, rows, q[i].shape[1]))
            gv_in = torch.bmm(gv, v[i].transpose(1, 2), out=ws(f"v.g{i}", k, b, v[i].shape[1]))
            gq = _leaky_relu_backward_(gq_in, hq_in[:, :rows], self.slope)
            gv = _leaky_relu_backward_(gv_in, hv_in, self.slope)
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


def stacked_value(x: torch.Tensor, params: list[torch.Tensor], slope: float, ws: Workspace) -> torch.Tensor:
    """V(s) of K value nets with layers (K, in, out), (K, 1, out) (the critic's
    layout): x (K, B, D) scaled → (K, B)."""
    h = x
    for i, (w, b) in enumerate(zip(params[0::2], params[1::2])):
        if i:
            h = F.leaky_relu_(h, slope)
        h = torch.baddbmm(b, h, w, out=ws(f"vt.h{i}", x.shape[0], x.shape[1], w.shape[2]))
    return h.squeeze(-1)
