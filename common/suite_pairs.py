"""Seeded start/goal pairs for an evaluation suite on one map.

A pair says something about navigation when its goal is not in plain sight:
a straight drive would be a test of the controller, not of the policy's
judgement. So most pairs are drawn with the straight line *blocked*: it
crosses an obstacle (:func:`~scenaug.common.planning.line_of_sight`), so the
robot must go round; their straight distances
are spread evenly from ``min_distance_m`` to ``max_distance_m`` (pair i draws
its distance in the i-th of n equal bands), and every start and goal is
clear of obstacles by the robot radius plus ``margin_m``::

    rng = derive_rng(seed, "suite", "env2-50")
    tasks = draw_pairs(load_map("env2"), 50, rng, prefix="env2-50")   # [Task("env2-50/00", ...), ...]

Pair i must be blocked unless i % 5 == 2 (those may be either), so at least
80% are blocked. Coordinates are rounded to the millimetre and yaw to 0.1°
before they are checked, so that the stored file holds exactly what was
checked. Pure numpy (and the planner): no physics world.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from scenaug.common.errors import MapError
from scenaug.common.maps import ROBOT_RADIUS_M, MapSpec, Point, Task
from scenaug.common.planning import line_of_sight, shortest_path_length

MAX_DRAWS_PER_PAIR = 20000
"""Draws tried for one pair before the map is declared unable to hold it."""
FREE_EVERY = 5
"""Pair i may have a clear straight line when i % FREE_EVERY == FREE_EVERY // 2."""


def near_pair(a: Task, b: Task, within_m: float) -> bool:
    """Whether ``a`` repeats ``b``: both its start and its goal within ``within_m`` of b's, either way round."""
    same = math.dist(a.start_xy, b.start_xy) < within_m and math.dist(a.goal_xy, b.goal_xy) < within_m
    swapped = math.dist(a.start_xy, b.goal_xy) < within_m and math.dist(a.goal_xy, b.start_xy) < within_m
    return same or swapped


def draw_pairs(
    spec: MapSpec,
    n: int,
    rng: np.random.Generator,
    prefix: str,
    robot_radius_m: float = ROBOT_RADIUS_M,
    margin_m: float = 0.1,
    min_distance_m: float = 1.5,
    max_distance_m: float | None = None,
    avoid: Sequence[Task] = (),
    avoid_within_m: float = 0.5,
) -> list[Task]:
    """``n`` solvable tasks named ``prefix/00`` ...; see the module docstring.

    ``max_distance_m`` defaults to 0.7 of the map's diagonal. No task repeats one of
    ``avoid`` (or the map's own tasks) within ``avoid_within_m``, nor an earlier pair."""
    w, h = spec.size
    hi = 0.7 * math.hypot(w, h) if max_distance_m is None else max_distance_m
    if not 0 < min_distance_m < hi:
        raise MapError(f"map {spec.name}: need 0 < min_distance_m < max_distance_m, got {min_distance_m}, {hi}")
    taken: list[Task] = [*avoid, *spec.tasks]
    tasks: list[Task] = []
    for i in range(n):
        band = (min_distance_m + (hi - min_distance_m) * i / n, min_distance_m + (hi - min_distance_m) * (i + 1) / n)
        must_block = i % FREE_EVERY != FREE_EVERY // 2
        name = f"{prefix}/{i:02d}" if n <= 100 else f"{prefix}/{i:03d}"
        task = _draw(spec, rng, name, band, must_block, robot_radius_m + margin_m, robot_radius_m, taken, avoid_within_m)
        tasks.append(task)
        taken.append(task)
    return tasks


def _draw(
    spec: MapSpec,
    rng: np.random.Generator,
    name: str,
    band: tuple[float, float],
    must_block: bool,
    clear_m: float,
    radius_m: float,
    taken: Sequence[Task],
    within_m: float,
) -> Task:
    """One pair by rejection: start uniform in the bounds, goal at a distance drawn in ``band``
    in a uniform direction; all four random numbers are drawn on every try (one stream)."""
    xmin, ymin, xmax, ymax = spec.bounds
    for _ in range(MAX_DRAWS_PER_PAIR):
        sx, sy = rng.uniform(xmin, xmax), rng.uniform(ymin, ymax)
        dist, angle = rng.uniform(*band), rng.uniform(-math.pi, math.pi)
        yaw_deg = round(float(rng.uniform(-180.0, 180.0)), 1)
        start: Point = (round(float(sx), 3), round(float(sy), 3))
        goal: Point = (round(float(sx + dist * math.cos(angle)), 3), round(float(sy + dist * math.sin(angle)), 3))
        if not (xmin < goal[0] < xmax and ymin < goal[1] < ymax):
            continue
        if float(spec.clearance(np.array([start, goal])).min()) <= clear_m:
            continue
        task = Task(name, start, math.radians(yaw_deg), goal)
        if any(near_pair(task, other, within_m) for other in taken):
            continue
        if must_block and line_of_sight(spec, start, goal):
            continue
        if shortest_path_length(spec, start, goal, radius_m) is None:
            continue
        return task
    raise MapError(
        f"map {spec.name}: no pair for {name} with distance in [{band[0]:.2f}, {band[1]:.2f}] m "
        f"found in {MAX_DRAWS_PER_PAIR} draws"
    )
