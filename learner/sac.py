"""Delayed SAC (Haarnoja et al. 2018 with a value net, plus TD3's delayed actor).

Networks: policy π_θ, value V_ψ and its target V_ψ̄, twin critics Q_φ1, Q_φ2.
For a batch {(s_j, a_j, r_j, s'_j, d_j)}_{j=1..B}, with ã_j ~ π_θ(·|s_j) drawn
by reparameterisation (ã_j = tanh(μ_θ(s_j) + σ_θ(s_j) ⊙ ζ_j)):

    y^Q_j = r_j + γ (1 - d_j) V_ψ̄(s'_j)                                  (Q target)
    y^V_j = min_{i=1,2} Q_φi(s_j, ã_j) - α log π_θ(ã_j|s_j)               (V target)

    J_Q(φ_i) = 1/B Σ_j (Q_φi(s_j, a_j) - y^Q_j)²            i = 1, 2
    J_V(ψ)   = 1/B Σ_j (V_ψ(s_j) - y^V_j)²
    J_π(θ)   = 1/B Σ_j [α log π_θ(ã_j|s_j) - min_i Q_φi(s_j, ã_j)]
    J(α)     = -1/B Σ_j log α · (log π_θ(ã_j|s_j) + H̄)          (auto_alpha only)

    ψ̄ ← τ ψ + (1 - τ) ψ̄

Targets y are constants (no gradient). Every call k = 1, 2, … steps φ1, φ2, ψ
and then ψ̄; θ (and α) step only when k % policy_delay == 0, i.e. on every 2nd
call by default. d_j = 1 only for terminal transitions (reach, crash); a timeout
has d_j = 0 and bootstraps from V_ψ̄(s'_j).

How it is fast (bench/learner.py): no autograd graph at all. Q1, Q2 and V are
one stacked 3-member network (``CriticGroup``: a layer of all three is one
baddbmm, and Q(s, ã) reuses the observation projection of Q(s, a)); the
policy and the critics have hand-written backward passes that write straight
into flat gradient buffers (tests/learner/test_sac.py checks them against
autograd on the plain losses); one fused Adam steps the flat critic, policy
(policy calls only) and α tensors; the target update is two foreach ops, and
metrics cost one sync.

    >>> learner = DelayedSAC(layout, NetworkConfig(), SACConfig(), seed=0)  # doctest: +SKIP
    >>> metrics = learner.update(replay.sample(100))                         # doctest: +SKIP
"""

from __future__ import annotations

import copy
import math
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt
import torch

from scenaug.common.augment import ObsLayout
from scenaug.common.config import NetworkConfig, SACConfig
from scenaug.common.errors import CheckpointError
from scenaug.common.seeding import derive_seed
from scenaug.common.networks import (
    CriticGroup,
    Policy,
    TwinQ,
    ValueNet,
    flatten_parameters,
    policy_weights,
    resolve_device,
)
from scenaug.learner.replay import Batch

METRIC_NAMES = ("loss/q1", "loss/q2", "loss/v", "loss/policy", "q/mean", "policy/entropy", "alpha")


def sac_targets(
    rew: torch.Tensor,
    done: torch.Tensor,
    v_next: torch.Tensor,
    min_q_new: torch.Tensor,
    log_prob_new: torch.Tensor,
    gamma: float,
    alpha: float | torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """(y^Q, y^V) of the module docstring: r + γ(1-d)V_ψ̄(s') and min Q(s,ã) - α log π(ã|s)."""
    return rew + gamma * (1.0 - done) * v_next, min_q_new - alpha * log_prob_new


class Losses(NamedTuple):
    """Everything one update optimises, exposed so tests can check the targets
    (values only: the gradients come from DelayedSAC._backward, not autograd)."""

    q_data: torch.Tensor
    """Q_φi(s, a), shape (2, B)."""
    q_target: torch.Tensor
    v_target: torch.Tensor
    log_prob: torch.Tensor
    loss_q: torch.Tensor
    """J_Q(φ1) + J_Q(φ2) (the per-critic values are the metrics loss/q1, loss/q2)."""
    loss_v: torch.Tensor
    loss_policy: torch.Tensor
    loss_alpha: torch.Tensor | None


def _make_adam(params: list[torch.nn.Parameter], lr: float) -> torch.optim.Adam:
    """Fused Adam (one kernel over all tensors; much faster than the per-tensor
    loop torch defaults to on CPU), else foreach where fused is unavailable."""
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError):  # pragma: no cover - old torch / exotic device
        return torch.optim.Adam(params, lr=lr, foreach=True)


class DelayedSAC:
    """The learner core: state (networks, optimiser, α, counter, RNG) plus ``update``.

    Call sequence::

        learner = DelayedSAC(layout, net_cfg, sac_cfg, seed)
        metrics = learner.update(batch)        # as often as the schedule says
        weights = learner.policy_weights()     # to publish to actors
        save_checkpoint(path, {"sac": learner.state_dict(), ...})
        learner.load_state_dict(load_checkpoint(path)["sac"])

    ``update`` depends only on this state and the batch: the exploration noise
    and the dropout masks of the training pass come from the learner's own
    generator, saved with the state. ``compile=True`` runs the forward pass
    through ``torch.compile`` (slow to start; see bench/learner.py).

    The parameters of ``policy``, ``q`` and ``v`` are views of flat tensors the
    optimiser steps (``flatten_parameters``, ``CriticGroup``): load weights with
    load_state_dict, and build a new learner rather than ``.to()`` a module.
    """

    def __init__(
        self, layout: ObsLayout, net_cfg: NetworkConfig, sac_cfg: SACConfig, seed: int, compile: bool = False
    ) -> None:
        self.layout, self.net_cfg, self.cfg = layout, net_cfg, sac_cfg
        self.device = resolve_device(sac_cfg.device)
        with torch.random.fork_rng(devices=[]):  # seeded init without touching global RNG
            torch.manual_seed(derive_seed(seed, "init"))
            self.policy = Policy(layout, net_cfg).train()
            self.v = ValueNet(layout, net_cfg)
            self.q = TwinQ(layout, net_cfg)
        self.v_targ = copy.deepcopy(self.v).requires_grad_(False)
        for module in (self.policy, self.v, self.v_targ, self.q):
            module.to(self.device)
        # From here on the parameters of q, v and policy are views of flat tensors.
        self.critic = CriticGroup(self.q, self.v)
        self._policy_flat = flatten_parameters(list(self.policy.parameters()))
        self._policy_grad = self._policy_flat.grad
        self.log_alpha = torch.nn.Parameter(torch.tensor(math.log(sac_cfg.alpha), device=self.device))
        params = [self.critic.flat, self._policy_flat] + ([self.log_alpha] if sac_cfg.auto_alpha else [])
        self.opt = _make_adam(params, sac_cfg.lr)
        self._v_params = list(self.v.parameters())
        self._v_targ_params = list(self.v_targ.parameters())
        self.gen = torch.Generator(self.device).manual_seed(derive_seed(seed, "update"))
        self.act_gen = torch.Generator(self.device).manual_seed(derive_seed(seed, "act"))
        self._updates = 0
        self._forward_fn = torch.compile(self._forward) if compile else self._forward

    @property
    def updates(self) -> int:
        """Number of completed ``update`` calls (critic updates)."""
        return self._updates

    @property
    def policy_updates(self) -> int:
        return self._updates // self.cfg.policy_delay

    @property
    def alpha(self) -> float:
        return float(self.log_alpha.detach().exp()) if self.cfg.auto_alpha else self.cfg.alpha

    def draw_noise(self, batch_size: int) -> tuple[torch.Tensor | None, torch.Tensor]:
        """(dropout masks, ζ) of one update, from the learner's generator."""
        masks = self.policy.dropout_masks(batch_size, self.gen)
        zeta = torch.randn((batch_size, self.policy.act_dim), generator=self.gen, device=self.device)
        return masks, zeta

    @torch.no_grad()
    def compute_losses(
        self, batch: Batch, masks: torch.Tensor | None, zeta: torch.Tensor, update_policy: bool
    ) -> Losses:
        """Forward passes, targets and losses of one update (no optimiser step):
        a pure function of the networks, the batch and the noise (masks, ζ).
        ``loss_alpha`` is None unless auto_alpha and ``update_policy``."""
        out = self._forward(batch, masks, zeta)[0]
        return out if update_policy else out._replace(loss_alpha=None)

    def _forward(
        self, batch: Batch, masks: torch.Tensor | None, zeta: torch.Tensor
    ) -> tuple[Losses, tuple[Any, ...]]:
        """(losses, what ``_backward`` needs); call under no_grad."""
        s, a, r, s2, d = batch
        cfg = self.cfg
        alpha = self.log_alpha.detach().exp() if cfg.auto_alpha else cfg.alpha
        mu, log_std, pol_saved = self.policy.forward_train(s, masks)
        a_new, log_prob = self.policy.squash(mu, log_std, zeta)
        vals, q_new, critic_saved = self.critic.forward(s, a, a_new)  # [Q1, Q2, V](s, a), [Q1, Q2](s, ã)
        min_q_new = q_new.amin(0)
        q_target, v_target = sac_targets(r, d, self.v_targ(s2), min_q_new, log_prob, cfg.gamma, alpha)
        err = vals - torch.stack([q_target, q_target, v_target])
        per = err.square().mean(1)  # J_Q1, J_Q2, J_V
        loss_policy = (alpha * log_prob - min_q_new).mean()
        loss_alpha = -(self.log_alpha.detach() * (log_prob + cfg.target_entropy)).mean() if cfg.auto_alpha else None
        out = Losses(vals[:2], q_target, v_target, log_prob, per[0] + per[1], per[2], loss_policy, loss_alpha)
        return out, (err, per, log_std, a_new, log_prob, q_new, min_q_new, pol_saved, critic_saved, alpha)

    def _backward(
        self, masks: torch.Tensor | None, zeta: torch.Tensor, saved: tuple[Any, ...], update_policy: bool
    ) -> None:
        """Gradients of J_Q1 + J_Q2 + J_V (+ J_π and J(α) when ``update_policy``)
        into the ``.grad`` of every optimised tensor; policy and α get None on
        the other calls, so Adam skips them.

        J_π: dJ/dmin Q = -1/B goes to the minimising member (split on ties, like
        amin), back through Q(s, ã) to ã (``CriticGroup.backward``); then with
        ã = tanh(u), u = μ + σ ⊙ ζ and ∂log π/∂u = 2 tanh u (see ``Policy.squash``):
        ∂J/∂μ = ∂J/∂u = g_ã ⊙ (1 - ã²) + 2α ã / B and ∂J/∂log σ = ∂J/∂u ⊙ σζ - α / B
        (zero where log σ is clamped)."""
        err, _, log_std, a_new, log_prob, q_new, min_q_new, pol_saved, critic_saved, alpha = saved
        n = err.shape[1]
        grad_new = None
        if update_policy:
            tie = (q_new == min_q_new).to(q_new.dtype)
            grad_new = tie.div_(tie.sum(0)).mul_(-1.0 / n)
        g_act = self.critic.backward(critic_saved, err * (2.0 / n), grad_new)
        if g_act is None:
            self._policy_flat.grad = self.log_alpha.grad = None
            return
        g_u = torch.addcmul(g_act, g_act, a_new.square(), value=-1.0).add_(a_new * (2.0 * alpha / n))
        unclamped = log_std == pol_saved[-1][:, self.policy.act_dim :]
        g_log_std = (g_u * log_std.exp().mul_(zeta)).sub_(alpha / n).mul_(unclamped)
        self.policy.backward_train(pol_saved, masks, torch.cat([g_u, g_log_std], 1))
        self._policy_flat.grad = self._policy_grad
        if self.cfg.auto_alpha:
            self.log_alpha.grad = -(log_prob.mean() + self.cfg.target_entropy)

    @torch.no_grad()
    def update(self, batch: Batch) -> dict[str, float]:
        """One delayed-SAC step on ``batch``; returns metrics (one device sync).

        "policy/updated" is 1.0 on the calls that stepped θ (every policy_delay-th).
        """
        if batch.obs.device != self.device:
            batch = batch.to(self.device)
        self._updates += 1
        update_policy = self._updates % self.cfg.policy_delay == 0
        masks, zeta = self.draw_noise(batch.obs.shape[0])
        out, saved = self._forward_fn(batch, masks, zeta)
        self._backward(masks, zeta, saved, update_policy)
        self.opt.step()
        self._update_target()
        per = saved[1]
        head = torch.stack([out.loss_policy, out.q_data.mean(), -out.log_prob.mean(), self.log_alpha.exp()])
        metrics = dict(zip(METRIC_NAMES, torch.cat([per, head]).tolist()))
        if not self.cfg.auto_alpha:
            metrics["alpha"] = self.cfg.alpha
        metrics["policy/updated"] = 1.0 if update_policy else 0.0
        return metrics

    @torch.no_grad()
    def _update_target(self) -> None:
        """ψ̄ ← τ ψ + (1 - τ) ψ̄ = ψ̄ + τ (ψ - ψ̄), as one multi-tensor lerp."""
        torch._foreach_lerp_(self._v_targ_params, self._v_params, self.cfg.tau)

    def act(self, obs: npt.NDArray[np.floating], deterministic: bool = False) -> np.ndarray:
        """Act like an actor would (dropout off), drawing from a generator of its
        own so that acting never shifts the update's random stream."""
        return self.policy.act(obs, deterministic, self.act_gen)

    def policy_weights(self) -> dict[str, np.ndarray]:
        """The policy as name → float32 array, for the wire."""
        return policy_weights(self.policy)

    def state_dict(self) -> dict[str, Any]:
        """All networks, the optimiser, α, the counter and both RNG states, as
        plain tensors and Python scalars (loadable with weights_only=True)."""
        return {
            "policy": self.policy.state_dict(),
            "v": self.v.state_dict(),
            "v_targ": self.v_targ.state_dict(),
            "q": self.q.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "optim": self.opt.state_dict(),
            "updates": self._updates,
            "gen": self.gen.get_state(),
            "act_gen": self.act_gen.get_state(),
            "auto_alpha": self.cfg.auto_alpha,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore ``state_dict()`` output; raises CheckpointError on a mismatch
        (e.g. a checkpoint from other network widths or auto_alpha setting)."""
        try:
            if bool(state["auto_alpha"]) != self.cfg.auto_alpha:
                raise CheckpointError(
                    f"sac: checkpoint has auto_alpha={state['auto_alpha']}, config has {self.cfg.auto_alpha}"
                )
            for name in ("policy", "v", "v_targ", "q"):
                getattr(self, name).load_state_dict(state[name])
            with torch.no_grad():
                self.log_alpha.copy_(state["log_alpha"])
            self.opt.load_state_dict(state["optim"])
            self.gen.set_state(state["gen"].cpu())
            self.act_gen.set_state(state["act_gen"].cpu())
            self._updates = int(state["updates"])
        except KeyError as exc:
            raise CheckpointError(f"sac: checkpoint lacks {exc}") from exc
        except (RuntimeError, ValueError) as exc:
            if isinstance(exc, CheckpointError):
                raise
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise CheckpointError(f"sac: checkpoint does not fit this learner: {first}") from exc
