"""Env steps/s on generated worlds against the hand-made maps (the generator keeps
obstacle counts so that the exact LiDAR's cost stays near Env1's and Env2's).

    .venv/bin/python bench/mapgen.py [--rounds 5] [--steps 400]

For each scene (env1, env2 and, per family, the shipped world with the most
edges) a ``NavEnv`` takes random actions with resets where episodes end.
Other processes share the machine, so scenes run interleaved in rounds and
the median round is reported. Not a test: nothing asserts on speed.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from machine import machine_line  # noqa: E402  (bench/ is on sys.path)
from scenaug.actors.world.env import NavEnv
from scenaug.common.config.sections import EnvConfig
from scenaug.common.maps.generator.worlds import FAMILIES, shipped, world_name
from scenaug.common.maps.catalog import load_map


def heaviest(family: str) -> str:
    """The shipped world of ``family`` with the most edges (walls included)."""
    refs = [f"generated/{world_name(f, s)}.json" for f, s in shipped() if f == family]
    return max(refs, key=lambda r: sum(len(p) for p in load_map(r).obstacles))


def steps_per_s(env: NavEnv, rng: np.random.Generator, steps: int) -> float:
    start = time.perf_counter()
    for a in rng.uniform(-1, 1, (steps, 2)).astype(np.float32):
        _, _, te, tr, _ = env.step(a)
        if te or tr:
            env.reset()
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=400)
    args = parser.parse_args()
    scenes = {"env1": "env1", "env2": "env2", **{f: heaviest(f) for f in FAMILIES}}
    envs = {name: NavEnv(EnvConfig(map=ref), augment=False) for name, ref in scenes.items()}
    rngs = {name: np.random.default_rng(0) for name in scenes}
    for env in envs.values():
        env.reset(seed=0)
    rates: dict[str, list[float]] = {name: [] for name in scenes}
    for k in range(args.rounds):
        order = list(scenes)[k % len(scenes):] + list(scenes)[: k % len(scenes)]
        for name in order:
            rates[name].append(steps_per_s(envs[name], rngs[name], args.steps))
    print(machine_line("pymunk", "numpy"))
    for name, ref in scenes.items():
        edges = sum(len(p) for p in load_map(ref).obstacles) + 4
        print(f"{name:<9} {ref:<32} {edges:>4} edges  {statistics.median(rates[name]):8.0f} steps/s (median of {args.rounds})")


if __name__ == "__main__":
    main()
