"""The episode kernel: one robot's episode in the real map, seen in the imagined world.

Both the gymnasium wrapper (:class:`~scenaug.actors.world.env.NavEnv`) and the
batched env (:class:`~scenaug.actors.world.batched.BatchedNavEnv`) run this code, so
one seed gives the same episodes whichever wrapper steps it. Per episode rho is
drawn (Eq. 12); the simulated robot has radius r / rho and executes (v / rho, w)
(Eq. 11); the policy observes the imagined world (Eq. 10)::

    ep = new_episode(world, rng, env_cfg, aug_cfg)            # draws rho, start, goal
    obs = observe(ep, world.scan(np.array([ep.pose]))[0], layout, world.pool_window)
    d_prev, _ = advance(world, ep, check_action(a), env_cfg)  # one control period
    reward, terminated, truncated = finish_step(ep, d_prev, env_cfg)
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from scenaug.actors.world.lidar import pool_min
from scenaug.actors.world.robot import Pose
from scenaug.actors.world.scene import World, real_observation
from scenaug.common import augment
from scenaug.common.augment import ObsLayout
from scenaug.common.frames import goal_polar
from scenaug.common.wire.vocabulary import Outcome
from scenaug.common.config.sections import AugmentConfig, EnvConfig
from scenaug.common.errors import ActionError
from scenaug.common.maps.catalog import load_map
from scenaug.common.maps.spec import MapSpec, Task

START_MARGIN_M = 0.1
"""Imagined clearance beyond the robot radius required at a random start."""
_ACTION_TOL = 1e-6


@dataclass
class Episode:
    """One robot's episode state in the real map (simulated quantities)."""

    rho: float
    pose: Pose
    goal: tuple[float, float]
    cap: int
    d_real: float
    steps: int = 0
    v: float = 0.0
    """Real (simulated) linear velocity of the last action."""
    w: float = 0.0
    outcome: Outcome = Outcome.RUNNING
    task: str = ""

    @property
    def d_imagined(self) -> float:
        """Goal distance in the imagined world: rewards and reaching are judged on it."""
        return self.rho * self.d_real


def check_action(action: Any) -> np.ndarray:
    """A validated action (2,) in [-1, 1]; raises ActionError naming the problem."""
    try:
        a = np.asarray(action, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ActionError(f"action {action!r}: not a numeric array") from exc
    if a.shape != (2,):
        raise ActionError(f"action has shape {a.shape}, expected (2,)")
    if not np.all(np.isfinite(a)):
        raise ActionError(f"action {a.tolist()}: must be finite (got NaN or inf)")
    if np.any(np.abs(a) > 1.0 + _ACTION_TOL):
        raise ActionError(f"action {a.tolist()}: each entry must be in [-1, 1]")
    return np.clip(a, -1.0, 1.0)


def new_episode(
    world: World,
    rng: np.random.Generator,
    env_cfg: EnvConfig,
    aug_cfg: AugmentConfig,
    evaluation: bool = False,
    task: Task | None = None,
    rho: float | None = None,
) -> Episode:
    """Draw rho, start and goal (or take the task's) for a new episode."""
    drawn = augment.sample_rho(rng, aug_cfg)  # always drawn: keeps the stream aligned
    if rho is None:
        rho = 1.0 if evaluation else drawn
    rho = float(rho)
    if not (math.isfinite(rho) and rho >= 1.0):
        raise ValueError(f"rho must be a finite number >= 1, got {rho!r}")
    r_sim = augment.simulated_radius(env_cfg.robot_radius_m, rho)
    if task is not None:
        pose: Pose = (float(task.start_xy[0]), float(task.start_xy[1]), float(task.start_yaw))
        goal = (float(task.goal_xy[0]), float(task.goal_xy[1]))
        name = task.name
    else:
        x, y = world.sample_free(rng, r_sim + START_MARGIN_M / rho)
        yaw = float(rng.uniform(-math.pi, math.pi))
        goal = world.sample_free(
            rng,
            r_sim,
            center=(x, y),
            half_window=0.5 * env_cfg.goal_window_m,
            avoid=(x, y),
            min_avoid_dist=2.0 * env_cfg.goal_tolerance_m / rho,
        )
        pose, name = (x, y, yaw), ""
    d_real, _ = goal_polar(pose, goal)
    cap = augment.step_cap(env_cfg, rho, evaluation)
    return Episode(rho=rho, pose=pose, goal=goal, cap=cap, d_real=d_real, task=name)


def advance(world: World, ep: Episode, action: np.ndarray, env_cfg: EnvConfig) -> tuple[float, bool]:
    """Apply a validated imagined action for one period; returns (d_prev_imagined, collided)."""
    v_i, w_i = augment.action_to_velocity(action, env_cfg.v_max, env_cfg.w_max)
    v_s, w_s = augment.real_velocity(v_i, w_i, ep.rho)
    radius = augment.simulated_radius(env_cfg.robot_radius_m, ep.rho)
    d_prev = ep.d_imagined
    ep.pose, collided = world.move(ep.pose, v_s, w_s, radius)
    ep.v, ep.w = v_s, w_s
    ep.steps += 1
    ep.d_real, _ = goal_polar(ep.pose, ep.goal)
    if collided:
        ep.outcome = Outcome.COLLIDED
    elif ep.d_imagined < env_cfg.goal_tolerance_m:
        ep.outcome = Outcome.REACHED
    elif ep.steps >= ep.cap:
        ep.outcome = Outcome.TIMEOUT
    else:
        ep.outcome = Outcome.RUNNING
    return d_prev, collided


def observe(ep: Episode, scan: np.ndarray, layout: ObsLayout, window: int) -> np.ndarray:
    """The imagined observation (float32, Eq. 10) from the raw real scan."""
    real = real_observation(pool_min(scan, window), ep.pose, ep.goal, ep.v, ep.w)
    return augment.imagined_observation(real, ep.rho, layout)


def step_info(ep: Episode) -> dict[str, Any]:
    """The gymnasium ``info`` of the step just taken (the evaluator and the view read it)."""
    return {
        "rho": ep.rho,
        "outcome": ep.outcome.value,
        "goal_dist_real": ep.d_real,
        "goal_dist_imagined": ep.d_imagined,
        "steps": ep.steps,
        "max_steps": ep.cap,
        "is_success": ep.outcome is Outcome.REACHED,
        "task": ep.task,
    }


def finish_step(ep: Episode, d_prev: float, env_cfg: EnvConfig) -> tuple[float, bool, bool]:
    """(reward, terminated, truncated) of the step that ``advance`` just applied."""
    reward = augment.step_reward(ep.outcome, d_prev, ep.d_imagined, env_cfg)
    return reward, ep.outcome.terminal, ep.outcome is Outcome.TIMEOUT


def resolve_configs(
    env_cfg: EnvConfig | None,
    augment_cfg: AugmentConfig | None,
    map_name: str | MapSpec | None,
    reward: str | None,
    augment_on: bool | None,
) -> tuple[EnvConfig, AugmentConfig, MapSpec]:
    """Apply the keyword conveniences on top of the configs and load the map."""
    env_cfg = env_cfg or EnvConfig()
    augment_cfg = augment_cfg or AugmentConfig()
    if reward is not None:
        env_cfg = replace(env_cfg, reward=reward)  # type: ignore[arg-type]
    if isinstance(map_name, str):
        env_cfg = replace(env_cfg, map=map_name)
    if augment_on is not None:
        augment_cfg = replace(augment_cfg, enabled=bool(augment_on))
    spec = map_name if isinstance(map_name, MapSpec) else load_map(env_cfg.map, env_cfg.robot_radius_m)
    return env_cfg, augment_cfg, spec
