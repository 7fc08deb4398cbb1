"""DDPG with stochastic guidance, learning side (Xie et al. 2020; Lillicrap et al. 2016 for DDPG).

Networks: actor μ_θ, critic Q_φ, their targets μ_θ̄, Q_φ̄, the switch π_ω and
its baselines b_c, b_x (:mod:`.switch`). For a prioritized
batch {(s_j, a_j, r_j, s'_j, d_j, w_j)}_{j=1..B} (w_j the IS weights):

    y_j    = r_j + γ (1 - d_j) Q_φ̄(s'_j, μ_θ̄(s'_j))               (TD target, constant)
    δ_j    = y_j - Q_φ(s_j, a_j)
    J_Q(φ) = 1/B Σ_j w_j δ_j²
    J_μ(θ) = -1/B Σ_j Q_φ(s_j, μ_θ(s_j))       (so ∇_θ J_μ = -1/B Σ_j ∇_a Q · ∇_θ μ, after φ's step)
    θ̄ ← τ θ + (1 - τ) θ̄,   φ̄ ← τ φ + (1 - τ) φ̄                 (every update)

and the new priorities of the batch's rows are |δ_j| (``priorities()``).
d_j = 1 only for reach and crash, so a timeout bootstraps. Every update steps
the actor: ``policy_version`` = ``updates``.

The switch learns in ``observe``, from the episodes the stored transitions
finish (REINFORCE, one step per episode, see :mod:`.switch`),
until the run's env-step count T reaches ``switch_decay_end_steps`` (from
there the switch never acts). T is the number of transitions observed, and
``policy_weights`` publishes it as ``schedule/env_steps`` with the networks,
so that the agents' noise and forced-switching schedules follow the learner's
clock (actors see it as often as weights are published).

    algo = DDPGSG(layout, cfg, seed)
    metrics = algo.update(replay.sample(32)); replay.update_priorities(batch.rows, algo.priorities())
    metrics |= algo.observe(columns, source)
    weights = algo.policy_weights()
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from scenaug.common.algorithms.ddpg_sg.networks import OUT_INIT, DDPGActor, SwitchNet, ddpg_weights
from scenaug.common.algorithms.interface import Batch
from scenaug.common.algorithms.sac.learning import make_adam, unfit
from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import Config, NetworkConfig
from scenaug.common.errors import CheckpointError
from scenaug.common.networks import _obs_scale
from scenaug.common.seeding import derive_seed
from scenaug.common.wire.columns import TransitionColumns
from scenaug.common.wire.vocabulary import Controller
from scenaug.common.algorithms.ddpg_sg.switch import (
    Baseline,
    ControllerShares,
    EpisodeTracker,
    FinishedEpisode,
    switch_entropy,
    switch_losses,
)
from scenaug.common.wire.columns import ACTION_DIM

METRIC_NAMES = ("learner/loss/critic", "learner/loss/actor", "learner/q/mean", "learner/td/abs_mean")
"""The metrics of one ``update``, named once."""
SWITCH_SHARE_NAMES = tuple(f"learner/switch/{c.label}" for c in Controller)
"""Share of recent stored transitions by executed controller (every ``observe``)."""
SWITCH_UPDATE_NAMES = (
    "learner/loss/switch", "learner/loss/baseline", "learner/switch/return", "learner/switch/entropy",
    "learner/switch/updates",
)  # fmt: skip
"""The metrics of an ``observe`` call that trained the switch."""


class Critic(nn.Module):
    """Q_φ(s, a): [normalised s, a] → ``hidden_layers`` × (dense, leaky ReLU) → scalar (small-init output)."""

    def __init__(self, layout: ObsLayout, cfg: NetworkConfig) -> None:
        super().__init__()
        self.slope = cfg.leaky_relu_slope
        self.obs_scale: torch.Tensor
        self.register_buffer("obs_scale", _obs_scale(layout))
        sizes = [layout.dim + ACTION_DIM] + [cfg.hidden_units] * cfg.hidden_layers
        self.hidden = nn.ModuleList(nn.Linear(i, o) for i, o in zip(sizes[:-1], sizes[1:]))
        self.out = nn.Linear(cfg.hidden_units, 1)
        nn.init.uniform_(self.out.weight, -OUT_INIT, OUT_INIT)
        nn.init.uniform_(self.out.bias, -OUT_INIT, OUT_INIT)

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """Q(s, a), shape (B,)."""
        h = torch.cat([obs * self.obs_scale, act], -1)
        for layer in self.hidden:
            h = F.leaky_relu(layer(h), self.slope)
        return self.out(h).squeeze(-1)


class DDPGSG:
    """The learner of the module docstring (the :class:`~scenaug.common.algorithms.interface.Algorithm` interface)."""

    name = "ddpg_sg"
    metric_names: tuple[str, ...] = METRIC_NAMES

    def __init__(self, layout: ObsLayout, cfg: Config, seed: int) -> None:
        self.layout, self.cfg = layout, cfg.ddpg
        with torch.random.fork_rng(devices=[]):  # seeded init without touching the global RNG
            torch.manual_seed(derive_seed(seed, "init"))
            self.actor = DDPGActor(layout, cfg.network)
            self.critic = Critic(layout, cfg.network)
            self.switch = SwitchNet(layout, cfg.network)
            self.baseline = Baseline(layout, self.cfg.baseline_hidden)
        self.actor_targ = copy.deepcopy(self.actor).requires_grad_(False)
        self.critic_targ = copy.deepcopy(self.critic).requires_grad_(False)
        self.opt_actor = make_adam(list(self.actor.parameters()), self.cfg.actor_lr)
        self.opt_critic = make_adam(list(self.critic.parameters()), self.cfg.critic_lr)
        self.opt_switch = make_adam([*self.switch.parameters(), *self.baseline.parameters()], self.cfg.switch_lr)
        self.tracker = EpisodeTracker(self.cfg)
        self.shares = ControllerShares(len(Controller))
        self._updates = 0
        self._switch_updates = 0
        self._env_steps = 0
        self._priorities: np.ndarray | None = None

    # ---- the Algorithm interface -------------------------------------
    @property
    def updates(self) -> int:
        return self._updates

    @property
    def policy_version(self) -> int:
        """Every update steps μ_θ."""
        return self._updates

    @property
    def env_steps(self) -> int:
        """T: transitions observed (the schedules' clock)."""
        return self._env_steps

    def update(self, batch: Batch) -> dict[str, float]:
        """One critic step, one actor step and both target moves (module docstring)."""
        s, a, r, s2, d = batch.transitions
        w = torch.ones_like(r) if batch.weight is None else batch.weight.reshape(r.shape)
        with torch.no_grad():
            y = r + self.cfg.gamma * (1.0 - d) * self.critic_targ(s2, self.actor_targ(s2))
        q = self.critic(s, a)
        td = y - q
        loss_critic = (w * td.square()).mean()
        self.opt_critic.zero_grad(set_to_none=True)
        loss_critic.backward()
        self.opt_critic.step()
        self.critic.requires_grad_(False)  # ∇_a Q flows into θ only
        loss_actor = -self.critic(s, self.actor(s)).mean()
        self.opt_actor.zero_grad(set_to_none=True)
        loss_actor.backward()
        self.critic.requires_grad_(True)
        self.opt_actor.step()
        self._soft_update()
        self._updates += 1
        abs_td = td.detach().abs()
        self._priorities = abs_td.numpy().astype(np.float64)
        values = torch.stack([loss_critic.detach(), loss_actor.detach(), q.detach().mean(), abs_td.mean()])
        return dict(zip(METRIC_NAMES, values.tolist()))

    @torch.no_grad()
    def _soft_update(self) -> None:
        tau = self.cfg.tau
        for net, targ in ((self.actor, self.actor_targ), (self.critic, self.critic_targ)):
            torch._foreach_lerp_(list(targ.parameters()), list(net.parameters()), tau)

    def priorities(self) -> np.ndarray | None:
        """|δ_j| of the last batch (the prioritized replay turns them into priorities)."""
        return self._priorities

    def observe(self, columns: TransitionColumns, source: str) -> dict[str, float]:
        """Count T, track controller shares, and train the switch on every episode this finishes."""
        self._env_steps += columns.count
        self.shares.add(columns.controller)
        metrics = dict(zip(SWITCH_SHARE_NAMES, self.shares.fractions().tolist()))
        finished = self.tracker.feed(columns, source)
        if finished and self._env_steps < self.cfg.switch_decay_end_steps:
            metrics.update(self._train_switch(finished))
        return metrics

    def _train_switch(self, episodes: list[FinishedEpisode]) -> dict[str, float]:
        sums = np.zeros(3)
        for ep in episodes:
            out = switch_losses(self.switch, self.baseline, ep, self.cfg)
            self.opt_switch.zero_grad(set_to_none=True)
            out.total.backward()
            self.opt_switch.step()
            self._switch_updates += 1
            sums += [float(out.switch.detach()), float(out.baseline.detach()), ep.episode_return]
        n = len(episodes)
        entropy = switch_entropy(self.switch, np.concatenate([ep.obs for ep in episodes]))
        return dict(zip(SWITCH_UPDATE_NAMES, [*(sums / n).tolist(), entropy, float(self._switch_updates)]))

    def policy_weights(self) -> dict[str, np.ndarray]:
        """μ_θ, π_ω and T (the wire format of :mod:`.networks`)."""
        return ddpg_weights(self.actor, self.switch, self._env_steps)

    # ---- checkpoints -------------------------------------------------
    _MODULES = ("actor", "critic", "actor_targ", "critic_targ", "switch", "baseline")  # vocabulary: the actor network, not the role
    _OPTIMS = ("opt_actor", "opt_critic", "opt_switch")

    def state_dict(self) -> dict[str, Any]:
        """Every network, optimiser and counter, and the controller shares (plain tensors and scalars).
        Open episodes are not saved: after a resume the switch trains on episodes that start afresh."""
        state: dict[str, Any] = {k: getattr(self, k).state_dict() for k in (*self._MODULES, *self._OPTIMS)}
        state.update(
            algorithm=self.name, updates=self._updates, switch_updates=self._switch_updates,
            env_steps=self._env_steps, shares=torch.from_numpy(self.shares.counts.copy()),
        )  # fmt: skip
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore ``state_dict()`` output; CheckpointError (one line) when it does not fit."""
        if state.get("algorithm") != self.name:
            raise CheckpointError(f"ddpg_sg: checkpoint is of algorithm {state.get('algorithm')!r}")
        try:
            for key in (*self._MODULES, *self._OPTIMS):
                getattr(self, key).load_state_dict(state[key])
            counts = np.asarray(state["shares"], dtype=np.float64)
            if counts.shape != self.shares.counts.shape:
                raise CheckpointError(f"ddpg_sg: controller shares have shape {counts.shape}")
            self.shares.counts = counts.copy()
            self._updates, self._switch_updates = int(state["updates"]), int(state["switch_updates"])
            self._env_steps = int(state["env_steps"])
        except CheckpointError:
            raise
        except (KeyError, RuntimeError, ValueError) as exc:
            raise unfit(self.name, exc) from exc
        self.tracker = EpisodeTracker(self.cfg)
        self._priorities = None


def make_learner(cfg: Config, layout: ObsLayout, seed: int) -> DDPGSG:
    """The registry's factory (``ddpg_sg``'s learning half)."""
    return DDPGSG(layout, cfg, seed)
