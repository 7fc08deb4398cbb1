"""State every stacked delayed-SAC learner holds: K members along a leading axis.

Member k of a stacked learner is the single learner (``scenaug.common.algorithms.sac.learning``)
of seed ``seeds[k]``: the same initial networks, log α, generators and
counters (they are imported from one built for that seed), the same noise
drawn in the same order, the same schedule on its own counter. ``StackedBase``
owns what does not depend on how the gradients are computed:

* the schedule (``_plan``): which members train this call (``active``), and
  of those which step θ and α (updates_k % policy_delay == 0 after counting
  the call) and which move ψ̄ (updates_k % target_update_every == 0);
* the noise (``_draw_noise``): dropout masks and ζ of each training member
  from that member's generator, exactly as ``SACBase.draw_noise``;
* acting and weights through per-member ``Policy`` shells whose parameters
  are views of the stacked tensors (``member_policy``);
* the conversion to and from the single learner's ``state_dict`` through
  shells of all four networks (``member_state_dict``, ``load_member_state_dict``).

Subclasses allocate the stacked parameters, say which views each member's
modules hold (``_member_views``), run the update and convert the optimizer.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, NamedTuple

import numpy as np
import numpy.typing as npt
import torch
from torch import nn

from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import NetworkConfig, SACConfig
from scenaug.common.networks import (
    Policy,
    TwinQ,
    ValueNet,
    draw_dropout_words,
    dropout_masks_from_words,
    policy_weights,
    resolve_device,
)
from scenaug.common.algorithms.interface import Batch
from scenaug.common.algorithms.sac.learning import METRIC_NAMES, SACBase
from scenaug.common.wire.columns import ACTION_DIM

MODULES = ("policy", "q", "v", "v_targ")
"""The networks of a member, by their names in ``SACBase`` and its state dict."""


class Plan(NamedTuple):
    """Who does what in one ``update`` call, per member (bool (K,) each)."""

    active: npt.NDArray[np.bool_]
    policy: npt.NDArray[np.bool_]
    """Steps θ (and α) now."""
    target: npt.NDArray[np.bool_]
    """Moves ψ̄ towards ψ now."""


def _bind(module: nn.Module, views: Sequence[torch.Tensor]) -> None:
    """Make ``module``'s parameters (in ``parameters()`` order) the given views."""
    params = list(module.parameters())
    assert len(params) == len(views), (type(module).__name__, len(params), len(views))
    for p, view in zip(params, views):
        assert p.shape == view.shape, (type(module).__name__, p.shape, view.shape)
        p.data = view
    module.requires_grad_(False)


class StackedBase:
    """K delayed-SAC members in one learner; see the module docstring.

    Subclasses set ``SINGLE`` (the single learner class a member equals),
    allocate their stacked tensors in ``_allocate`` and implement
    ``_member_views``, ``update``, ``_optim_state`` and ``_load_optim_state``.
    """

    SINGLE: type[SACBase] = SACBase
    name = "delayed_sac"
    metric_names: tuple[str, ...] = METRIC_NAMES

    def __init__(self, layout: ObsLayout, net_cfg: NetworkConfig, sac_cfg: SACConfig, seeds: Sequence[int]) -> None:
        if len(seeds) == 0:
            raise ValueError("stacked learner: needs at least one seed")
        self.layout, self.net_cfg, self.cfg = layout, net_cfg, sac_cfg
        self.seeds = [int(s) for s in seeds]
        self.members = len(self.seeds)
        self.device = resolve_device(sac_cfg.device)
        self.obs_scale = torch.from_numpy(1.0 / layout.upper_limits()).to(torch.float32).to(self.device)
        self.log_alpha = torch.full((self.members,), math.log(sac_cfg.alpha), device=self.device)
        self.gens = [torch.Generator(self.device) for _ in self.seeds]
        self.act_gens = [torch.Generator(self.device) for _ in self.seeds]
        self._updates = np.zeros(self.members, dtype=np.int64)
        self._noise: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None
        """(dropout words, ζ, masks) buffers of the last batch size, reused by every update."""
        singles = [self.SINGLE(layout, net_cfg, sac_cfg, seed) for seed in self.seeds]
        self._allocate(singles[0])
        self._shells = [self._build_shells(k) for k in range(self.members)]
        for k, single in enumerate(singles):
            self._import(k, single)

    # --- what subclasses provide -------------------------------------------------

    def _allocate(self, single: SACBase) -> None:
        """Allocate the stacked parameters and the optimizer (``single`` shows its format)."""
        raise NotImplementedError

    def _member_views(self, k: int) -> dict[str, list[torch.Tensor]]:
        """Member k's parameters of each module in MODULES, as views in ``parameters()`` order."""
        raise NotImplementedError

    def update(self, batch: Batch, active: np.ndarray | None = None) -> list[dict[str, float] | None]:
        raise NotImplementedError

    def _optim_state(self, k: int) -> dict[str, Any]:
        raise NotImplementedError

    def _load_optim_state(self, k: int, state: dict[str, Any]) -> None:
        raise NotImplementedError

    # --- members --------------------------------------------------------------

    def _build_shells(self, k: int) -> dict[str, nn.Module]:
        """Member k's four modules, their parameters views of the stacked tensors."""
        with torch.random.fork_rng(devices=[]):  # their own init is overwritten: leave the global RNG alone
            shells: dict[str, nn.Module] = {
                "policy": Policy(self.layout, self.net_cfg).eval(),
                "q": TwinQ(self.layout, self.net_cfg),
                "v": ValueNet(self.layout, self.net_cfg),
                "v_targ": ValueNet(self.layout, self.net_cfg),
            }
        views = self._member_views(k)
        for name, module in shells.items():
            module.to(self.device)
            _bind(module, views[name])
        return shells

    def _import(self, k: int, single: SACBase) -> None:
        """Member k := ``single`` (networks, log α, optimizer, counter, generators);
        the optimizer first, as the one part that can still refuse (its hyper-parameters)."""
        self._load_optim_state(k, single._optim_state())
        with torch.no_grad():
            for name in MODULES:
                self._shells[k][name].load_state_dict(getattr(single, name).state_dict())
            self.log_alpha[k] = single.log_alpha.detach()
        self.gens[k].set_state(single.gen.get_state())
        self.act_gens[k].set_state(single.act_gen.get_state())
        self._updates[k] = single.updates

    def updates(self, k: int) -> int:
        """Member k's completed ``update`` calls (critic updates)."""
        return int(self._updates[k])

    def policy_version(self, k: int) -> int:
        """Member k's θ step count: the version of the weights it acts with."""
        return int(self._updates[k]) // self.cfg.policy_delay

    def alpha(self, k: int) -> float:
        return float(self.log_alpha[k].detach().exp()) if self.cfg.auto_alpha else self.cfg.alpha

    def member_policy(self, k: int) -> Policy:
        """Member k's policy in eval mode; its parameters are views of the stacked
        tensors, so it always holds the current weights (read it, never train it)."""
        policy = self._shells[k]["policy"]
        assert isinstance(policy, Policy)
        return policy

    def act(self, k: int, obs: npt.NDArray[np.floating], deterministic: bool = False) -> np.ndarray:
        """Member k acts like ``SACBase.act``, from its own acting generator."""
        return self.member_policy(k).act(obs, deterministic, self.act_gens[k])

    def policy_weights(self, k: int) -> dict[str, np.ndarray]:
        """Member k's policy as name → float32 array, for the wire."""
        return policy_weights(self.member_policy(k))

    def member_state_dict(self, k: int) -> dict[str, Any]:
        """Member k as ``SINGLE(...).state_dict()``: the single learner of seed
        ``seeds[k]`` loads it and goes on exactly as member k would."""
        nets = {
            name: {key: t.detach().clone(memory_format=torch.contiguous_format) for key, t in module.state_dict().items()}
            for name, module in self._shells[k].items()
        }
        return {
            **nets,
            "log_alpha": self.log_alpha[k].detach().clone(),
            "optim": self._optim_state(k),
            "updates": int(self._updates[k]),
            "gen": self.gens[k].get_state(),
            "act_gen": self.act_gens[k].get_state(),
            "auto_alpha": self.cfg.auto_alpha,
            "impl": self.SINGLE.IMPL,
            "algorithm": self.SINGLE.name,
        }

    def load_member_state_dict(self, k: int, state: dict[str, Any]) -> None:
        """Member k := a single learner's ``state_dict()``. It is loaded into a
        fresh single learner first, so that a mismatch raises that learner's
        one-line CheckpointError and leaves member k untouched."""
        if not 0 <= k < self.members:
            raise IndexError(f"stacked learner: member {k} out of range 0..{self.members - 1}")
        single = self.SINGLE(self.layout, self.net_cfg, self.cfg, seed=0)
        single.load_state_dict(state)
        self._import(k, single)

    # --- one update --------------------------------------------------------------

    def _plan(self, batch: Batch, active: np.ndarray | None) -> tuple[Batch, Plan]:
        """Check the batch, count the call for the active members; (batch on this device, plan)."""
        k, dim = self.members, self.layout.dim
        obs = batch.obs
        if obs.dim() != 3 or obs.shape[0] != k or obs.shape[2] != dim:
            raise ValueError(f"stacked batch: obs must be ({k}, B, {dim}), got {tuple(obs.shape)}")
        if batch.act.shape != (k, obs.shape[1], ACTION_DIM) or batch.rew.shape != obs.shape[:2]:
            raise ValueError(f"stacked batch: act/rew must be ({k}, B, {ACTION_DIM})/({k}, B)")
        if active is None:
            mask = np.ones(k, dtype=bool)
        else:
            mask = np.asarray(active)
            if mask.dtype != np.bool_ or mask.shape != (k,):
                raise ValueError(f"stacked update: active must be a bool array of shape ({k},), got {mask.dtype} {mask.shape}")
        if obs.device != self.device:
            batch = batch.to(self.device)
        self._updates += mask
        policy = mask & (self._updates % self.cfg.policy_delay == 0)
        target = mask & (self._updates % self.cfg.target_update_every == 0)
        return batch, Plan(mask.copy(), policy, target)

    def _draw_noise(self, active: np.ndarray, batch_size: int) -> tuple[torch.Tensor | None, torch.Tensor]:
        """(masks (K, L, B, H) or None, ζ (K, B, A)): each active member's draws from
        its own generator, in ``SACBase.draw_noise``'s order (masks, then ζ); an
        inactive member's generator is not touched (its rows are stale)."""
        k, cfg = self.members, self.net_cfg
        n_words = cfg.hidden_layers * batch_size * cfg.hidden_units
        if self._noise is None or self._noise[1].shape[1] != batch_size:
            words = torch.zeros((k, -(-n_words // 4)), dtype=torch.int64, device=self.device)
            zeta = torch.zeros((k, batch_size, ACTION_DIM), device=self.device)
            self._noise = words, zeta, torch.empty((k, n_words), device=self.device)
        words, zeta, masks = self._noise
        dropout = cfg.policy_dropout > 0.0
        for m in np.flatnonzero(active).tolist():
            if dropout:
                draw_dropout_words(n_words, self.gens[m], self.device, out=words[m])
            torch.randn((batch_size, ACTION_DIM), generator=self.gens[m], device=self.device, out=zeta[m])
        if not dropout:
            return None, zeta
        dropout_masks_from_words(words, n_words, cfg.policy_dropout, out=masks)
        return masks.view(k, cfg.hidden_layers, batch_size, cfg.hidden_units), zeta

    def _alpha_now(self) -> float | torch.Tensor:
        """α per member for this update's losses: (K, 1) under auto_alpha (no sync), else the constant."""
        return self.log_alpha.detach().exp().unsqueeze(1) if self.cfg.auto_alpha else self.cfg.alpha

    @torch.no_grad()
    def _step_target(self, targets: list[torch.Tensor], sources: list[torch.Tensor], members: np.ndarray) -> None:
        """ψ̄_k ← ψ̄_k + τ (ψ_k - ψ̄_k) for the given members, one multi-tensor lerp."""
        if members.all():
            torch._foreach_lerp_(targets, sources, self.cfg.tau)
        elif members.any():
            idx = np.flatnonzero(members).tolist()
            torch._foreach_lerp_([t[m] for m in idx for t in targets], [s[m] for m in idx for s in sources], self.cfg.tau)

    @torch.no_grad()
    def _metrics(self, columns: list[torch.Tensor], plan: Plan) -> list[dict[str, float] | None]:
        """Per-member metrics from (K,) columns in METRIC_NAMES order but α, with one device sync."""
        rows = torch.stack([*columns, self.log_alpha.exp()], 1).tolist()
        out: list[dict[str, float] | None] = []
        for k, row in enumerate(rows):
            if not plan.active[k]:
                out.append(None)
                continue
            metrics = dict(zip(METRIC_NAMES, row))
            if not self.cfg.auto_alpha:
                metrics["learner/alpha"] = self.cfg.alpha
            metrics["learner/policy/updated"] = 1.0 if plan.policy[k] else 0.0
            out.append(metrics)
        return out
