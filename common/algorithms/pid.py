"""The PID guide that drives the warm-up episodes (the authors' law, with one fix).

From the observation's goal distance d and angle phi (robot frame), the goal
sits at (x, y) = (d cos phi, d sin phi). The guide commands

    v = clip(K_x * x, 0, v_max),   w = clip(K_y * y, -w_max, w_max)

except that a goal behind the robot (x < 0) turns it at full rate towards the
goal's side, where the plain law would stall (``warmup.pid_turn_behind``; false
gives the plain law)

and returns the normalised action (velocity_to_action). It works on the
imagined observation like the policy, so under augmentation it acts in the
imagined world exactly as the policy would.

    >>> import numpy as np
    >>> from scenaug.common.config.sections import EnvConfig, WarmupConfig
    >>> layout = ObsLayout.from_env(EnvConfig())
    >>> obs = np.zeros(layout.dim, np.float32); obs[layout.goal_dist] = 2.0   # goal 2 m ahead
    >>> pid_action(obs, layout, WarmupConfig())
    array([1., 0.], dtype=float32)
"""

from __future__ import annotations

import numpy as np

from scenaug.common.augment import ObsLayout, velocity_to_action
from scenaug.common.config.sections import WarmupConfig


def pid_action(obs: np.ndarray, layout: ObsLayout, cfg: WarmupConfig) -> np.ndarray:
    """Guide action(s) in [-1, 1]^2 for one observation (dim,) or a batch (N, dim)."""
    arr = np.asarray(obs, dtype=np.float64)
    d = arr[..., layout.goal_dist]
    phi = arr[..., layout.goal_angle]
    v = np.clip(cfg.pid_gain_x * d * np.cos(phi), 0.0, layout.v_max)
    w = np.clip(cfg.pid_gain_y * d * np.sin(phi), -layout.w_max, layout.w_max)
    # With the goal behind, v clips to 0 and K_y * d * sin(phi) vanishes as phi
    # nears pi: the authors' law then turns slowly or not at all. Turn at full
    # rate towards the goal's side (left when exactly behind) until it is ahead.
    if not cfg.pid_turn_behind:
        return velocity_to_action(v, w, layout.v_max, layout.w_max)
    behind = np.cos(phi) < 0.0
    side = np.where(np.sin(phi) < 0.0, -1.0, 1.0)
    w = np.where(behind, side * layout.w_max, w)
    return velocity_to_action(v, w, layout.v_max, layout.w_max)
