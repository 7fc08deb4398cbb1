"""K navigation worlds in one process, stepped with one vectorised LiDAR call.

All K robots share one :class:`World` (the map is static), so a step is K
arc/collision checks in pymunk plus a single ``World.scan`` over every pose
that needs an observation. Episodes auto-reset.

    envs = BatchedNavEnv(8, env_cfg, augment_cfg, seed=derive_seed(run_seed, "actor", 3))
    obs = envs.reset()                                   # (K, 34)
    next_obs, reward, terminated, truncated, infos = envs.step(actions)   # actions (K, 2)
    # store (obs, actions, reward, infos["final_obs"], terminated): for a world
    # that just ended, next_obs[k] is already the first observation of its new
    # episode, and infos["final_obs"][k] is the true last observation of the
    # old one (equal to next_obs[k] for every world that did not end).
    obs = next_obs

Per-world info (arrays of length K, describing the step just taken):
``rho``, ``outcome`` (list of str), ``goal_dist_real``, ``goal_dist_imagined``,
``steps``, ``max_steps``, ``done`` (terminated | truncated) and ``final_obs``.
``envs.rhos`` holds the rho of each world's current episode.

World k draws its episodes from ``gymnasium.utils.seeding.np_random(derive_seed(seed, k))``,
so it replays exactly ``NavEnv().reset(seed=derive_seed(seed, k))`` and its successors.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.utils import seeding

from scenaug.actors.episode import (
    Episode,
    advance,
    check_action,
    finish_step,
    new_episode,
    observe,
    resolve_configs,
)
from scenaug.actors.world import World
from scenaug.common.augment import ObsLayout
from scenaug.common.config import AugmentConfig, EnvConfig
from scenaug.common.errors import ActionError
from scenaug.common.maps import MapSpec
from scenaug.common.seeding import derive_seed


class BatchedNavEnv:
    """K auto-resetting worlds on one map; see the module docstring for the protocol."""

    def __init__(
        self,
        k: int,
        env_cfg: EnvConfig | None = None,
        augment_cfg: AugmentConfig | None = None,
        seed: int = 0,
        evaluation: bool = False,
        map: str | MapSpec | None = None,  # noqa: A002 - same keyword as NavEnv
    ) -> None:
        if k <= 0:
            raise ValueError(f"k must be > 0, got {k}")
        self.k = k
        self.env_cfg, self.augment_cfg, self.map_spec = resolve_configs(env_cfg, augment_cfg, map, None, None)
        self.evaluation = evaluation
        self.world = World(self.map_spec, self.env_cfg)
        self.layout = ObsLayout.from_env(self.env_cfg)
        self.rngs = [seeding.np_random(derive_seed(seed, i))[0] for i in range(k)]
        self.episodes: list[Episode] = []
        self.last_scans = np.full((k, self.env_cfg.lidar_beams), self.env_cfg.lidar_range_m)

    @property
    def rhos(self) -> np.ndarray:
        return np.array([ep.rho for ep in self.episodes])

    def _new(self, i: int) -> Episode:
        return new_episode(self.world, self.rngs[i], self.env_cfg, self.augment_cfg, self.evaluation)

    def _observe(self, eps: list[Episode], scans: np.ndarray) -> np.ndarray:
        w = self.world.pool_window
        return np.stack([observe(ep, s, self.layout, w) for ep, s in zip(eps, scans)])

    def reset(self) -> np.ndarray:
        """Start a fresh episode in every world; returns obs (K, 34)."""
        self.episodes = [self._new(i) for i in range(self.k)]
        self.last_scans = self.world.scan(np.array([ep.pose for ep in self.episodes]))
        return self._observe(self.episodes, self.last_scans)

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if not self.episodes:
            raise RuntimeError("call reset() before step()")
        acts = np.asarray(actions)
        if acts.shape != (self.k, 2):
            raise ActionError(f"actions have shape {acts.shape}, expected ({self.k}, 2)")
        checked = []
        for i in range(self.k):
            try:
                checked.append(check_action(acts[i]))
            except ActionError as exc:
                raise ActionError(f"world {i}: {exc}") from None
        reward = np.zeros(self.k)
        terminated = np.zeros(self.k, dtype=bool)
        truncated = np.zeros(self.k, dtype=bool)
        for i, (ep, a) in enumerate(zip(self.episodes, checked)):
            d_prev, _ = advance(self.world, ep, a, self.env_cfg)
            reward[i], terminated[i], truncated[i] = finish_step(ep, d_prev, self.env_cfg)
        info: dict[str, Any] = {
            "rho": self.rhos,
            "outcome": [ep.outcome.value for ep in self.episodes],
            "goal_dist_real": np.array([ep.d_real for ep in self.episodes]),
            "goal_dist_imagined": np.array([ep.d_imagined for ep in self.episodes]),
            "steps": np.array([ep.steps for ep in self.episodes]),
            "max_steps": np.array([ep.cap for ep in self.episodes]),
        }
        done = terminated | truncated
        # Outcomes are known before the scan, so the final poses of ended
        # episodes and the start poses of their successors share one LiDAR call.
        ended = [i for i in range(self.k) if done[i]]
        fresh = {i: self._new(i) for i in ended}
        poses = [ep.pose for ep in self.episodes] + [fresh[i].pose for i in ended]
        scans = self.world.scan(np.array(poses))
        final_obs = self._observe(self.episodes, scans[: self.k])
        next_obs = final_obs.copy()
        for j, i in enumerate(ended):
            self.episodes[i] = fresh[i]
            next_obs[i] = observe(fresh[i], scans[self.k + j], self.layout, self.world.pool_window)
        self.last_scans = scans[: self.k].copy()
        for j, i in enumerate(ended):
            self.last_scans[i] = scans[self.k + j]
        info["done"] = done
        info["final_obs"] = final_obs
        return next_obs, reward, terminated, truncated, info
