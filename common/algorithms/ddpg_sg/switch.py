"""DDPG_SG's switch learning: REINFORCE with Xie's two baselines, on episodes rebuilt from the stream.

For one finished episode with rewards r_0 … r_{T-1}, decision steps
D = {t : t % hold == 0}, their states s_t and executed controllers c_t:

    R       = Σ_{t<T} γ^{T-1-t} r_t      (Xie's ``ep_reward = ep_reward * GAMMA + r``)
    A_t     = R - b_c - b_x(s_t)                      t ∈ D   (``control_variance``)
    J_π(ω)  = Σ_{t∈D} -log π_ω(c_t | s_t) · stop_grad(A_t)
    J_b     = Σ_{t∈D} A_t²                             (trains b_c and b_x only)
    J       = J_π + baseline_rate · J_b                (one Adam step per episode)

b_c is a learned scalar (the central baseline, initialised at 0) and b_x a
data-dependent baseline: two sigmoid layers of ``baseline_hidden`` units and a
linear output, on the normalised state with no gradient into it (Xie's
``critic.reinforce``). Without control variance, A_t = R.

R is the discounted sum *seen from the episode's end*: the last reward counts
fully, the first one γ^{T-1}. We keep it (not G_0 = Σ γ^t r_t): with this
project's sparse reward, R is exactly the terminal reward (+10 reached,
-10 crashed, 0 timed out) whatever the episode's length, a clean credit signal
for a choice that held over the whole episode; G_0 would shrink a 200-step
success to 0.13 of a 1-step one.

Episodes are rebuilt per (source, episode_id) from the transitions as they are
stored. An episode first seen after step 0 (a learner resumed mid-episode), one
with a gap, or one longer than ``max_episode_steps`` is dropped; a source that
sent nothing for ``idle_source_steps`` observed transitions loses its open
episodes, so memory stays bounded by (open episodes × max length).

    tracker = EpisodeTracker(cfg, obs_dim)
    for ep in tracker.feed(columns, source): trainer.update(ep)   # FinishedEpisode
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import DDPGConfig
from scenaug.common.algorithms.ddpg_sg.networks import SwitchNet
from scenaug.common.networks import _obs_scale
from scenaug.common.wire.columns import TransitionColumns


class FinishedEpisode(NamedTuple):
    """What one switch update needs of an episode."""

    obs: np.ndarray
    """(n, dim) states at the decision steps."""
    controller: np.ndarray
    """(n,) executed controllers there."""
    episode_return: float
    """R of the module docstring."""


@dataclass
class _Open:
    next_step: int = 0
    ret: float = 0.0
    obs: list[np.ndarray] = field(default_factory=list)
    controller: list[int] = field(default_factory=list)
    broken: bool = False


class EpisodeTracker:
    """Rebuilds episodes per (source, episode_id); ``feed`` returns those that ended."""

    def __init__(self, cfg: DDPGConfig) -> None:
        self.cfg = cfg
        self.open: dict[str, dict[int, _Open]] = {}
        self.last_seen: dict[str, int] = {}
        self.clock = 0
        """Transitions observed so far (the idle timer's clock)."""
        self.dropped = 0
        """Episodes dropped (incomplete, gapped or too long)."""

    def feed(self, cols: TransitionColumns, source: str) -> list[FinishedEpisode]:
        self.clock += cols.count
        self.last_seen[source] = self.clock
        episodes = self.open.setdefault(source, {})
        done = cols.terminal | cols.truncated
        finished = []
        for i in range(cols.count):
            eid, step = int(cols.episode_id[i]), int(cols.step[i])
            ep = episodes.get(eid)
            if ep is None:
                ep = episodes[eid] = _Open(broken=step != 0)
            self._extend(ep, cols, i, step)
            if done[i]:
                del episodes[eid]
                if ep.broken:
                    self.dropped += 1
                elif ep.obs:
                    finished.append(FinishedEpisode(np.stack(ep.obs), np.asarray(ep.controller), ep.ret))
        self._evict_idle()
        return finished

    def _extend(self, ep: _Open, cols: TransitionColumns, i: int, step: int) -> None:
        if step != ep.next_step or step >= self.cfg.max_episode_steps:
            ep.broken = True
        ep.next_step = step + 1
        if ep.broken:
            ep.obs.clear()
            ep.controller.clear()
            return
        ep.ret = ep.ret * self.cfg.gamma + float(cols.reward[i])
        if step % self.cfg.switch_hold_steps == 0:
            ep.obs.append(cols.observation[i].copy())
            ep.controller.append(int(cols.controller[i]))

    def _evict_idle(self) -> None:
        limit = self.clock - self.cfg.idle_source_steps
        for source in [s for s, t in self.last_seen.items() if t < limit]:
            self.dropped += len(self.open.pop(source, {}))
            del self.last_seen[source]


class Baseline(nn.Module):
    """b_c + b_x(s): a learned scalar plus sigmoid(sigmoid(s W1) W2) W3 (Xie's control variates)."""

    def __init__(self, layout: ObsLayout, hidden: int) -> None:
        super().__init__()
        self.obs_scale: torch.Tensor
        self.register_buffer("obs_scale", _obs_scale(layout))
        self.central = nn.Parameter(torch.zeros(()))
        self.l1, self.l2, self.l3 = nn.Linear(layout.dim, hidden), nn.Linear(hidden, hidden), nn.Linear(hidden, 1)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        h = torch.sigmoid(self.l2(torch.sigmoid(self.l1(obs * self.obs_scale))))
        return self.central + self.l3(h).squeeze(-1)


class SwitchLosses(NamedTuple):
    total: torch.Tensor
    switch: torch.Tensor
    baseline: torch.Tensor


def switch_losses(
    switch: SwitchNet, baseline: Baseline, ep: FinishedEpisode, cfg: DDPGConfig
) -> SwitchLosses:
    """J, J_π and J_b of the module docstring for one episode."""
    obs = torch.from_numpy(np.asarray(ep.obs, dtype=np.float32))
    chosen = torch.from_numpy(np.asarray(ep.controller, dtype=np.int64))
    log_p = switch(obs).gather(-1, chosen[:, None]).squeeze(-1)
    ret = torch.tensor(ep.episode_return, dtype=torch.float32)
    if not cfg.control_variance:
        loss = -(log_p * ret).sum()
        return SwitchLosses(loss, loss, torch.zeros(()))
    adv = ret - baseline(obs)
    loss_switch = -(log_p * adv.detach()).sum()
    loss_baseline = adv.square().sum()
    return SwitchLosses(loss_switch + cfg.baseline_rate * loss_baseline, loss_switch, loss_baseline)


class ControllerShares:
    """Exponentially weighted counts of executed controllers (horizon ``window`` transitions)."""

    def __init__(self, n: int, window: int = 1_000) -> None:
        self.counts = np.zeros(n)
        self.keep = 1.0 - 1.0 / window

    def add(self, controller: np.ndarray) -> None:
        fresh = np.bincount(np.asarray(controller, dtype=np.int64), minlength=self.counts.size)[: self.counts.size]
        self.counts = self.counts * self.keep ** len(controller) + fresh

    def fractions(self) -> np.ndarray:
        total = self.counts.sum()
        return self.counts / total if total > 0 else self.counts.copy()


def switch_entropy(switch: SwitchNet, obs: np.ndarray) -> float:
    """Mean entropy of π_ω(· | s) over ``obs`` (how decided the switch is)."""
    with torch.no_grad():
        log_p = switch(torch.from_numpy(np.asarray(obs, dtype=np.float32)))
        return float(-(log_p.exp() * log_p).sum(-1).mean())

