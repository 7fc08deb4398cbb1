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

Rendering (:mod:`scenaug.actors.world.render`) draws the real world the env steps,
with the robot at its simulated size; ``render_fps`` is 1 / control period::

    env = RecordVideo(gymnasium.make("scenaug/Nav-v0", render_mode="rgb_array"), "videos")
    env = NavEnv(render_mode="human")              # needs pygame and a display

This module is only the gymnasium face (spaces, reset options, rendering, the
attributes the live view reads); the per-robot episode logic lives in
:mod:`scenaug.actors.world.episode`, which the batched env runs too.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from scenaug.actors.world.episode import (
    Episode,
    advance,
    check_action,
    finish_step,
    new_episode,
    observe,
    resolve_configs,
    step_info,
)
from scenaug.actors.world.render import Frame, MapCanvas, Scene
from scenaug.actors.world.robot import Pose
from scenaug.actors.world.viewer import HumanWindow
from scenaug.actors.world.scene import LidarBackend, World
from scenaug.common.augment import ObsLayout, simulated_radius
from scenaug.common.wire.vocabulary import Outcome
from scenaug.common.config.sections import AugmentConfig, EnvConfig
from scenaug.common.maps.spec import MapSpec


class NavEnv(gym.Env[np.ndarray, np.ndarray]):
    """Map navigation with a 34-value imagined observation and a 2-D action.

    ``reset(seed, options)`` options: ``{"task": Task}`` fixes start and goal,
    ``{"rho": float}`` forces rho, ``{"evaluation": bool}`` overrides the mode
    (evaluation: rho = 1 unless forced, cap = eval_max_steps).
    Exposes ``layout``, ``rho``, ``pose``, ``goal``, ``world``, ``map_spec``,
    ``last_scan`` (the raw 1080-range real scan), ``episode``, and for drawing
    ``scene()`` and ``canvas`` (:mod:`scenaug.actors.world.render`).

    ``render_mode``: None, ``"rgb_array"`` (``render()`` returns the frame) or
    ``"human"`` (a pygame window, drawn at every reset and step).
    """

    # render_fps is the control rate, so a recorded video plays in real time; an
    # instance with another control_period_s carries its own (see __init__).
    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 1.0 / EnvConfig.control_period_s}

    def __init__(
        self,
        env_cfg: EnvConfig | None = None,
        augment_cfg: AugmentConfig | None = None,
        map: str | MapSpec | None = None,  # noqa: A002 - the documented gymnasium.make keyword
        reward: str | None = None,
        augment: bool | None = None,
        evaluation: bool = False,
        lidar_backend: LidarBackend = "numpy",
        render_mode: str | None = None,
    ) -> None:
        super().__init__()
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None, 'rgb_array' or 'human', got {render_mode!r}")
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
        self.metadata = {**NavEnv.metadata, "render_fps": 1.0 / self.env_cfg.control_period_s}
        self.render_mode = render_mode
        self._trail: list[tuple[float, float]] = []
        self._canvas: MapCanvas | None = None
        self._window: HumanWindow | None = None
        if render_mode == "human":  # open now: no pygame or no display fails here, not mid-episode
            size_wh = (self.canvas.width, self.canvas.height)
            self._window = HumanWindow(size_wh, self.metadata["render_fps"], f"scenaug {self.map_spec.name}")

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
        self._trail = [self.episode.pose[:2]]
        self._show()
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
        self._trail.append(ep.pose[:2])
        self._show()
        return obs, reward, terminated, truncated, step_info(ep)

    # ------------------------------------------------------------ rendering

    def render(self) -> Frame | None:
        """The current frame for ``"rgb_array"``; None otherwise ("human" draws in reset and step)."""
        if self.render_mode is None:
            gym.logger.warn("NavEnv.render() without a render_mode; make the env with render_mode='rgb_array'")
            return None
        if self.render_mode == "human":
            self._show()
            return None
        return self.canvas.draw(self.scene())

    def close(self) -> None:
        if self._window is not None:
            self._window.close()
        super().close()

    @property
    def canvas(self) -> MapCanvas:
        """The pixel geometry of this env's frames (built at the first frame)."""
        if self._canvas is None:
            self._canvas = MapCanvas(self.map_spec)
        return self._canvas

    def _show(self) -> None:
        if self._window is not None:
            self._window.show(self.canvas.draw(self.scene()))

    def scene(self) -> Scene | None:
        """The episode as the renderer sees it: the real world, the robot at r / rho."""
        ep = self.episode
        if ep is None:
            return None
        lidar = self.world.lidar
        return Scene(
            pose=ep.pose,
            radius_m=simulated_radius(self.env_cfg.robot_radius_m, ep.rho),
            goal=ep.goal,
            goal_radius_m=self.env_cfg.goal_tolerance_m / ep.rho,
            ranges=self.last_scan,
            beam_angles=np.asarray(lidar.angles, dtype=np.float64),
            max_range_m=lidar.no_return,  # a miss reads no_return (<= max range): no return drawn
            rho=ep.rho,
            steps=ep.steps,
            max_steps=ep.cap,
            outcome=ep.outcome.value,
            trail=np.array(self._trail, dtype=np.float64).reshape(-1, 2),
        )
