"""The five map families of the generator, each stressing one failure mode.

The policy under test sees 30 min-pooled LiDAR sectors over 270° (5 m range),
the goal's distance (clipped at 10 m) and angle, and was trained on Env1
(8 x 8 m, 9 convex obstacles, about 9 % of its area) with goals drawn inside
an 8 m window around the robot, so within about 5.7 m. Each family moves one
thing away from that training distribution:

* ``clutter``: many convex obstacles (boxes, discs, polygons), 16 to 20 % of
  the room's area against Env1's 9 %, 0.3 m or more apart (bounding discs).
  Nearly every sector reads short, many gaps are under a robot diameter, and the straight line to the goal is usually
  blocked several times: it stresses close-range obstacle avoidance, where a
  policy that learned Env1's open lanes cuts corners.
* ``corridor``: one long corridor (8 or more cells of 1.3 to 1.8 m, at least
  3 turns, a route of 12 to 28 m) between thin walls, with no branch. The goal
  angle points through walls most of the way, so a policy must follow the
  walls away from the goal; side sectors read under 1 m for the whole episode.
* ``maze``: a grid maze (randomised depth-first search, a few extra openings
  for loops) with cells of 1.1 to 1.5 m, about 3 robot diameters. Branches and
  dead ends: going where the goal angle points is often wrong, which a greedy
  goal-seeking policy cannot undo.
* ``open-far``: a large room (13 to 17 by 11 to 15 m) with 4 to 8 sparse
  obstacles and a goal more than 10 m away. The goal distance is beyond every
  training distance and at the observation's clip, and most sectors read the
  5 m maximum: the far-goal stall of SR.
* ``narrow``: 1 to 3 dividing walls across the room, each with one gap of 1.0
  to 1.25 m (2.5 to 3.1 robot diameters), as a door (0.15 m thick) or a channel
  (up to 1.2 m long); start and goal lie on opposite sides, so every route
  passes every gap. Elsewhere passages are wider than 1.1 m. It stresses
  threading a gap the LiDAR sectors barely resolve (a 1 m gap at 3 m spans
  about 2 of the 9°-wide sectors).

Every builder takes a numpy Generator and returns a :class:`Draft`, or None
when the draw failed a constructive condition (the caller redraws):

    draft = FAMILIES["maze"](derive_rng(seed, "mapgen", "maze", attempt))
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from scenaug.common.maps.generator.shapes import (
    Cell,
    Edge,
    Obstacle,
    ShapeRange,
    edge,
    grid_walls,
    internal_edges,
    neighbours,
    r4,
    rect,
    scatter,
)

Point = tuple[float, float]
WALL_M = 0.1
"""Thickness of corridor and maze walls."""
MAX_ROUTE_M = 28.0
"""Longest grid route of a corridor or maze task: the 800-step cap at 0.1 m/step allows 80 m."""


@dataclass(frozen=True)
class Draft:
    """A generated world before it gets its name: the map file's pieces."""

    bounds: tuple[float, float, float, float]
    obstacles: list[Obstacle]
    start: Point
    yaw_deg: float
    goal: Point
    description: str


def _room(rng: np.random.Generator, lo: float, hi: float) -> float:
    """A room side in [lo, hi] m, on a 0.5 m step."""
    return float(np.round(rng.uniform(lo, hi) * 2) / 2)


def _yaw(rng: np.random.Generator) -> float:
    return float(rng.integers(-180, 180))


def _pair(
    rng: np.random.Generator, size: Point, inset: float, min_m: float, max_m: float, tries: int = 200
) -> tuple[Point, Point] | None:
    """A start and a goal ``inset`` inside the room, min_m <= |goal - start| <= max_m."""
    w, h = size
    for _ in range(tries):
        s = (r4(rng.uniform(inset, w - inset)), r4(rng.uniform(inset, h - inset)))
        g = (r4(rng.uniform(inset, w - inset)), r4(rng.uniform(inset, h - inset)))
        if min_m <= math.dist(s, g) <= max_m:
            return s, g
    return None


def clutter(rng: np.random.Generator) -> Draft | None:
    w, h = _room(rng, 8, 10), _room(rng, 8, 10)
    pair = _pair(rng, (w, h), 0.5, 0.55 * math.hypot(w, h), 9.5)
    if pair is None:
        return None
    start, goal = pair
    share = float(rng.uniform(0.16, 0.2))
    keep_out = [(start[0], start[1], 0.5), (goal[0], goal[1], 0.5)]
    placed = scatter(rng, (0, 0, w, h), ShapeRange(0.3, 0.7), keep_out, 0.3, share * w * h, 40, tries=1500)
    area = sum(p.area_m2 for p in placed)
    if area < 0.155 * w * h:
        return None
    desc = f"clutter: {len(placed)} convex obstacles covering {100 * area / (w * h):.0f} % of a {w:g} x {h:g} m room"
    return Draft((0, 0, w, h), [p.obstacle for p in placed], start, _yaw(rng), goal, desc)


def open_far(rng: np.random.Generator) -> Draft | None:
    w, h = _room(rng, 13, 17), _room(rng, 11, 15)
    pair = _pair(rng, (w, h), 0.8, 10.5, 15.0)
    if pair is None:
        return None
    start, goal = pair
    count = int(rng.integers(4, 9))
    keep_out = [(start[0], start[1], 0.8), (goal[0], goal[1], 0.8)]
    placed = scatter(rng, (0, 0, w, h), ShapeRange(0.3, 0.8), keep_out, 1.0, math.inf, count)
    dist = math.dist(start, goal)
    desc = f"open-far: {len(placed)} sparse obstacles in a {w:g} x {h:g} m room, goal {dist:.1f} m from the start"
    return Draft((0, 0, w, h), [p.obstacle for p in placed], start, _yaw(rng), goal, desc)


def narrow(rng: np.random.Generator) -> Draft | None:
    walls = int(rng.integers(1, 4))
    chambers = [float(np.round(rng.uniform(2.2, 3.4), 2)) for _ in range(walls + 1)]
    thick = [float(np.round(rng.choice([0.15, rng.uniform(0.3, 1.2)]), 2)) for _ in range(walls)]
    h = _room(rng, 6, 9)
    obstacles: list[Obstacle] = []
    gaps: list[float] = []
    x = chambers[0]
    for k in range(walls):
        gap = float(np.round(rng.uniform(1.0, 1.25), 3))
        bottom = float(np.round(rng.uniform(0.5, h - 0.5 - gap), 3))  # the gap is [bottom, bottom + gap]
        top = bottom + gap
        cx = x + thick[k] / 2
        obstacles += [rect(cx, bottom / 2, thick[k], bottom), rect(cx, (top + h) / 2, thick[k], h - top)]
        gaps.append(gap)
        x += thick[k] + chambers[k + 1]
    w = r4(x)
    first, last = chambers[0], chambers[-1]
    start = (r4(rng.uniform(0.6, first - 0.6)), r4(rng.uniform(0.6, h - 0.6)))
    goal = (r4(rng.uniform(w - last + 0.6, w - 0.6)), r4(rng.uniform(0.6, h - 0.6)))
    # Chamber obstacles keep a 1.1 m gap to everything, so only the doors are narrower.
    x0 = 0.0
    for k, width in enumerate(chambers):
        keep_out = [(start[0], start[1], 1.3), (goal[0], goal[1], 1.3)]
        placed = scatter(rng, (x0, 0, x0 + width, h), ShapeRange(0.2, 0.45), keep_out, 1.1, math.inf, 2, tries=20)
        obstacles += [p.obstacle for p in placed]
        x0 += width + (thick[k] if k < walls else 0.0)
    doors = ", ".join(f"{g:.2f}" for g in gaps)
    desc = f"narrow: {walls} dividing wall(s) with gaps of {doors} m across a {w:g} x {h:g} m room"
    return Draft((0, 0, w, h), obstacles, start, _yaw(rng), goal, desc)


def _tree(rng: np.random.Generator, size: tuple[int, int], root: Cell, straight_p: float) -> set[Edge]:
    """A random spanning tree by depth-first search: the open edges of a perfect maze.

    From the cell on top of the stack, step to a random unvisited neighbour;
    with probability ``straight_p`` keep the last direction when it is free
    (long straight runs). Pop when no neighbour is unvisited."""
    visited = {root}
    stack: list[tuple[Cell, Cell | None]] = [(root, None)]  # (cell, cell it was entered from)
    tree: set[Edge] = set()
    while stack:
        cell, came = stack[-1]
        free = [n for n in neighbours(cell, size) if n not in visited]
        if not free:
            stack.pop()
            continue
        ahead = None if came is None else (2 * cell[0] - came[0], 2 * cell[1] - came[1])
        if ahead in free and rng.random() < straight_p:
            nxt = ahead
        else:
            nxt = free[int(rng.integers(len(free)))]
        visited.add(nxt)
        tree.add(edge(cell, nxt))
        stack.append((nxt, cell))
    return tree


def _bfs(open_edges: set[Edge], size: tuple[int, int], root: Cell) -> dict[Cell, Cell | None]:
    """Parent of each cell reachable from ``root`` over ``open_edges`` (root -> None)."""
    parent: dict[Cell, Cell | None] = {root: None}
    queue = deque([root])
    while queue:
        cell = queue.popleft()
        for n in neighbours(cell, size):
            if n not in parent and edge(cell, n) in open_edges:
                parent[n] = cell
                queue.append(n)
    return parent


def _route(parent: dict[Cell, Cell | None], to: Cell) -> list[Cell]:
    out: list[Cell] = []
    cell: Cell | None = to
    while cell is not None:
        out.append(cell)
        cell = parent[cell]
    return out[::-1]


def _centre(cell: Cell, cell_m: float) -> Point:
    return r4((cell[0] + 0.5) * cell_m), r4((cell[1] + 0.5) * cell_m)


def _turns(route: list[Cell]) -> int:
    steps = [(b[0] - a[0], b[1] - a[1]) for a, b in zip(route, route[1:])]
    return sum(s != t for s, t in zip(steps, steps[1:]))


def corridor(rng: np.random.Generator) -> Draft | None:
    size = (int(rng.integers(5, 8)), int(rng.integers(5, 8)))
    cell_m = float(np.round(rng.uniform(1.3, 1.8), 2))
    root = (int(rng.integers(size[0])), int(rng.integers(size[1])))
    tree = _tree(rng, size, root, straight_p=0.7)
    end_a = list(_bfs(tree, size, root))[-1]  # BFS order: the last cell is a farthest one
    parent = _bfs(tree, size, end_a)
    route = _route(parent, list(parent)[-1])[: int(MAX_ROUTE_M / cell_m)]
    if len(route) < 8 or _turns(route) < 3:
        return None
    on_route = set(route)
    open_edges = {edge(a, b) for a, b in zip(route, route[1:])}
    closed = [
        e for e in internal_edges(size) if (e[0] in on_route or e[1] in on_route) and e not in open_edges
    ]
    walls = grid_walls(closed, cell_m, WALL_M, size)
    w, h = r4(size[0] * cell_m), r4(size[1] * cell_m)
    desc = (
        f"corridor: one {len(route)}-cell corridor of {cell_m - WALL_M:.2f} m with {_turns(route)} turns "
        f"in a {w:g} x {h:g} m grid"
    )
    start, goal = _centre(route[0], cell_m), _centre(route[-1], cell_m)
    return Draft((0, 0, w, h), walls, start, _yaw(rng), goal, desc)


def maze(rng: np.random.Generator) -> Draft | None:
    size = (int(rng.integers(5, 8)), int(rng.integers(5, 8)))
    cell_m = float(np.round(rng.uniform(1.1, 1.5), 2))
    root = (int(rng.integers(size[0])), int(rng.integers(size[1])))
    open_edges = _tree(rng, size, root, straight_p=0.0)
    for e in internal_edges(size):  # a few loops: more than one way, still mostly dead ends
        if e not in open_edges and rng.random() < 0.08:
            open_edges.add(e)
    parent = _bfs(open_edges, size, root)
    reach = [c for c in parent if len(_route(parent, c)) * cell_m <= MAX_ROUTE_M]
    goal_cell = reach[-1]
    route = _route(parent, goal_cell)
    if len(route) < 7:
        return None
    closed = [e for e in internal_edges(size) if e not in open_edges]
    walls = grid_walls(closed, cell_m, WALL_M, size)
    w, h = r4(size[0] * cell_m), r4(size[1] * cell_m)
    desc = (
        f"maze: {size[0]} x {size[1]} cells of {cell_m:g} m, the goal {len(route) - 1} cells from the start "
        "along the shortest route"
    )
    return Draft((0, 0, w, h), walls, _centre(root, cell_m), _yaw(rng), _centre(goal_cell, cell_m), desc)


FAMILIES: dict[str, Callable[[np.random.Generator], Draft | None]] = {
    "clutter": clutter,
    "corridor": corridor,
    "maze": maze,
    "open-far": open_far,
    "narrow": narrow,
}
"""Family name -> builder, in the order the shipped suite lists them."""
