"""A seeded procedural map generator, and the held-out ``generated-100`` suite.

Five families (``common/maps/generator/families.py`` says what each one stresses and
why) give maps in the map-file format of ``common/maps/catalog.py``, one start/goal
task each. A world is a pure function of (family, seed): attempt k = 0, 1, ...
draws from ``derive_rng(seed, "mapgen", family, k)`` until the draw passes
:func:`world_problem`, so a rejected draw is redrawn the same way every time.

    >>> data = generate("maze", 3)
    >>> data["name"], len(data["tasks"])
    ('maze-003', 1)
    >>> map_text(generate("maze", 3)) == map_text(data)
    True
    >>> spec = parse_map(data, "maze-003")
    >>> straight_line_blocked(spec, spec.tasks[0].start_xy, spec.tasks[0].goal_xy)
    True

A world is accepted when its task is clear of obstacles by the robot radius
plus a margin, the goal is reachable at the full robot size (a flood fill,
``common/maps/reachability.py``; and a finite :func:`planner_length_m` where the
planner exists), and the family's defining property holds, measured on the
map (:func:`family_problem`). The shipped worlds are seeds 0..19 of each
family, in ``common/maps/generated/<family>-<nnn>.json``; ``scenaug maps
rebuild`` rewrites them and the suite file (``common/maps/generator/held_out.py``).
"""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from scenaug.common.errors import MapError
from scenaug.common.maps.generator.families import FAMILIES as BUILDERS
from scenaug.common.maps.generator.families import Draft
from scenaug.common.maps.planning import shortest_path_length
from scenaug.common.maps.spec import ROBOT_RADIUS_M, MapSpec, Point, Task, map_text, parse_map
from scenaug.common.maps.reachability import ClearanceGrid, bottleneck_clearance, solvable
from scenaug.common.seeding import derive_rng

FAMILIES = tuple(BUILDERS)
"""clutter, corridor, maze, open-far, narrow."""
WORLDS_PER_FAMILY = 20
"""Shipped worlds per family: seeds 0..19."""
MAX_ATTEMPTS = 200
"""Draws tried per (family, seed) before giving up (the worst shipped seed needs far fewer)."""
TASK_CLEARANCE_M = ROBOT_RADIUS_M + 0.15
"""Start and goal keep this much clearance: a robot placed there can turn on the spot."""
CLUTTER_MIN_SHARE = 0.15
"""Least share of a clutter room's floor under obstacles (Env1: 0.094)."""
OPEN_FAR_MIN_M = 10.0
"""A far goal lies farther than this from the start (the observation's distance clip)."""
NARROW_GAP_M = (1.0, 1.3)
"""The narrowest gap every route must pass, in [lo, hi) m: 2.5 to 3.25 robot diameters."""
NARROW_CELL_M = 0.02
"""Grid of the narrow-gap measurement: a gap is measured to within one cell."""


def generated_dir() -> Path:
    """The shipped generated maps' folder, ``common/maps/generated``."""
    return Path(str(resources.files("scenaug.common") / "maps" / "generated"))


def world_name(family: str, seed: int) -> str:
    return f"{family}-{seed:03d}"


def shipped() -> list[tuple[str, int]]:
    """(family, seed) of every shipped world, in suite order."""
    return [(family, seed) for family in FAMILIES for seed in range(WORLDS_PER_FAMILY)]


def generate(family: str, seed: int) -> dict[str, Any]:
    """The map file (as a dict) of world ``seed`` of ``family``; deterministic."""
    if family not in BUILDERS:
        raise MapError(f"unknown map family {family!r}; known families: {', '.join(FAMILIES)}")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise MapError(f"map seed must be an int >= 0, got {seed!r}")
    problems: list[str] = []
    for attempt in range(MAX_ATTEMPTS):
        draft = BUILDERS[family](derive_rng(seed, "mapgen", family, attempt))
        if draft is None:
            continue
        data = _map_dict(world_name(family, seed), draft)
        problem = world_problem(family, data)
        if not problem:
            return data
        problems.append(problem)
    last = f"; last rejection: {problems[-1]}" if problems else ""
    raise MapError(f"map family {family}, seed {seed}: no acceptable world in {MAX_ATTEMPTS} draws{last}")


def _map_dict(name: str, draft: Draft) -> dict[str, Any]:
    task = {"name": "task1", "start": list(draft.start), "yaw_deg": draft.yaw_deg, "goal": list(draft.goal)}
    return {
        "name": name,
        "description": f"generated {draft.description}",
        "bounds": list(draft.bounds),
        "obstacles": draft.obstacles,
        "tasks": [task],
    }


def world_problem(family: str, data: dict[str, Any]) -> str:
    """Why a generated world is rejected ("" when it is accepted)."""
    try:
        spec = parse_map(data, str(data.get("name")), ROBOT_RADIUS_M)
    except MapError as exc:
        return str(exc)
    for task in spec.tasks:
        gaps = spec.clearance(np.array([task.start_xy, task.goal_xy]))
        if float(gaps.min()) <= TASK_CLEARANCE_M:
            return f"{task.name}: start or goal within {TASK_CLEARANCE_M} m of an obstacle"
        if not solvable(spec, task.start_xy, task.goal_xy, ROBOT_RADIUS_M):
            return f"{task.name}: the goal is not reachable at radius {ROBOT_RADIUS_M} m (flood fill)"
        if planner_length_m(spec, task) is None:
            return f"{task.name}: the planner finds no path at radius {ROBOT_RADIUS_M} m"
    return family_problem(family, spec)


def planner_length_m(spec: MapSpec, task: Task, radius_m: float = ROBOT_RADIUS_M) -> float | None:
    """The shortest collision-free route from the task's start to its goal, in m (None: none).

    The one place the generator meets the planner: it calls
    ``scenaug.common.maps.planning.shortest_path_length(spec, start, goal, radius_m)``
    (a visibility graph over the map inflated by the robot radius)."""
    length = shortest_path_length(spec, task.start_xy, task.goal_xy, radius_m)
    return None if length is None else float(length)


# ------------------------------------------------------- family properties


def family_problem(family: str, spec: MapSpec) -> str:
    """Why ``spec`` lacks its family's defining property ("" when it has it), measured on the map."""
    task = spec.tasks[0]
    if family == "clutter":
        share = obstacle_share(spec)
        return "" if share >= CLUTTER_MIN_SHARE else f"obstacle share {share:.3f} < {CLUTTER_MIN_SHARE}"
    if family in ("corridor", "maze"):
        blocked = straight_line_blocked(spec, task.start_xy, task.goal_xy)
        return "" if blocked else "the straight line from start to goal is free"
    if family == "open-far":
        dist = math.dist(task.start_xy, task.goal_xy)
        return "" if dist > OPEN_FAR_MIN_M else f"start-goal distance {dist:.2f} m <= {OPEN_FAR_MIN_M} m"
    if family == "narrow":
        gap = narrowest_gap_m(spec, task.start_xy, task.goal_xy)
        lo, hi = NARROW_GAP_M
        return "" if lo - NARROW_CELL_M <= gap < hi else f"narrowest gap {gap:.3f} m outside [{lo}, {hi}) m"
    raise MapError(f"unknown map family {family!r}; known families: {', '.join(FAMILIES)}")


def obstacle_share(spec: MapSpec, cell_m: float = 0.05) -> float:
    """Share of the map's floor inside obstacles: grid cell centres with negative clearance."""
    return float(np.mean(ClearanceGrid(spec, cell_m, cap_m=cell_m).clearance < 0))


def straight_line_blocked(spec: MapSpec, start: Point, goal: Point, radius_m: float = ROBOT_RADIUS_M) -> bool:
    """Whether the robot driving straight from ``start`` to ``goal`` would touch
    something: a point every 1 cm along the segment with clearance <= radius."""
    n = max(2, int(math.dist(start, goal) / 0.01) + 1)
    t = np.linspace(0.0, 1.0, n)[:, None]
    pts = (1 - t) * np.asarray(start) + t * np.asarray(goal)
    return bool(spec.clearance(pts).min() <= radius_m)


def narrowest_gap_m(spec: MapSpec, start: Point, goal: Point) -> float:
    """Width of the narrowest gap on the widest route from ``start`` to ``goal``:
    twice the route's bottleneck clearance (``reachability.bottleneck_clearance``);
    gaps of ``NARROW_GAP_M[1] + 0.2`` or more read that."""
    return 2.0 * bottleneck_clearance(spec, start, goal, NARROW_CELL_M, cap_m=NARROW_GAP_M[1] / 2 + 0.1)


# ---------------------------------------------------------------- files


def write_world(family: str, seed: int, out_dir: Path) -> Path:
    """Generate one world and write it to ``out_dir/<family>-<nnn>.json``."""
    data = generate(family, seed)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{data['name']}.json"
    path.write_text(map_text(data))
    return path
