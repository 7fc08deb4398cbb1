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
has d_j = 0 and bootstraps from V_ψ̄(s'_j). One sample ã serves both y^V and J_π,
and J_π sees the critics before this call's step.

Two learners implement this, chosen by ``sac.impl`` through ``reference.make_sac``
(there because it builds on this module):

* ``DelayedSAC`` (``"fused"``, the default): no autograd graph; the gradients
  come from the hand-written passes of :mod:`.fused` (about 1.4x
  the updates/s of the tuned autograd update on a 2-core CPU, bench/learner.py).
* ``AutogradDelayedSAC`` (``"autograd"``, :mod:`.reference`): the
  same update with torch autograd, for users who change the networks (the
  fused backward passes are written for exactly these MLPs).

Both share the state handling of ``SACBase`` (seeded init, noise streams,
acting, weights, checkpoints), so the same seed gives both the same initial
networks and the same noise; SAC-v2 (``..sac_v2``) shares it with its own networks.

    >>> learner = DelayedSAC(layout, NetworkConfig(), SACConfig(), seed=0)  # doctest: +SKIP
    >>> metrics = learner.update(replay.sample(100))                     # doctest: +SKIP
"""

from __future__ import annotations

import copy
import math
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt
import torch

from scenaug.common.algorithms.interface import Batch
from scenaug.common.algorithms.sac.fused import Forward, FusedSAC
from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import NetworkConfig, SACConfig
from scenaug.common.errors import CheckpointError
from scenaug.common.networks import Policy, TwinQ, ValueNet, policy_weights, resolve_device
from scenaug.common.seeding import derive_seed
from scenaug.common.wire.columns import TransitionColumns

METRIC_NAMES = (
    "learner/loss/q1",
    "learner/loss/q2",
    "learner/loss/v",
    "learner/loss/policy",
    "learner/q/mean",
    "learner/policy/entropy",
    "learner/alpha",
)
"""The metrics of one update, named once: the learner's stats and the rerun entity paths use these names."""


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
    """Everything one update optimises, by the names of the module docstring."""

    q_data: torch.Tensor
    """Q_φi(s, a), shape (2, B)."""
    q_target: torch.Tensor
    v_target: torch.Tensor
    log_prob: torch.Tensor
    loss_q1: torch.Tensor
    loss_q2: torch.Tensor
    loss_v: torch.Tensor
    loss_policy: torch.Tensor
    loss_alpha: torch.Tensor | None
    """J(α); None unless auto_alpha."""

    @property
    def loss_q(self) -> torch.Tensor:
        """J_Q(φ1) + J_Q(φ2)."""
        return self.loss_q1 + self.loss_q2


def make_adam(params: list[torch.nn.Parameter], lr: float) -> torch.optim.Adam:
    """Fused Adam (one kernel over all tensors; much faster than the per-tensor
    loop torch defaults to on CPU), else foreach where fused is unavailable."""
    try:
        return torch.optim.Adam(params, lr=lr, fused=True)
    except (RuntimeError, TypeError):  # pragma: no cover - old torch / exotic device
        return torch.optim.Adam(params, lr=lr, foreach=True)


def unfit(who: str, exc: Exception) -> CheckpointError:
    """The one line of a checkpoint whose state does not fit a learner (a missing key, a shape)."""
    if isinstance(exc, KeyError):
        return CheckpointError(f"{who}: checkpoint lacks {exc}")
    first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return CheckpointError(f"{who}: checkpoint does not fit this learner: {first}")


class SACBase:
    """State every SAC learner holds (delayed SAC, both impls, and SAC-v2): networks
    (seeded init), log α, the update counter and two generators, plus acting,
    weights and checkpoints.

    ``update`` depends only on this state and the batch: the exploration noise
    and the dropout masks of the training pass come from ``gen``, saved with the
    state. Subclasses set ``IMPL``, build their optimisers and implement ``update``;
    one with other networks than delayed SAC's also sets ``MODULES`` and ``_build_networks``.
    """

    IMPL = ""
    IMPL_UNSAID = "fused"
    """The ``impl`` of a checkpoint that does not say (older than the choice: the fused learner)."""
    name = "delayed_sac"
    metric_names: tuple[str, ...] = METRIC_NAMES
    MODULES: tuple[str, ...] = ("policy", "v", "v_targ", "q")
    """Its networks, by attribute and state-dict key."""

    def __init__(self, layout: ObsLayout, net_cfg: NetworkConfig, sac_cfg: SACConfig, seed: int) -> None:
        self.layout, self.net_cfg, self.cfg = layout, net_cfg, sac_cfg
        self.device = resolve_device(sac_cfg.device)
        with torch.random.fork_rng(devices=[]):  # seeded init without touching global RNG
            torch.manual_seed(derive_seed(seed, "init"))
            self._build_networks()
        self.log_alpha = torch.nn.Parameter(torch.tensor(math.log(sac_cfg.alpha), device=self.device))
        self.gen = torch.Generator(self.device).manual_seed(derive_seed(seed, "update"))
        self.act_gen = torch.Generator(self.device).manual_seed(derive_seed(seed, "act"))
        self._updates = 0

    def _build_networks(self) -> None:
        """π_θ, V_ψ, twin Q_φ (drawn in this order from the init seed) and the target V_ψ̄."""
        self.policy = Policy(self.layout, self.net_cfg).train()
        self.v = ValueNet(self.layout, self.net_cfg)
        self.q = TwinQ(self.layout, self.net_cfg)
        self.v_targ = copy.deepcopy(self.v).requires_grad_(False)
        for module in (self.policy, self.v, self.v_targ, self.q):
            module.to(self.device)
        self._src_params: list[torch.Tensor] = list(self.v.parameters())  # what _update_target tracks
        self._targ_params: list[torch.Tensor] = list(self.v_targ.parameters())

    @property
    def updates(self) -> int:
        """Number of completed ``update`` calls (critic updates)."""
        return self._updates

    @property
    def policy_version(self) -> int:
        """θ's step count: the version of the weights actors act with."""
        return self._updates // self.cfg.policy_delay

    def priorities(self) -> None:
        """Uniform replay: no priorities."""
        return None

    def observe(self, columns: TransitionColumns, source: str) -> dict[str, float]:
        """SAC learns from replay alone."""
        return {}

    @property
    def alpha(self) -> float:
        return float(self.log_alpha.detach().exp()) if self.cfg.auto_alpha else self.cfg.alpha

    def _alpha_now(self) -> float | torch.Tensor:
        """α for this update's losses, as a constant (a tensor under auto_alpha: no sync)."""
        return self.log_alpha.detach().exp() if self.cfg.auto_alpha else self.cfg.alpha

    def _begin_update(self, batch: Batch) -> tuple[Batch, bool]:
        """Count the call; (batch on this device, whether θ and α step now)."""
        if batch.obs.device != self.device:
            batch = batch.to(self.device)
        self._updates += 1
        return batch, self._updates % self.cfg.policy_delay == 0

    def draw_noise(self, batch_size: int) -> tuple[torch.Tensor | None, torch.Tensor]:
        """(dropout masks, ζ) of one update, from the learner's generator."""
        masks = self.policy.dropout_masks(batch_size, self.gen)
        zeta = torch.randn((batch_size, self.policy.act_dim), generator=self.gen, device=self.device)
        return masks, zeta

    def _metrics(self, out: Losses, update_policy: bool) -> dict[str, float]:
        """The metrics of one delayed-SAC update, with one device sync."""
        values = [out.loss_q1, out.loss_q2, out.loss_v, out.loss_policy, out.q_data.mean(), -out.log_prob.mean()]
        return self._report(values, update_policy)

    def _report(self, values: list[torch.Tensor], update_policy: bool) -> dict[str, float]:
        """``metric_names`` from ``values`` and α (one device sync), and whether θ stepped."""
        metrics = dict(zip(self.metric_names, torch.stack([*values, self.log_alpha.detach().exp()]).tolist()))
        if not self.cfg.auto_alpha:
            metrics["learner/alpha"] = self.cfg.alpha
        metrics["learner/policy/updated"] = 1.0 if update_policy else 0.0
        return metrics

    @torch.no_grad()
    def _update_target(self) -> None:
        """ψ̄ ← τ ψ + (1 - τ) ψ̄ = ψ̄ + τ (ψ - ψ̄), as one multi-tensor lerp, on every
        ``target_update_every``-th critic update (the authors' code: every 2nd)."""
        if self._updates % self.cfg.target_update_every == 0:
            torch._foreach_lerp_(self._targ_params, self._src_params, self.cfg.tau)

    def act(self, obs: npt.NDArray[np.floating], deterministic: bool = False) -> np.ndarray:
        """Act like an actor would (dropout off), drawing from a generator of its
        own so that acting never shifts the update's random stream."""
        return self.policy.act(obs, deterministic, self.act_gen)

    def policy_weights(self) -> dict[str, np.ndarray]:
        """The policy as name → float32 array, for the wire."""
        return policy_weights(self.policy)

    def update(self, batch: Batch) -> dict[str, float]:
        raise NotImplementedError

    def _make_optimisers(self, critic_params: list[torch.nn.Parameter]) -> None:
        """The autograd learners' Adams: critics, θ and (auto_alpha) α; the fused one has its own."""
        self.critic_opt = make_adam(critic_params, self.cfg.lr)
        self.policy_opt = make_adam(list(self.policy.parameters()), self.cfg.lr)
        self.alpha_opt = make_adam([self.log_alpha], self.cfg.lr) if self.cfg.auto_alpha else None

    def _optim_state(self) -> dict[str, Any]:
        state = {"critic": self.critic_opt.state_dict(), "policy": self.policy_opt.state_dict()}
        if self.alpha_opt is not None:
            state["alpha"] = self.alpha_opt.state_dict()
        return state

    def _load_optim_state(self, state: dict[str, Any]) -> None:
        self.critic_opt.load_state_dict(state["critic"])
        self.policy_opt.load_state_dict(state["policy"])
        if self.alpha_opt is not None:
            self.alpha_opt.load_state_dict(state["alpha"])

    def state_dict(self) -> dict[str, Any]:
        """All networks, the optimiser, α, the counter and both RNG states, as
        plain tensors and Python scalars (loadable with weights_only=True)."""
        return {
            **{name: getattr(self, name).state_dict() for name in self.MODULES},
            "log_alpha": self.log_alpha.detach().clone(),
            "optim": self._optim_state(),
            "updates": self._updates,
            "gen": self.gen.get_state(),
            "act_gen": self.act_gen.get_state(),
            "auto_alpha": self.cfg.auto_alpha,
            "impl": self.IMPL,
            "algorithm": self.name,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore ``state_dict()`` output; raises CheckpointError on a mismatch
        (other network widths, auto_alpha setting or sac.impl). Older checkpoints may lack
        "algorithm" (delayed SAC's), "impl" (``IMPL_UNSAID``) or "act_gen" (SAC-v2's)."""
        who = self.name
        try:
            found = state.get("algorithm", "delayed_sac")
            if found != self.name:
                raise CheckpointError(f"{who}: checkpoint is of algorithm {found!r}, config has {self.name!r}")
            if bool(state["auto_alpha"]) != self.cfg.auto_alpha:
                raise CheckpointError(
                    f"{who}: checkpoint has auto_alpha={state['auto_alpha']}, config has {self.cfg.auto_alpha}"
                )
            impl = state.get("impl", self.IMPL_UNSAID)
            if impl != self.IMPL:
                raise CheckpointError(f"{who}: checkpoint has sac.impl={impl!r}, config has {self.IMPL!r}")
            for name in self.MODULES:
                getattr(self, name).load_state_dict(state[name])
            with torch.no_grad():
                self.log_alpha.copy_(state["log_alpha"])
            self._load_optim_state(state["optim"])
            self.gen.set_state(state["gen"].cpu())
            if "act_gen" in state:
                self.act_gen.set_state(state["act_gen"].cpu())
            self._updates = int(state["updates"])
        except CheckpointError:
            raise
        except (KeyError, RuntimeError, ValueError) as exc:
            raise unfit(who, exc) from exc


class DelayedSAC(SACBase):
    """The default learner: the losses above, their gradients from ``FusedSAC``.

    Call sequence::

        learner = DelayedSAC(layout, net_cfg, sac_cfg, seed)
        metrics = learner.update(batch)        # as often as the schedule says
        weights = learner.policy_weights()     # to publish to actors
        save_checkpoint(path, {"sac": learner.state_dict(), ...})
        learner.load_state_dict(load_checkpoint(path)["sac"])

    ``compile=True`` runs the forward pass through ``torch.compile`` (slow to
    start; see bench/learner.py). The parameters of ``policy``, ``q`` and ``v``
    are views of flat tensors the optimiser steps: load weights with
    load_state_dict, and build a new learner rather than ``.to()`` a module.
    """

    IMPL = "fused"

    def __init__(
        self, layout: ObsLayout, net_cfg: NetworkConfig, sac_cfg: SACConfig, seed: int, compile: bool = False
    ) -> None:
        super().__init__(layout, net_cfg, sac_cfg, seed)
        # From here on the parameters of q, v and policy are views of flat tensors.
        self.fused = FusedSAC(self.policy, self.q, self.v, self.log_alpha, sac_cfg)
        self.opt = make_adam(self.fused.parameters(), sac_cfg.lr)
        self._forward_fn = torch.compile(self._forward) if compile else self._forward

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
    ) -> tuple[Losses, Forward, torch.Tensor, torch.Tensor, float | torch.Tensor]:
        """(losses, network outputs, err, min Q(s, ã), α): what ``FusedSAC.backward``
        needs; call under no_grad."""
        s, a, r, s2, d = batch.transitions
        cfg, alpha = self.cfg, self._alpha_now()
        fwd = self.fused.forward(s, a, masks, zeta)  # ã, log π(ã|s), [Q1, Q2, V](s, a), [Q1, Q2](s, ã)
        min_q_new = fwd.q_new.amin(0)
        q_target, v_target = sac_targets(r, d, self.v_targ(s2), min_q_new, fwd.log_prob, cfg.gamma, alpha)
        err = fwd.values - torch.stack([q_target, q_target, v_target])
        loss_q1, loss_q2, loss_v = err.square().mean(1)
        loss_policy = (alpha * fwd.log_prob - min_q_new).mean()
        loss_alpha = (
            -(self.log_alpha.detach() * (fwd.log_prob + cfg.target_entropy)).mean() if cfg.auto_alpha else None
        )
        out = Losses(
            fwd.values[:2], q_target, v_target, fwd.log_prob, loss_q1, loss_q2, loss_v, loss_policy, loss_alpha
        )
        return out, fwd, err, min_q_new, alpha

    @torch.no_grad()
    def update(self, batch: Batch) -> dict[str, float]:
        """One delayed-SAC step on ``batch``; returns metrics (one device sync).

        "learner/policy/updated" is 1.0 on the calls that stepped θ (every policy_delay-th).
        """
        batch, update_policy = self._begin_update(batch)
        masks, zeta = self.draw_noise(batch.obs.shape[0])
        out, fwd, err, min_q_new, alpha = self._forward_fn(batch, masks, zeta)
        self.fused.backward(fwd, err, min_q_new, alpha, update_policy)
        self.opt.step()
        self._update_target()
        return self._metrics(out, update_policy)

    def _optim_state(self) -> dict[str, Any]:
        return self.opt.state_dict()

    def _load_optim_state(self, state: dict[str, Any]) -> None:
        self.opt.load_state_dict(state)

