"""Env throughput: steps/s with random actions, vectorised LiDAR vs pymunk per beam.

    .venv/bin/python bench/env.py [--steps 3000] [--k 16] [--map env1]
    NAVGROUND_PYTHON=/path/to/venv/bin/python .venv/bin/python bench/env.py   # add the peer

Prints absolute figures, the speed-up over the per-beam ``segment_query_first``
baseline (same env, same map, same actions), and the machine. Not a test:
numbers depend on load, so nothing asserts on them.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from machine import machine_line  # noqa: E402  (bench/ is on sys.path)
from scenaug.actors.batched import BatchedNavEnv
from scenaug.actors.env import NavEnv
from scenaug.common.config import EnvConfig

NAVGROUND_SNIPPET = """
import time, numpy as np
from navground.learning.examples.corridor_with_obstacle import get_env
env = get_env(); env.reset(seed=0); n = {steps}
rng = np.random.default_rng(0)
t = time.perf_counter()
for _ in range(n):
    _, _, te, tr, _ = env.step(env.action_space.sample())
    if te or tr: env.reset()
print(n / (time.perf_counter() - t))
"""


def machine() -> str:
    return machine_line("pymunk", "numpy")


def single(map_name: str, steps: int, backend: str) -> float:
    env = NavEnv(EnvConfig(map=map_name), augment=True, lidar_backend=backend)  # type: ignore[arg-type]
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    actions = rng.uniform(-1, 1, (steps, 2)).astype(np.float32)
    t = time.perf_counter()
    for a in actions:
        _, _, te, tr, _ = env.step(a)
        if te or tr:
            env.reset()
    return steps / (time.perf_counter() - t)


def batched(map_name: str, steps: int, k: int) -> float:
    envs = BatchedNavEnv(k, EnvConfig(map=map_name), seed=0)
    envs.reset()
    rng = np.random.default_rng(0)
    n = max(1, steps // k)
    t = time.perf_counter()
    for _ in range(n):
        envs.step(rng.uniform(-1, 1, (k, 2)))
    return n * k / (time.perf_counter() - t)


def navground_peer(steps: int) -> str:
    py = os.environ.get("NAVGROUND_PYTHON", "/tmp/ngvenv/bin/python")
    if not Path(py).exists():
        return "skipped: no navground venv (set NAVGROUND_PYTHON to a python with navground_learning)"
    try:
        out = subprocess.run([py, "-c", NAVGROUND_SNIPPET.format(steps=steps)], capture_output=True,
                             text=True, timeout=300, check=True).stdout.strip().splitlines()[-1]
    except (subprocess.SubprocessError, IndexError) as exc:
        return f"skipped: {type(exc).__name__}"
    return (f"{float(out):,.0f} steps/s (navground_learning corridor_with_obstacle example env, "
            f"gymnasium API; a disc sensor, not a 1080-beam LiDAR)")


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", type=int, default=3000)
    p.add_argument("--baseline-steps", type=int, default=300)
    p.add_argument("--k", type=int, default=16)
    p.add_argument("--map", default="env1")
    p.add_argument("--no-peer", action="store_true")
    args = p.parse_args()
    print(f"machine: {machine()}")
    fast = single(args.map, args.steps, "numpy")
    slow = single(args.map, args.baseline_steps, "pymunk")
    print(f"one world, vectorised LiDAR   : {fast:>9,.0f} steps/s  ({args.map}, random actions, augment on)")
    print(f"one world, pymunk per beam    : {slow:>9,.0f} steps/s  (segment_query_first x 1080 beams)")
    print(f"speed-up over per-beam        : {fast / slow:>9.1f} x")
    kb = batched(args.map, args.steps, args.k)
    print(f"batched K={args.k:<3} (one LiDAR call): {kb:>9,.0f} world-steps/s")
    for name in ("env2", "env3", "env4"):
        print(f"one world, vectorised, {name}  : {single(name, args.steps // 2, 'numpy'):>9,.0f} steps/s")
    if not args.no_peer:
        print(f"peer navground               : {navground_peer(args.steps)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
