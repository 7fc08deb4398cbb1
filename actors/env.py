"""The gymnasium navigation env with scenario augmentation (``scenaug/Nav-v0``).

Each episode draws rho (Eq. 12) from the episode's seeded generator. The
simulated robot then lives in the real map with radius r / rho and executes
(v / rho, w) (Eq. 11), while the policy sees and acts in the imagined world:

    obs_t  = imagined_observation(real_obs_t, rho)            (Eq. 10)
    a_t    -> (v_i, w_i) = action_to_velocity(a_t)            imagined action
    reward, reached: from the imagined goal distance rho * d_t

With rho = 1 (augmentation off, or evaluation) this is the plain env.

    env = NavEnv(map="env1", reward="dense", augment=True)
    obs, info = env.reset(seed=0)                  # info["rho"]
    obs, r, terminated, truncated, info = env.step(env.action_space.sample())
    # terminated: reached or collided; truncated: timeout (not a terminal state)

This module is only the gymnasium face (spaces, reset options, the
attributes the live view reads); the per-robot episode logic lives in
:mod:`scenaug.actors.episode`, which the batched env runs too.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from scenaug.actors.episode import (
    Episode,
    advance,
    check_action,
    finish_step,
    new_episode,
    observe,
    resolve_configs,
    step_info,
)
from scenaug.actors.robot import Pose
from scenaug.actors.world import LidarBackend, World
from scenaug.common.augment import ObsLayout
from scenaug.common.wire.vocabulary import Outcome
from scenaug.common.config import AugmentConfig, EnvConfig
from scenaug.common.maps import MapSpec


class NavEnv(gym.Env[np.ndarray, np.ndarray]):
    """Map navigation with a 34-value imagined observation and a 2-D action.

    ``reset(seed, options)`` options: ``{"task": Task}`` fixes start and goal,
    ``{"rho": float}`` forces rho, ``{"evaluation": bool}`` overrides the mode
    (evaluation: rho = 1 unless forced, cap = eval_max_steps).
    Exposes ``layout``, ``rho``, ``pose``, ``goal``, ``world``, ``map_spec``,
    ``last_scan`` (the raw 1080-range real scan) and ``episode``.
    """

    metadata = {"render_modes": [], "render_fps": 5}

    def __init__(
        self,
        env_cfg: EnvConfig | None = None,
        augment_cfg: AugmentConfig | None = None,
        map: str | MapSpec | None = None,  # noqa: A002 - the documented gymnasium.make keyword
        reward: str | None = None,
        augment: bool | None = None,
        evaluation: bool = False,
        lidar_backend: LidarBackend = "numpy",
    ) -> None:
        super().__init__()
        self.env_cfg, self.augment_cfg, self.map_spec = resolve_configs(
            env_cfg, augment_cfg, map, reward, augment
        )
        self.evaluation = evaluation
        self.world = World(self.map_spec, self.env_cfg, lidar_backend=lidar_backend)
        self.layout = ObsLayout.from_env(self.env_cfg)
        self.observation_space = gym.spaces.Box(
            low=self.layout.lower_limits(), high=self.layout.upper_limits(), dtype=np.float32
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self.episode: Episode | None = None
        self.last_scan = np.full(self.env_cfg.lidar_beams, self.env_cfg.lidar_range_m)

    # The live view and the evaluator read these.
    @property
    def rho(self) -> float:
        return 1.0 if self.episode is None else self.episode.rho

    @property
    def pose(self) -> Pose:
        return self._ep().pose

    @property
    def goal(self) -> tuple[float, float]:
        return self._ep().goal

    def _ep(self) -> Episode:
        if self.episode is None:
            raise RuntimeError("call reset() before reading the episode state")
        return self.episode

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        opts = options or {}
        evaluation = bool(opts.get("evaluation", self.evaluation))
        self.episode = new_episode(
            self.world,
            self.np_random,
            self.env_cfg,
            self.augment_cfg,
            evaluation=evaluation,
            task=opts.get("task"),
            rho=opts.get("rho"),
        )
        self.last_scan = self.world.scan(np.array([self.episode.pose]))[0]
        obs = observe(self.episode, self.last_scan, self.layout, self.world.pool_window)
        return obs, step_info(self.episode)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        ep = self._ep()
        if ep.outcome is not Outcome.RUNNING:
            raise RuntimeError("episode is over; call reset()")
        a = check_action(action)
        d_prev, _ = advance(self.world, ep, a, self.env_cfg)
        self.last_scan = self.world.scan(np.array([ep.pose]))[0]
        obs = observe(ep, self.last_scan, self.layout, self.world.pool_window)
        reward, terminated, truncated = finish_step(ep, d_prev, self.env_cfg)
        return obs, reward, terminated, truncated, step_info(ep)
