"""`scenaug demo`: one short episode driven by the PID guide, printed step by step.

It shows the pieces working together without torch: the map, the LiDAR, the
swept-arc collision check and scenario augmentation. With ``--rho 2`` the
robot is simulated at half size and half speed in the real map while the
observation (and the guide) live in the twice-larger imagined map.

    scenaug demo                  # env1, seed 0, rho 2
    scenaug demo --rho 1 --task 1 # plain env on evaluation task 1 of env1
"""

from __future__ import annotations

import argparse

from scenaug.actors.world.env import NavEnv
from scenaug.common.algorithms.pid import pid_action
from scenaug.common.config.sections import EnvConfig, WarmupConfig
from scenaug.common.errors import ConfigError


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--map", default="env1", help="map name, map .json or ROS map .yaml file")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--rho", type=float, default=2.0, help="scale factor (1 = no augmentation)")
    parser.add_argument("--task", type=int, default=0, help="1-based task of the map (0: random start/goal)")
    parser.add_argument("--max-steps", type=int, default=200)
    parser.add_argument("--every", type=int, default=10, help="print every N steps")


def run(args: argparse.Namespace) -> int:
    if args.rho < 1.0:
        raise ConfigError(f"--rho must be >= 1, got {args.rho}")
    if args.max_steps <= 0 or args.every <= 0:
        raise ConfigError("--max-steps and --every must be > 0")
    cfg = EnvConfig(map=args.map, max_steps=args.max_steps, scale_max_steps_with_rho=False)
    env = NavEnv(cfg, augment=args.rho > 1.0)
    options: dict[str, object] = {"rho": args.rho}
    if args.task:
        tasks = env.map_spec.tasks
        if not 1 <= args.task <= len(tasks):
            raise ConfigError(f"--task must be in 1..{len(tasks)} for map {env.map_spec.name}")
        options["task"] = tasks[args.task - 1]
    obs, info = env.reset(seed=args.seed, options=options)
    x, y, yaw = env.pose
    print(
        f"map {env.map_spec.name}, seed {args.seed}, rho {info['rho']:.2f}: simulated radius "
        f"{cfg.robot_radius_m / env.rho:.3f} m, start ({x:.2f}, {y:.2f}, {yaw:+.2f} rad), "
        f"goal ({env.goal[0]:.2f}, {env.goal[1]:.2f}), cap {info['max_steps']} steps"
    )
    print(f"{'step':>5} {'x':>6} {'y':>6} {'d_real':>7} {'d_imag':>7} {'min_range':>9} {'reward':>7}")
    total = 0.0
    warm = WarmupConfig()
    while True:
        obs, reward, terminated, truncated, info = env.step(pid_action(obs, env.layout, warm))
        total += reward
        if info["steps"] % args.every == 0 or terminated or truncated:
            x, y, _ = env.pose
            print(
                f"{info['steps']:>5} {x:>6.2f} {y:>6.2f} {info['goal_dist_real']:>7.3f} "
                f"{info['goal_dist_imagined']:>7.3f} {env.last_scan.min():>9.3f} {reward:>7.2f}"
            )
        if terminated or truncated:
            break
    print(
        f"outcome {info['outcome']} after {info['steps']} steps (terminated={terminated}, "
        f"truncated={truncated}), return {total:.2f}, rho {info['rho']:.2f}"
    )
    return 0
