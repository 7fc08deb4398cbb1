"""The validation suite: seeded start/goal pairs on the training map for model selection.

``best.pt`` must not be chosen on the 8 reported test tasks, or the reported
generalization is flattered by the selection. The suite is drawn in the free
space of the map the run is finally trained on (``env.map``; SAC_PreT's
Env1 too), with the same sampler the training episodes use
(:meth:`World.sample_free`), from a stream derived from ``validation.seed``::

    tasks = validation_tasks(cfg.env, cfg.validation)    # [("env1", Task("val/00", ...)), ...]
    report = evaluate(act, cfg.env, tasks)

Every task is feasible: start and goal are clear of obstacles by the robot
radius plus a margin, their distance is within bounds, and the goal lies in
the start's connected part of the free space (a grid flood fill at the robot
radius, ``common/maps/reachability.py``, so no task is impossible by construction). No task has both its start
and its goal within ``min_test_separation_m`` of a test task's on that map.

The draw fits the map: on a map whose largest free part is small (TurtleBot3's
world is a 4 x 4 m room), ``min_distance_m`` is lowered to ``FIT_SHARE`` of
that part's bounding-box diagonal, and a log line says so; where the draw still
fails, the error names the keys to change.
"""

from __future__ import annotations

import logging
import math
from dataclasses import replace
from functools import lru_cache

import numpy as np

from scenaug.actors.world.scene import World
from scenaug.common.config.sections import EnvConfig, ValidationConfig
from scenaug.common.errors import MapError
from scenaug.common.maps.catalog import load_map
from scenaug.common.maps.spec import MapSpec, Task
from scenaug.common.maps.reachability import Reachability
from scenaug.common.seeding import derive_rng
from scenaug.common.maps.suite_pairs import near_pair

MAX_DRAWS_PER_TASK = 500
"""Start/goal pairs tried per task before the map is declared too cluttered for the bounds."""
FIT_SHARE = 0.35
"""``min_distance_m`` is at most this share of the largest free part's bounding-box diagonal
(Env1's is 10.7 m: 3.7 m, above the default 3 m, so the shipped maps draw as before)."""

log = logging.getLogger(__name__)


def validation_tasks(env_cfg: EnvConfig, val_cfg: ValidationConfig) -> list[tuple[str, Task]]:
    """The suite as (map name, task) pairs, the form :func:`evaluate` takes.

    Deterministic in (``env.map``, ``validation``, ``env.robot_radius_m``);
    cached, since the serial trainer and the evaluator ask once per run but
    tests ask often.
    """
    return list(_suite(env_cfg.map, env_cfg.robot_radius_m, val_cfg))


@lru_cache(maxsize=8)
def _suite(map_name: str, radius_m: float, val_cfg: ValidationConfig) -> tuple[tuple[str, Task], ...]:
    spec = load_map(map_name, radius_m)
    world = World(spec, EnvConfig(map=map_name, robot_radius_m=radius_m))
    reach = Reachability(spec, radius_m)
    rng = derive_rng(val_cfg.seed, "validation", spec.name)
    clear = radius_m + val_cfg.clearance_margin_m
    extent = largest_part_extent(reach)
    fitted = min(val_cfg.min_distance_m, FIT_SHARE * extent)
    if fitted < val_cfg.min_distance_m:
        log.info(
            "validation: map %s: its largest free part spans %.1f m, so validation tasks are drawn at least "
            "%.2f m apart (validation.min_distance_m=%g; set it to choose)",
            spec.name, extent, fitted, val_cfg.min_distance_m,
        )
        val_cfg = replace(val_cfg, min_distance_m=fitted, max_distance_m=max(fitted, val_cfg.max_distance_m))
    tasks: list[Task] = []
    for i in range(val_cfg.tasks):
        tasks.append(_draw_task(f"val/{i:02d}", world, reach, rng, clear, val_cfg))
    return tuple((map_name, t) for t in tasks)


def _draw_task(
    name: str, world: World, reach: Reachability, rng: np.random.Generator, clear: float, val_cfg: ValidationConfig
) -> Task:
    """One feasible task, distinct from the map's test tasks (rejection sampling)."""
    for _ in range(MAX_DRAWS_PER_TASK):
        try:
            start = world.sample_free(rng, clear)
            goal = world.sample_free(rng, clear, avoid=start, min_avoid_dist=val_cfg.min_distance_m)
        except MapError as exc:
            raise MapError(
                f"{exc} (drawing validation task {name}: lower validation.min_distance_m, now "
                f"{val_cfg.min_distance_m:g} m, or validation.clearance_margin_m, now {val_cfg.clearance_margin_m:g} m)"
            ) from None
        yaw = float(rng.uniform(-math.pi, math.pi))  # drawn every try: one stream, whatever is rejected
        if math.dist(start, goal) > val_cfg.max_distance_m or not reach.connected(start, goal):
            continue
        task = Task(name, start, yaw, goal)
        if not near_test_task(task, world.spec, val_cfg.min_test_separation_m):
            return task
    raise MapError(
        f"map {world.spec.name}: no validation task with start-goal distance in "
        f"[{val_cfg.min_distance_m:g}, {val_cfg.max_distance_m:g}] m found in {MAX_DRAWS_PER_TASK} draws "
        f"(validation.min_distance_m, validation.max_distance_m)"
    )


def largest_part_extent(reach: Reachability) -> float:
    """Diagonal (m) of the bounding box of the largest connected part of the free space."""
    labels = reach.labels
    if labels.max() < 0:
        return 0.0
    sizes = np.bincount(labels[labels >= 0].ravel())
    ii, jj = np.nonzero(labels == int(np.argmax(sizes)))
    cell = reach.grid.cell_m
    return float(math.hypot((ii.max() - ii.min() + 1) * cell, (jj.max() - jj.min() + 1) * cell))


def near_test_task(task: Task, spec: MapSpec, within_m: float) -> bool:
    """Whether ``task`` repeats one of the map's test tasks: both its start and
    its goal within ``within_m`` of that task's (either way round)."""
    return any(near_pair(task, test, within_m) for test in spec.tasks)
