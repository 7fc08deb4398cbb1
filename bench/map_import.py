"""Importing a ROS map, and the env on it: the office floor of the tests' data.

    .venv/bin/python bench/map_import.py [--rounds 5] [--round-s 1.0] [--imports 3] [--jagged P]
    .venv/bin/python bench/map_import.py --public      # the public maps' import table, then exit

The map is ``tests/common/data/office.yaml`` (20 x 20 m at 5 cm, 400 x 400
cells: rooms, corridors, 1 m doors, desks, pillars, specks; written by
``make_office_map.py`` beside it). Printed, after the machine line:

* import: seconds for ``import_map`` with the default options, as
  ``env.map=office.yaml`` converts it (read, classify, rectangles, walls, 20
  seeded tasks with their optimal lengths; the planner's cache cleared before
  each, so every import is cold), wall and CPU, median of ``--imports``; and
  the wall time of the whole ``scenaug maps import`` command (a fresh
  interpreter: module loading included);
* geometry: rectangles, wall segments (the union's boundary) and the edges the
  rectangles alone would give the LiDAR (4 per rectangle);
* env steps/s (``NavEnv``, 1080-beam LiDAR, random actions, resets at episode
  ends) on the office map, on the office map with the LiDAR cast against every
  rectangle edge instead of the walls, and on env1, the baseline; interleaved
  rounds, medians, and each one's ratio to env1.

``--jagged P`` also imports the office with SLAM-like ragged walls (each
free cell touching an obstacle turned occupied with probability P, seeded):
the rectangle count and the import time it costs (minutes at P = 0.3; the
planner's visibility graph over thousands of small rectangles dominates).

``--public`` prints the import table of the public ROS maps vendored in
``tests/common/data/`` (TurtleBot3's ``map.yaml``, nav2's ``tb3_sandbox``,
``depot``, ``warehouse`` and ``map_circular``) and of a 4000 x 4000 image at
5 cm holding one 8 x 6 m room in unknown space: each imported with the default
options (20 tasks) in a fresh interpreter, its wall seconds and peak RSS
(``VmHWM``, the process image's own peak: ``ru_maxrss`` carries a
larger parent's peak across exec), as a Markdown table.

Not a test: nothing asserts on speed.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from env import env_stepper, nav_env  # noqa: E402  (bench/ is on sys.path)
from machine import machine_line  # noqa: E402
from scenaug.actors.world.env import NavEnv
from scenaug.actors.world.lidar import Lidar
from scenaug.common.maps import planning
from scenaug.common.maps.ros_import import ImportOptions, import_map
from scenaug.common.maps.catalog import load_map
from scenaug.common.maps.occupancy import UNKNOWN, read_map_yaml

DATA = Path(__file__).resolve().parents[1] / "tests" / "common" / "data"
OFFICE = DATA / "office.yaml"
PUBLIC = [("TurtleBot3 `map.yaml`", DATA / "turtlebot3" / "map.yaml"), ("nav2 `tb3_sandbox`", DATA / "nav2" / "tb3_sandbox.yaml"),
          ("nav2 `depot` (trinary)", DATA / "nav2" / "depot.yaml"), ("nav2 `warehouse` (0.03 m)", DATA / "nav2" / "warehouse.yaml"),
          ("nav2 `map_circular`", DATA / "nav2" / "map_circular.yaml")]
MEASURE = """
import json, sys, time
from pathlib import Path
from scenaug.common.errors import MapError
from scenaug.common.maps.ros_import import ImportOptions, import_map
t0 = time.perf_counter()
try:
    data = import_map(Path(sys.argv[1]), ImportOptions())
    n = len(data['obstacles'])
    result = f"imports: {n} rectangle{'s' if n != 1 else ''}, {len(data['tasks'])} tasks"
except MapError as exc:
    result = f"fails: {exc}"
print(json.dumps({"s": time.perf_counter() - t0, "mb": int(next(l for l in open("/proc/self/status") if l.startswith("VmHWM:")).split()[1]) / 1024, "result": result}))
"""


def public_table(scratch: Path) -> None:
    """The ``--public`` table (module docstring), one fresh interpreter per map."""
    from PIL import Image

    px = np.full((4000, 4000), 205, dtype=np.uint8)
    px[1940:2060, 1920:2080] = 0
    px[1943:2057, 1923:2077] = 254
    px[1980:2020, 1998:2001] = 0
    Image.fromarray(px).save(scratch / "vast.png")
    (scratch / "vast.yaml").write_text("image: vast.png\nresolution: 0.05\norigin: [-100.0, -100.0, 0.0]\n"
                                       "negate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n")
    print("| map (public repos) | size | import | peak memory | result |")
    print("|---|---|---|---|---|")
    for label, path in [*PUBLIC, ("a 4000² map with an 8×6 m room in unknown space", scratch / "vast.yaml")]:
        grid = read_map_yaml(path)
        h, w = grid.state.shape
        size = f"{w}² px at {grid.resolution_m:g} m" if w == h else f"{w}×{h} px at {grid.resolution_m:g} m"
        done = subprocess.run([sys.executable, "-c", MEASURE, str(path)], capture_output=True, text=True, check=True)
        got = json.loads(done.stdout.strip().splitlines()[-1])
        print(f"| {label} | {size} | {got['s']:.1f} s | {got['mb']:.0f} MB | {got['result']} |", flush=True)


def time_import(n: int) -> tuple[float, float, dict[str, object]]:
    """Median wall and CPU seconds of ``import_map`` on the office map, every run cold: the
    planner's caches cleared (the modules are loaded once before, by a 1-task import)."""
    import_map(OFFICE, ImportOptions(pairs=1))
    walls, cpus, data = [], [], {}
    for _ in range(n):
        planning._graph.cache_clear()
        planning._length.cache_clear()
        t0, c0 = time.perf_counter(), time.process_time()
        data = import_map(OFFICE, ImportOptions(pairs=20))  # the defaults env.map=office.yaml converts with
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    return statistics.median(walls), statistics.median(cpus), data


def time_cli(out_dir: Path) -> float:
    """Wall seconds of the whole ``scenaug maps import`` command: interpreter, imports, conversion, file."""
    t0 = time.perf_counter()
    cmd = [sys.executable, "-m", "scenaug.deploy.cli", "maps", "import", str(OFFICE), "--out", str(out_dir / "office.json")]
    subprocess.run(cmd, check=True, capture_output=True)
    return time.perf_counter() - t0


def time_jagged(p: float, out_dir: Path) -> str:
    """Import the office with ragged walls (see the module docstring); one line of figures."""
    from PIL import Image
    from scipy import ndimage

    grid = read_map_yaml(OFFICE)
    occ = grid.occupied()
    edge = ndimage.binary_dilation(occ) & ~occ
    ragged = occ | (edge & (np.random.default_rng(0).random(occ.shape) < p))
    pixels = np.where(ragged, 0, 254).astype(np.uint8)
    pixels[grid.state == UNKNOWN] = 205
    Image.fromarray(pixels).save(out_dir / "ragged.pgm")
    (out_dir / "ragged.yaml").write_text(OFFICE.read_text().replace("office.pgm", "ragged.pgm"))
    t0, c0 = time.perf_counter(), time.process_time()
    data = import_map(out_dir / "ragged.yaml", ImportOptions(pairs=20))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    return (f"ragged walls (P = {p:g}): {len(data['obstacles'])} rectangles, {len(data['walls'])} wall segments; "
            f"import {wall:.1f} s wall, {cpu:.1f} s CPU")


def rect_edge_env(path: str) -> NavEnv:
    """The env on the office map with the LiDAR over all 4 edges of every rectangle."""
    env = nav_env(path)
    spec = load_map(path)
    bare = type(spec)(spec.name, spec.bounds, spec.obstacles, spec.tasks)  # walls dropped: obstacle edges
    lid = env.world.lidar
    env.world.lidar = Lidar(*bare.segments(), beams=lid.beams, fov_rad=lid.fov_rad, max_range=lid.max_range,
                            no_return=lid.no_return)
    return env


def measure(args: argparse.Namespace) -> dict[str, list[float]]:
    """Print the import and geometry figures; return the env steps/s of each contender per round."""
    seconds, cpu_s, data = time_import(args.imports)
    spec = load_map(OFFICE)  # through env.map's path: converted once into the temp cache
    print(f"import {OFFICE.name} (400 x 400 cells, default options, 20 tasks): {seconds:.2f} s wall, "
          f"{cpu_s:.2f} s CPU (median of {args.imports}, cold); the whole `scenaug maps import` command: "
          f"{time_cli(Path(os.environ['SCENAUG_CACHE'])):.2f} s wall")
    n_rect = len(spec.obstacles)
    print(f"geometry: {n_rect} rectangles, {len(spec.walls)} wall segments (+4 bounds) "
          f"vs {4 * n_rect} rectangle edges; {len(data['tasks'])} tasks")  # type: ignore[arg-type]
    if args.jagged is not None:
        print(time_jagged(args.jagged, Path(os.environ["SCENAUG_CACHE"])))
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
    return rates


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--round-s", type=float, default=1.0)
    ap.add_argument("--imports", type=int, default=3)
    ap.add_argument("--jagged", type=float, default=None, metavar="P", help="also import the office with ragged walls")
    ap.add_argument("--public", action="store_true", help="the public maps' import table, then exit")
    args = ap.parse_args()
    print(machine_line("numpy", "scipy", "pillow", "pymunk"))
    if args.public:
        logging.disable(logging.WARNING)  # map_circular's map_type warning is not a figure
        with tempfile.TemporaryDirectory(prefix="scenaug-bench-public-") as scratch:
            public_table(Path(scratch))
        return 0
    with tempfile.TemporaryDirectory(prefix="scenaug-bench-maps-") as scratch:
        os.environ["SCENAUG_CACHE"] = scratch  # env.map=office.yaml converts into it, and it goes at the end
        rates = measure(args)
    base = statistics.median(rates["env1 (baseline)"])
    print(f"env steps/s, 1080 beams, median of {args.rounds} rounds of {args.round_s:g} s:")
    for name, vals in rates.items():
        med = statistics.median(vals)
        print(f"  {name:<26} {med:8.0f} steps/s   x{med / base:.2f} of env1")
    return 0


if __name__ == "__main__":
    np.seterr(all="ignore")
    sys.exit(main())
