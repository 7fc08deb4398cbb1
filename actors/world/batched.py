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
``world_seeds`` replaces that derivation with one explicit seed per world: the
multi-seed trainer (:mod:`scenaug.actors.member_rollout`) puts K runs' worlds in one
env, run k's worlds seeded as ``world_seeds_of(seed_k, W)``, as its own env would be.

``pinned`` (one flag per world; a mixed fleet, ``augment.pinned_fraction``) runs world k
at rho = 1 on every episode, as ``augment.pinned`` does for all of them: the trainers pass
``augment.pinned_worlds(cfg.augment, W)`` per run. A pinned world still draws its Eq. 12
numbers, so with no world pinned every stream is the one an env built without ``pinned`` has.

Evaluation runs fixed tasks instead, without auto-reset (:mod:`scenaug.actors.evaluation.member_policies`)::

    envs = BatchedNavEnv(len(tasks), env_cfg, AugmentConfig(enabled=False), evaluation=True)
    obs = envs.start_tasks(tasks)                        # world i on tasks[i], rho = 1
    running = np.arange(envs.k)
    obs_r, reward, terminated, truncated, info = envs.step_worlds(running, actions)   # (n, 2) actions
    # a world whose episode ended is done: leave it out of the next step_worlds
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from typing import Any

import numpy as np
import numpy.typing as npt
from gymnasium.utils import seeding

from scenaug.actors.world.episode import (
    Episode,
    advance,
    check_action,
    finish_step,
    new_episode,
    observe,
    resolve_configs,
)
from scenaug.actors.world.scene import World
from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import AugmentConfig, EnvConfig
from scenaug.common.errors import ActionError
from scenaug.common.maps.spec import MapSpec, Task
from scenaug.common.seeding import derive_seed
from scenaug.common.wire.vocabulary import Outcome


def world_seeds_of(seed: int, k: int) -> list[int]:
    """The seed of each of K worlds of an env built with ``seed``: world i <- derive_seed(seed, i)."""
    return [derive_seed(seed, i) for i in range(k)]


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
        world_seeds: Sequence[int] | None = None,
        pinned: Sequence[bool] | None = None,
    ) -> None:
        if k <= 0:
            raise ValueError(f"k must be > 0, got {k}")
        seeds = world_seeds_of(seed, k) if world_seeds is None else [int(s) for s in world_seeds]
        if len(seeds) != k:
            raise ValueError(f"world_seeds: {len(seeds)} seeds for {k} worlds")
        self.k = k
        self.env_cfg, self.augment_cfg, self.map_spec = resolve_configs(env_cfg, augment_cfg, map, None, None)
        self.evaluation = evaluation
        self.world = World(self.map_spec, self.env_cfg)
        self.layout = ObsLayout.from_env(self.env_cfg)
        self.rngs = [seeding.np_random(s)[0] for s in seeds]
        flags = [False] * k if pinned is None else [bool(p) for p in pinned]
        if len(flags) != k:
            raise ValueError(f"pinned: {len(flags)} flags for {k} worlds")
        self.world_augment = [replace(self.augment_cfg, pinned=True) if p else self.augment_cfg for p in flags]
        """World k's augmentation: the env's, pinned at rho = 1 where ``pinned[k]``."""
        self.episodes: list[Episode] = []
        self.last_scans = np.full((k, self.env_cfg.lidar_beams), self.env_cfg.lidar_range_m)

    @property
    def rhos(self) -> np.ndarray:
        return np.array([ep.rho for ep in self.episodes])

    def _new(self, i: int) -> Episode:
        return new_episode(self.world, self.rngs[i], self.env_cfg, self.world_augment[i], self.evaluation)

    def _observe(self, eps: list[Episode], scans: np.ndarray) -> np.ndarray:
        w = self.world.pool_window
        return np.stack([observe(ep, s, self.layout, w) for ep, s in zip(eps, scans)])

    def reset(self) -> np.ndarray:
        """Start a fresh episode in every world; returns obs (K, 34)."""
        self.episodes = [self._new(i) for i in range(self.k)]
        self.last_scans = self.world.scan(np.array([ep.pose for ep in self.episodes]))
        return self._observe(self.episodes, self.last_scans)

    def start_tasks(self, tasks: Sequence[Task]) -> np.ndarray:
        """World i starts ``tasks[i]`` at rho = 1, as ``NavEnv.reset(options={"task": tasks[i],
        "rho": 1.0})`` does (with the evaluation cap when built with ``evaluation=True``);
        returns obs (K, 34). Step these episodes with :meth:`step_worlds`: they do not auto-reset."""
        if len(tasks) != self.k:
            raise ValueError(f"start_tasks: {len(tasks)} tasks for {self.k} worlds")
        self.episodes = [
            new_episode(self.world, rng, self.env_cfg, self.augment_cfg, self.evaluation, task=task, rho=1.0)
            for rng, task in zip(self.rngs, tasks)
        ]
        self.last_scans = self.world.scan(np.array([ep.pose for ep in self.episodes]))
        return self._observe(self.episodes, self.last_scans)

    def _checked(self, actions: np.ndarray, worlds: Sequence[int]) -> list[np.ndarray]:
        """Validated actions, one per world in ``worlds``; an ActionError names the world."""
        acts = np.asarray(actions)
        if acts.shape != (len(worlds), 2):
            raise ActionError(f"actions have shape {acts.shape}, expected ({len(worlds)}, 2)")
        checked = []
        for j, i in enumerate(worlds):
            try:
                checked.append(check_action(acts[j]))
            except ActionError as exc:
                raise ActionError(f"world {i}: {exc}") from None
        return checked

    def _advance(
        self, worlds: Sequence[int], checked: list[np.ndarray]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One control period of each world in ``worlds``: (reward, terminated, truncated, info)."""
        n = len(worlds)
        reward = np.zeros(n)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        eps = [self.episodes[i] for i in worlds]
        for j, (ep, a) in enumerate(zip(eps, checked)):
            d_prev, _ = advance(self.world, ep, a, self.env_cfg)
            reward[j], terminated[j], truncated[j] = finish_step(ep, d_prev, self.env_cfg)
        info: dict[str, Any] = {
            "rho": np.array([ep.rho for ep in eps]),
            "outcome": [ep.outcome.value for ep in eps],
            "goal_dist_real": np.array([ep.d_real for ep in eps]),
            "goal_dist_imagined": np.array([ep.d_imagined for ep in eps]),
            "steps": np.array([ep.steps for ep in eps]),
            "max_steps": np.array([ep.cap for ep in eps]),
            "done": terminated | truncated,
        }
        return reward, terminated, truncated, info

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if not self.episodes:
            raise RuntimeError("call reset() before step()")
        every = range(self.k)
        reward, terminated, truncated, info = self._advance(every, self._checked(actions, every))
        done = info["done"]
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
        info["final_obs"] = final_obs
        return next_obs, reward, terminated, truncated, info

    def step_worlds(
        self, worlds: npt.ArrayLike, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Step only ``worlds`` (distinct indices of running episodes) with ``actions``
        (n, 2), and reset none: an episode that ends stays ended (evaluation runs each
        task once). Returns obs (n, 34), reward, terminated, truncated and the per-world
        info of :meth:`step` (without ``final_obs``: obs is the last observation), in the
        order of ``worlds``; one LiDAR call scans all n poses."""
        idx = [int(i) for i in np.asarray(worlds, dtype=np.int64).reshape(-1)]
        if not idx:
            raise ValueError("step_worlds: no worlds to step")
        for i in idx:
            if not 0 <= i < len(self.episodes):
                raise ValueError(f"step_worlds: no world {i} (this env has {len(self.episodes)} started)")
            if self.episodes[i].outcome is not Outcome.RUNNING:
                raise RuntimeError(f"step_worlds: world {i}'s episode is over")
        if len(set(idx)) != len(idx):
            raise ValueError(f"step_worlds: a world is listed twice in {idx}")
        reward, terminated, truncated, info = self._advance(idx, self._checked(actions, idx))
        eps = [self.episodes[i] for i in idx]
        scans = self.world.scan(np.array([ep.pose for ep in eps]).reshape(-1, 3))
        self.last_scans[idx] = scans
        return self._observe(eps, scans), reward, terminated, truncated, info
