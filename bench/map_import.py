"""Importing a ROS map, and the env on it: the office floor of the tests' data.

    .venv/bin/python bench/map_import.py [--rounds 5] [--round-s 1.0] [--imports 3]

The map is ``tests/common/data/office.yaml`` (20 x 20 m at 5 cm, 400 x 400
cells: rooms, corridors, 1 m doors, desks, pillars, specks; written by
``make_office_map.py`` beside it). Printed, after the machine line:

* import: seconds for ``import_map`` (read, classify, rectangles, walls, 20
  seeded tasks with their optimal lengths; the planner's cache cleared before
  each, so every import is cold), median of ``--imports``;
* geometry: rectangles, wall segments (the union's boundary) and the edges the
  rectangles alone would give the LiDAR (4 per rectangle);
* env steps/s (``NavEnv``, 1080-beam LiDAR, random actions, resets at episode
  ends) on the office map, on the office map with the LiDAR cast against every
  rectangle edge instead of the walls, and on env1, the baseline; interleaved
  rounds, medians, and each one's ratio to env1.

Not a test: nothing asserts on speed.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from env import env_stepper, nav_env  # noqa: E402  (bench/ is on sys.path)
from machine import machine_line  # noqa: E402
from scenaug.actors.lidar import Lidar
from scenaug.common import planning
from scenaug.common.map_import import ImportOptions, import_map
from scenaug.common.maps import load_map

OFFICE = Path(__file__).resolve().parents[1] / "tests" / "common" / "data" / "office.yaml"


def time_import(n: int) -> tuple[float, dict[str, object]]:
    times, data = [], {}
    for _ in range(n):
        planning._graph.cache_clear()
        t0 = time.perf_counter()
        data = import_map(OFFICE, ImportOptions(min_blob_cells=4, pairs=20))
        times.append(time.perf_counter() - t0)
    return statistics.median(times), data


def rect_edge_env(path: str):  # type: ignore[no-untyped-def]
    """The env on the office map with the LiDAR over all 4 edges of every rectangle."""
    env = nav_env(path)
    spec = load_map(path)
    bare = type(spec)(spec.name, spec.bounds, spec.obstacles, spec.tasks)  # walls dropped: obstacle edges
    lid = env.world.lidar
    env.world.lidar = Lidar(*bare.segments(), beams=lid.beams, fov_rad=lid.fov_rad, max_range=lid.max_range,
                            no_return=lid.no_return)
    return env


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--round-s", type=float, default=1.0)
    ap.add_argument("--imports", type=int, default=3)
    args = ap.parse_args()
    print(machine_line("numpy", "scipy", "pillow", "pymunk"))
    os.environ["SCENAUG_CACHE"] = tempfile.mkdtemp(prefix="scenaug-bench-maps-")
    seconds, data = time_import(args.imports)
    spec = load_map(OFFICE)  # through env.map's path: converted once into the temp cache
    print(f"import {OFFICE.name} (400 x 400 cells, --min-blob 4, 20 tasks): {seconds:.2f} s (median of {args.imports}, cold)")
    n_rect = len(spec.obstacles)
    print(f"geometry: {n_rect} rectangles, {len(spec.walls)} wall segments (+4 bounds) "
          f"vs {4 * n_rect} rectangle edges; {len(data['tasks'])} tasks")  # type: ignore[arg-type]
    steppers = {
        "env1 (baseline)": env_stepper(nav_env("env1")),
        "office, walls": env_stepper(nav_env(str(OFFICE))),
        "office, rectangle edges": env_stepper(rect_edge_env(str(OFFICE))),
    }
    rates: dict[str, list[float]] = {k: [] for k in steppers}
    for r in range(args.rounds):
        names = list(steppers)
        for name in names[r % len(names) :] + names[: r % len(names)]:
            n, t0 = 0, time.perf_counter()
            while time.perf_counter() - t0 < args.round_s:
                steppers[name](50)
                n += 50
            rates[name].append(n / (time.perf_counter() - t0))
    base = statistics.median(rates["env1 (baseline)"])
    print(f"env steps/s, 1080 beams, median of {args.rounds} rounds of {args.round_s:g} s:")
    for name, vals in rates.items():
        med = statistics.median(vals)
        print(f"  {name:<26} {med:8.0f} steps/s   x{med / base:.2f} of env1")
    return 0


if __name__ == "__main__":
    np.seterr(all="ignore")
    sys.exit(main())
