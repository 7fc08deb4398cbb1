"""The shipped generated worlds and the held-out ``generated-100`` suite, rebuilt from seeds.

``common/maps/generated/<family>-<nnn>.json`` holds worlds 0..19 of each
family (``common/maps/generator/worlds.py``); ``common/maps/suites/generated-100.json`` lists
their tasks, one episode per world, family by family, with each optimal
length from the planner. Both are pure functions of the seeds: a rebuild
rewrites them byte for byte (the tests regenerate and compare)::

    write_shipped_maps(generated_dir())          # the 100 map files
    build_generated_suite(Path("common/maps/suites/generated-100.json"))

The suite goes through ``scenaug.common.maps.eval_suites.write_suite``, the one
builder of every suite file (it computes the optimal lengths with
``scenaug.common.maps.planning.shortest_path_length``).
"""

from __future__ import annotations

from pathlib import Path

from scenaug.common.maps.catalog import load_map
from scenaug.common.maps.spec import ROBOT_RADIUS_M, Task
from scenaug.common.maps.generator.worlds import generated_dir, shipped, world_name, write_world
from scenaug.common.maps.eval_suites import Suite, write_suite

SUITE_NAME = "generated-100"
SUITE_SEED = 0
"""The suite's worlds are seeds SUITE_SEED .. SUITE_SEED + 19 of each family."""
SUITE_DESCRIPTION = (
    "held-out procedural worlds (BARN-style): 20 per family (clutter, corridor, maze, open-far, "
    "narrow), one task each, every one solvable at the full robot size"
)


def write_shipped_maps(out_dir: Path) -> list[Path]:
    """Write every shipped world into ``out_dir`` (``<family>-<nnn>.json``)."""
    return [write_world(family, seed, out_dir) for family, seed in shipped()]


def suite_groups(maps_dir: Path) -> list[tuple[str, str, list[Task]]]:
    """(map ref, family, [task]) per shipped world, in suite order, read from ``maps_dir``.

    The map ref is what the suite file stores, ``generated/<family>-<nnn>.json``
    (relative to ``common/maps/``); task k is named ``generated-100/<kkk>``."""
    groups: list[tuple[str, str, list[Task]]] = []
    for k, (family, seed) in enumerate(shipped()):
        spec = load_map(maps_dir / f"{world_name(family, seed)}.json", ROBOT_RADIUS_M)
        task = spec.tasks[0]
        named = Task(f"{SUITE_NAME}/{k:03d}", task.start_xy, task.start_yaw, task.goal_xy)
        groups.append((f"generated/{world_name(family, seed)}.json", family, [named]))
    return groups


def build_generated_suite(path: Path) -> Suite:
    """Write the ``generated-100`` suite file to ``path`` from the shipped worlds, and
    return it as ``scenaug.common.maps.eval_suites.load_suite`` reads it.

    The suite file refers to the shipped map files, so rebuild those first."""
    groups = suite_groups(generated_dir())
    return write_suite(path, SUITE_NAME, SUITE_DESCRIPTION, SUITE_SEED, groups)

