"""DDPG with stochastic guidance, acting side (Xie et al. 2020): the agent and its two guides.

Per world k and env step t (t counts steps within the episode, T the run's
env steps as the learner last published them, ``schedule/env_steps``):

    c_k      ~ π_ω(· | s_t)                    drawn when t % hold == 0, held otherwise
    forced_t = T < start  or  u_t > (T - start) / (end - start),   u_t ~ U[0, 1)
    e_k      = c_k if forced_t else POLICY        (the executed controller: the ``controller`` column)
    a_t      = μ_θ(s_t) | PID(s_t) | OA(s_t)      by e_k
    a_t     += OU noise (in (v, ω) units)          while T < noise_end_steps

so before ``switch_decay_start_steps`` the switch's choice always runs, between
start and end it runs with probability 1 - (T - start)/(end - start), and
after the end only the policy acts, as in Xie's ``DDPG_stochastic.py``.

The obstacle-avoidance guide, from the imagined observation like the PID (so
under augmentation it acts in the imagined world): over the frontal half of
the pooled sectors (the middle half of the scan), with m the minimum range
and j its sector,

    ω = -sign(angle_j) · clip(ω_max (θ_oa - m / θ_oa), 0, ω_max)   if m < θ_oa,  else 0
    v = the current linear velocity (the observation's v)

i.e. Xie's rate law (θ_oa = ``ddpg.oa_threshold_m``), turning away from the
side of the nearest obstacle and keeping the last speed. The lower clip at 0
only matters for thresholds under 1 m, where Xie's law would turn towards it.

OU noise per world, reset when its episode starts (Xie's ``noise.py``)::

    x ← x + θ (0 - x) dt + σ √dt ζ,   ζ ~ N(0, I)

Acting with ``deterministic=True`` is μ_θ alone (evaluation). ``warmup`` is
ignored: DDPG_SG has no PID warm-up phase (its preset sets
``warmup.pid_episodes = 0``); before the first weights arrive the freshly
initialised switch (near uniform) already mixes in both guides.

    agent = make_ddpg_sg_agent(cfg, layout, seed)
    agent.load_weights(algorithm.policy_weights())   # networks and T
    decision = agent.decide(obs, warmup=False)
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np
import numpy.typing as npt
import torch

from scenaug.common.algorithms.pid import pid_action
from scenaug.common.algorithms.interface import Decision
from scenaug.common.augment import ObsLayout, velocity_to_action
from scenaug.common.config.sections import Config, DDPGConfig, WarmupConfig
from scenaug.common.algorithms.ddpg_sg.networks import N_CONTROLLERS, DDPGActor, SwitchNet, load_ddpg_weights
from scenaug.common.seeding import derive_rng, derive_seed
from scenaug.common.wire.columns import ACTION_DIM
from scenaug.common.wire.vocabulary import Controller


def front_sectors(layout: ObsLayout) -> slice:
    """The pooled sectors of the frontal half of the scan (the middle half of the sectors)."""
    n = layout.pooled_beams
    return slice(n // 4, n - n // 4)


def oa_action(obs: npt.NDArray[np.floating], layout: ObsLayout, threshold_m: float) -> np.ndarray:
    """The obstacle-avoidance guide's normalised action(s) for obs (dim,) or (N, dim) (module docstring)."""
    arr = np.asarray(obs, dtype=np.float64)
    v = arr[..., layout.v]
    sl = front_sectors(layout)
    front = arr[..., sl]
    if front.shape[-1] == 0:  # a layout without LiDAR sectors sees no obstacle
        return velocity_to_action(v, np.zeros_like(v), layout.v_max, layout.w_max)
    m = front.min(-1)
    j = front.argmin(-1) + sl.start
    # Sector j's centre angle is -fov/2 + (j + 1/2) fov/N: positive (left) for j >= N/2.
    away = np.where(j + 0.5 > layout.pooled_beams / 2, -1.0, 1.0)
    rate = np.clip(layout.w_max * (threshold_m - m / threshold_m), 0.0, layout.w_max)
    w = np.where(m < threshold_m, away * rate, 0.0)
    return velocity_to_action(v, w, layout.v_max, layout.w_max)


class OUNoise:
    """K independent 2-D Ornstein-Uhlenbeck processes in (v, ω) units, seeded."""

    def __init__(self, cfg: DDPGConfig, rng: np.random.Generator) -> None:
        self.theta, self.sigma, self.dt, self.rng = cfg.ou_theta, cfg.ou_sigma, cfg.ou_dt, rng
        self.level = np.zeros((0, ACTION_DIM))

    def resize(self, k: int) -> None:
        if self.level.shape[0] < k:
            self.level = np.concatenate([self.level, np.zeros((k - self.level.shape[0], ACTION_DIM))])

    def reset(self, worlds: npt.NDArray[np.intp]) -> None:
        self.level[worlds] = 0.0

    def sample(self, k: int) -> np.ndarray:
        """The next level of the first k processes, (k, 2)."""
        zeta = self.rng.standard_normal((k, 2))
        x = self.level[:k]
        self.level[:k] = x - self.theta * x * self.dt + self.sigma * np.sqrt(self.dt) * zeta
        return self.level[:k].copy()


def forced_probability(env_steps: int, cfg: DDPGConfig) -> float:
    """P(the switch's choice is executed) at run step T: 1, then linear to 0, then 0."""
    start, end = cfg.switch_decay_start_steps, cfg.switch_decay_end_steps
    return float(np.clip(1.0 - (env_steps - start) / (end - start), 0.0, 1.0))


class DDPGSGAgent:
    """The guided DDPG agent of the module docstring (the :class:`~scenaug.common.algorithms.interface.Agent` interface)."""

    def __init__(
        self, actor: DDPGActor, switch: SwitchNet, layout: ObsLayout, cfg: DDPGConfig, warmup: WarmupConfig,
        rng: np.random.Generator,
    ) -> None:
        self.actor, self.switch, self.layout, self.cfg, self.warmup_cfg = actor, switch, layout, cfg, warmup
        self.rng = rng
        self.noise = OUNoise(cfg, rng)
        self.env_steps = 0
        """T as last published by the learner (its ``schedule/env_steps``)."""
        self.choice = np.zeros(0, dtype=np.int32)
        """Each world's held switch choice c_k."""
        self.step = np.zeros(0, dtype=np.int64)
        """Each world's step index in its episode (decisions fall on step % hold == 0)."""

    def load_weights(self, weights: Mapping[str, np.ndarray]) -> None:
        self.env_steps = load_ddpg_weights(self.actor, self.switch, dict(weights))

    def act(self, obs: npt.NDArray[np.floating], deterministic: bool) -> np.ndarray:
        """μ_θ(s); with ``deterministic=False`` plus one OU step of world 0's noise."""
        action = self.actor.act(obs)
        if deterministic:
            return action
        batch = action.reshape(-1, 2)
        self._resize(batch.shape[0])
        return self._add_noise(np.asarray(obs, dtype=np.float32).reshape(batch.shape[0], -1), batch).reshape(
            action.shape
        )

    def _resize(self, k: int) -> None:
        if self.choice.shape[0] < k:
            grow = k - self.choice.shape[0]
            self.choice = np.concatenate([self.choice, np.zeros(grow, dtype=np.int32)])
            self.step = np.concatenate([self.step, np.zeros(grow, dtype=np.int64)])
            self.noise.resize(k)

    def episodes_started(self, worlds: npt.NDArray[np.intp]) -> None:
        """New episodes decide afresh on their first step and start their noise at 0."""
        worlds = np.asarray(worlds, dtype=np.intp)
        if worlds.size:
            self._resize(int(worlds.max()) + 1)
            self.step[worlds] = 0
            self.noise.reset(worlds)

    def decide(self, obs: npt.NDArray[np.floating], warmup: bool) -> Decision:
        """Actions of K worlds by the switch's (possibly overridden) choice, plus noise."""
        x = np.asarray(obs, dtype=np.float32)
        k = x.shape[0]
        self._resize(k)
        p_forced = forced_probability(self.env_steps, self.cfg)
        due = self.step[:k] % self.cfg.switch_hold_steps == 0
        if due.any() and p_forced > 0.0:  # past the decay's end the switch's choice never runs
            self.choice[:k][due] = self._sample_switch(x[due])
        forced = self.rng.random(k) < p_forced
        executed = np.where(forced, self.choice[:k], int(Controller.POLICY)).astype(np.int32)
        action = self.actor.act(x)
        guides = ((Controller.PID, lambda o: pid_action(o, self.layout, self.warmup_cfg)),
                  (Controller.OBSTACLE_AVOIDANCE, lambda o: oa_action(o, self.layout, self.cfg.oa_threshold_m)))
        for who, guide in guides:
            rows = executed == int(who)
            if rows.any():
                action[rows] = guide(x[rows])
        self.step[:k] += 1
        return Decision(self._add_noise(x, action), executed)

    def _sample_switch(self, obs: np.ndarray) -> np.ndarray:
        """One controller per row from π_ω(· | s) by inverse CDF on the agent's own stream."""
        cdf = np.cumsum(self.switch.probabilities(obs), axis=-1)
        u = self.rng.random((obs.shape[0], 1))
        return np.minimum((u > cdf).sum(-1), N_CONTROLLERS - 1).astype(np.int32)

    def _add_noise(self, obs: np.ndarray, action: np.ndarray) -> np.ndarray:
        """a + OU in (v, ω) units (as Xie adds it to the velocities), clipped back to [-1, 1]²."""
        if self.env_steps >= self.cfg.noise_end_steps:
            return action.astype(np.float32)
        lay = self.layout
        n = self.noise.sample(action.shape[0])
        v = (action[:, 0] + 1.0) * 0.5 * lay.v_max + n[:, 0]
        w = action[:, 1] * lay.w_max + n[:, 1]
        return velocity_to_action(v, w, lay.v_max, lay.w_max)


def make_ddpg_sg_agent(cfg: Config, layout: ObsLayout, seed: int) -> DDPGSGAgent:
    """A DDPG_SG agent with freshly initialised networks; every draw (switch, coin, noise) from ``seed``."""
    with torch.random.fork_rng(devices=[]):  # seeded init without touching the global RNG
        torch.manual_seed(derive_seed(seed, "init"))
        actor, switch = DDPGActor(layout, cfg.network).eval(), SwitchNet(layout, cfg.network).eval()
    return DDPGSGAgent(actor, switch, layout, cfg.ddpg, cfg.warmup, derive_rng(seed, "ddpg_sg"))
