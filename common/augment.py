"""Scenario augmentation (Wang, Tan et al., Eq. 10-12) as pure array functions.

The simulated robot MR_s lives in the real map; the policy believes it is a
full-size robot MR_i in a copy of the map scaled by rho. Per step t:

    s_i[t]  = [min(rho * r_s[t], r_max), min(rho * d_s[t], d_max), phi_s[t],
               min(rho * v_s[t], v_max), w_s[t]]                          (Eq. 10)
    a_i[t]  = pi(s_i[t]) = (v_i, w_i)
    a_s[t]  = (v_i / rho, w_i)                                           (Eq. 11)
    radius_s = radius / rho

Reward and terminal flag are computed from imagined quantities (rho * d_s),
so with rho = 1 every function here is the identity of the plain env.

Observation layout (length ``pooled_beams + 4``, 34 by default)::

    [r_0 … r_{N-1}, d_goal, phi_goal, v, w]

The goal-distance cap (``env.goal_distance_cap_m`` = c > 0, an ablation) clips the
observed goal distance once more, after the rho scaling: d_goal = min(rho d_s, d_max, c).
It lives in :meth:`ObsLayout.observed_upper`, the one bound that both the env's
Eq. 10 (:func:`imagined_observation`) and the robot's clip (:func:`clip_observation`,
what ``scenaug drive`` feeds the ONNX policy) read, so they cannot diverge.

A mixed fleet (``augment.pinned_fraction``) pins some worlds or actors at rho = 1:
:func:`pinned_count` says how many, :func:`pinned_worlds` which worlds of one run.

No pymunk and no torch here: actors, learner and evaluation all agree on this.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import numpy.typing as npt

from scenaug.common.config.sections import AugmentConfig, EnvConfig
from scenaug.common.wire.vocabulary import Outcome

FloatArray = npt.NDArray[np.floating]


@dataclass(frozen=True)
class ObsLayout:
    """Index map and per-entry upper limits of the observation vector."""

    pooled_beams: int
    range_max: float
    goal_dist_max: float
    v_max: float
    w_max: float
    goal_dist_cap: float = 0.0
    """``env.goal_distance_cap_m``: 0 = off. Bounds what the policy sees, not the normalisation."""

    def __post_init__(self) -> None:
        if not (self.goal_dist_cap >= 0.0 and math.isfinite(self.goal_dist_cap)):
            raise ValueError(f"goal_dist_cap must be a finite number >= 0, got {self.goal_dist_cap!r}")

    @classmethod
    def from_env(cls, env: EnvConfig) -> ObsLayout:
        return cls(
            env.pooled_beams, env.lidar_range_m, env.goal_dist_max_m, env.v_max, env.w_max, env.goal_distance_cap_m
        )

    @property
    def dim(self) -> int:
        return self.pooled_beams + 4

    @property
    def goal_dist(self) -> int:
        return self.pooled_beams

    @property
    def goal_angle(self) -> int:
        return self.pooled_beams + 1

    @property
    def v(self) -> int:
        return self.pooled_beams + 2

    @property
    def w(self) -> int:
        return self.pooled_beams + 3

    def upper_limits(self) -> np.ndarray:
        """Magnitude limit of each entry, the networks' input normalisation (1 / limit);
        without a goal-distance cap also the clip (see :meth:`observed_upper`)."""
        return self._upper.copy()

    def observed_upper(self) -> np.ndarray:
        """The largest value of each entry the policy sees: :meth:`upper_limits` with the
        goal distance at min(d_max, goal_dist_cap) when the cap is on."""
        return self._observed_upper.copy()

    def distance_mask(self) -> np.ndarray:
        """True for the distance-dependent entries s^dd that Eq. 10 scales."""
        return self._mask.copy()

    @cached_property
    def _upper(self) -> np.ndarray:
        lim = np.full(self.dim, self.range_max, dtype=np.float32)
        lim[self.goal_dist] = self.goal_dist_max
        lim[self.goal_angle] = math.pi
        lim[self.v] = self.v_max
        lim[self.w] = self.w_max
        return lim

    @cached_property
    def _observed_upper(self) -> np.ndarray:
        lim = self._upper.copy()
        if self.goal_dist_cap > 0.0:
            lim[self.goal_dist] = min(self.goal_dist_max, self.goal_dist_cap)
        return lim

    @cached_property
    def _mask(self) -> np.ndarray:
        mask = np.zeros(self.dim, dtype=bool)
        mask[: self.pooled_beams] = True
        mask[self.goal_dist] = True
        mask[self.v] = True
        return mask

    @cached_property
    def _clip_limits(self) -> np.ndarray:
        return self._observed_upper[self._mask]

    def lower_limits(self) -> np.ndarray:
        lim = -self.upper_limits()
        lim[: self.pooled_beams] = 0.0
        lim[self.goal_dist] = 0.0
        lim[self.v] = 0.0
        return lim


def sample_rho(rng: np.random.Generator, cfg: AugmentConfig) -> float:
    """Eq. 12: rho = 1 with probability 1 - P, else rho ~ U[1, M]; always 1 when pinned.

    Always draws two numbers so that the generator advances identically whether
    or not augmentation is on (or the world pinned), keeping other streams aligned
    across configs.
    """
    eps, u = rng.random(2)
    if not cfg.enabled or cfg.pinned or eps >= cfg.probability:
        return 1.0
    return float(1.0 + u * (cfg.max_scale - 1.0))


def pinned_count(fraction: float, n: int) -> int:
    """How many of n worlds (or actors) a mixed fleet pins: round(fraction * n), halves up
    (Python's round() sends 0.5 to 0 and 1.5 to 2; here 0.5 -> 1, 1.5 -> 2).

    >>> [pinned_count(0.5, n) for n in (1, 2, 3, 4)], pinned_count(0.0, 8), pinned_count(1.0, 3)
    ([1, 1, 2, 2], 0, 3)
    """
    if not 0.0 <= fraction <= 1.0:
        raise ValueError(f"pinned fraction must be in [0, 1], got {fraction!r}")
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    return min(n, math.floor(fraction * n + 0.5))


def is_pinned(index: int, n: int, fraction: float) -> bool:
    """World or actor ``index`` (0-based) of n is pinned at rho = 1 iff index < pinned_count.

    >>> [is_pinned(i, 4, 0.5) for i in range(4)]
    [True, True, False, False]
    """
    if not 0 <= index < n:
        raise ValueError(f"index {index} is not one of {n} (0 .. {n - 1})")
    return index < pinned_count(fraction, n)


def pinning_warning(cfg: AugmentConfig, n: int, what: str) -> str | None:
    """A line to warn with when ``pinned_fraction`` of n ``what`` (e.g. "worlds per run")
    pins none or all of them: the mixed fleet asked for is then no mix at all.

    >>> pinning_warning(AugmentConfig(enabled=True, pinned_fraction=0.5), 1, "worlds per run")
    'augment.pinned_fraction = 0.5 of 1 worlds per run pins 1: no mixed fleet (it needs 0 < round(f * n) < n)'
    """
    count = pinned_count(cfg.pinned_fraction, n)
    if not cfg.enabled or cfg.pinned or not 0.0 < cfg.pinned_fraction < 1.0 or 0 < count < n:
        return None
    return (f"augment.pinned_fraction = {cfg.pinned_fraction:g} of {n} {what} pins {count}: "
            "no mixed fleet (it needs 0 < round(f * n) < n)")


def pinned_worlds(cfg: AugmentConfig, worlds: int) -> list[bool]:
    """Which of one run's W worlds are pinned in the trainers: all of them with
    ``cfg.pinned``, else the first round(pinned_fraction * W)."""
    return [cfg.pinned or is_pinned(w, worlds, cfg.pinned_fraction) for w in range(worlds)]


def imagined_observation(real_obs: FloatArray, rho: float, layout: ObsLayout) -> np.ndarray:
    """Eq. 10: scale the distance-dependent entries by rho and clip at their limits.

    Works on a single observation (dim,) or a batch (..., dim).
    """
    if rho < 1.0 or not math.isfinite(rho):
        raise ValueError(f"rho must be a finite number >= 1, got {rho!r}")
    obs = np.asarray(real_obs, dtype=np.float32)
    if obs.shape[-1] != layout.dim:
        raise ValueError(f"observation has {obs.shape[-1]} entries, expected {layout.dim}")
    mask = layout._mask  # cached: this runs every env step  # noqa: SLF001
    out = obs.copy()
    out[..., mask] = np.minimum(obs[..., mask] * np.float32(rho), layout._clip_limits)  # noqa: SLF001
    return out


def clip_observation(obs: FloatArray, layout: ObsLayout) -> np.ndarray:
    """An observation from outside the env (a robot's sensors) clipped as the env's are:
    every entry into [lower_limits, observed_upper], the goal-distance cap included
    (float32; (dim,) or (..., dim)). Inside the env :func:`imagined_observation` applies
    the same upper bound to the distance entries; the others never leave their limits there."""
    x = np.asarray(obs, dtype=np.float32)
    if x.shape[-1] != layout.dim:
        raise ValueError(f"observation has {x.shape[-1]} entries, expected {layout.dim}")
    return np.clip(x, layout.lower_limits(), layout._observed_upper)  # noqa: SLF001


def real_velocity(v_imagined: float, w_imagined: float, rho: float) -> tuple[float, float]:
    """Eq. 11: the simulated robot executes (v / rho, w)."""
    return v_imagined / rho, w_imagined


def simulated_radius(radius_m: float, rho: float) -> float:
    """The simulated robot shrinks by 1/rho so that contact in the real map is
    contact of the full-size robot in the rho-scaled imagined map."""
    return radius_m / rho


def action_to_velocity(action: FloatArray, v_max: float, w_max: float) -> tuple[float, float]:
    """Map a in [-1, 1]^2 to v = (a0 + 1) / 2 * v_max, w = a1 * w_max (imagined)."""
    a0, a1 = float(action[0]), float(action[1])
    return (a0 + 1.0) * 0.5 * v_max, a1 * w_max


def velocity_to_action(
    v: float | FloatArray, w: float | FloatArray, v_max: float, w_max: float
) -> np.ndarray:
    """Inverse of action_to_velocity, clipped into [-1, 1]^2; (2,) for scalars,
    (..., 2) for arrays of velocities."""
    a = np.stack([2.0 * np.asarray(v) / v_max - 1.0, np.asarray(w) / w_max], axis=-1)
    return np.clip(a, -1.0, 1.0).astype(np.float32)


def step_reward(
    outcome: Outcome, d_prev_imagined: float, d_next_imagined: float, env: EnvConfig
) -> float:
    """Reward of the imagined transition.

    sparse: +reach_reward on reach, crash_reward on collision, else 0;
    dense:  the sparse terms, else dense_coef * (d_t - d_{t+1}).
    Both subtract the optional constant time_penalty on every step.
    """
    if outcome is Outcome.REACHED:
        r = env.reach_reward
    elif outcome is Outcome.COLLIDED:
        r = env.crash_reward
    elif env.reward == "dense":
        r = env.dense_coef * (d_prev_imagined - d_next_imagined)
    else:
        r = 0.0
    return float(r - env.time_penalty)


def step_cap(env: EnvConfig, rho: float, evaluation: bool = False) -> int:
    """Episode step cap: T_max in evaluation, else max_steps (times rho by default,
    since the imagined world is rho times larger at unchanged imagined speed)."""
    if evaluation:
        return env.eval_max_steps
    if env.scale_max_steps_with_rho:
        return int(math.ceil(env.max_steps * rho - 1e-9))
    return env.max_steps


def score(success: bool, steps: int, t_max: int) -> float:
    """Evaluation score of §V-A: S = 1 - 2 T_s / T_max on success, else -1."""
    if t_max <= 0:
        raise ValueError(f"t_max must be > 0, got {t_max}")
    return 1.0 - 2.0 * steps / t_max if success else -1.0
