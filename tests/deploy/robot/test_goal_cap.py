"""The goal-distance cap on the robot: a policy exported from a capped run sees a far goal
at the cap in `scenaug drive`, exactly as its training env showed it."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
import torch

from scenaug.actors.world.batched import BatchedNavEnv
from scenaug.common.augment import ObsLayout
from scenaug.common.config.sections import AugmentConfig, load_config, to_dict
from scenaug.common.maps.spec import Task
from scenaug.common.networks import build_policy, policy_weights
from scenaug.deploy.robot.cdr import Goal, Odom, Scan
from scenaug.deploy.robot.drive import Controller
from scenaug.deploy.robot.export import export
from scenaug.deploy.robot.policy import OnnxPolicy
from scenaug.common.checkpoint import save_checkpoint


def exported(tmp_path: Path, preset: str, weights: dict[str, np.ndarray] | None = None) -> tuple[OnnxPolicy, dict[str, np.ndarray]]:
    """A fresh SAC policy of ``preset`` (or ``weights``) through `scenaug export`, loaded as the robot loads it."""
    cfg = load_config(preset)
    if weights is None:
        torch.manual_seed(0)
        weights = {k: np.asarray(v) for k, v in policy_weights(build_policy(ObsLayout.from_env(cfg.env), cfg.network)).items()}
    ckpt = tmp_path / f"{preset}.pt"
    save_checkpoint(ckpt, {"kind": "scenaug-policy", "policy": weights, "config": to_dict(cfg)})
    export(ckpt, tmp_path / f"{preset}.onnx")
    return OnnxPolicy.load(tmp_path / f"{preset}.onnx"), weights


def open_scan(r: float = 3.0) -> Scan:
    step = math.radians(270.0) / 1080
    return Scan(time.time(), "laser", -math.radians(270.0) / 2 + step / 2, step, 0.0, 5.0, np.full(1080, r, np.float32))


def command(ctl: Controller, goal_ahead_m: float) -> tuple[float, float]:
    odom = Odom(0.0, "odom", 0.0, 0.0, 0.0, 0.1, 0.0)
    cmd = ctl.step(0.0, open_scan(), 0.0, odom, 0.0, Goal(0.0, "odom", goal_ahead_m, 0.0))
    assert cmd.stop is None
    return cmd.v, cmd.w


def test_the_robot_sees_a_far_goal_at_the_cap_and_a_near_one_as_it_is(tmp_path: Path) -> None:
    capped, weights = exported(tmp_path, "sac_sr_goalcap")
    plain, _ = exported(tmp_path, "sac_sr", weights)  # the same network, no cap
    cap = load_config("sac_sr_goalcap").env.goal_distance_cap_m
    assert capped.info.layout.goal_dist_cap == cap and plain.info.layout.goal_dist_cap == 0.0
    assert capped.info.upper[capped.info.goal_dist_index] == np.float32(cap)
    on_cap, on_plain = Controller(capped, 0.5, 0.2), Controller(plain, 0.5, 0.2)
    assert command(on_cap, 15.0) == command(on_cap, float(np.float32(cap)))
    assert command(on_plain, 15.0) != command(on_plain, float(np.float32(cap)))  # this network does see d
    assert command(on_cap, 3.0) == command(on_plain, 3.0)


def test_the_robots_observation_of_a_far_goal_is_the_training_envs(tmp_path: Path) -> None:
    policy, _ = exported(tmp_path, "sac_sr_goalcap")
    env_cfg = load_config("sac_sr_goalcap", ['env.map="env4"']).env
    envs = BatchedNavEnv(1, env_cfg, AugmentConfig(enabled=False), evaluation=True)
    seen_in_training = envs.start_tasks([Task("far", (1.5, 1.5), 0.0, (13.5, 10.5))])  # 15 m away
    robot_obs = seen_in_training[0].copy()
    robot_obs[envs.layout.goal_dist] = 15.0  # what odometry gives the drive node
    action, _ = policy.act(robot_obs)
    np.testing.assert_array_equal(action, policy.run(seen_in_training)[0][0])
    assert not np.array_equal(policy.run(robot_obs[None, :])[0][0], action)  # unclipped it would act otherwise
