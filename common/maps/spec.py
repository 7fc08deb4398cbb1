"""A map and its tasks as data: the file format, its parser and the geometry queries on it.

A map is a JSON file: a rectangular boundary (whose sides are walls), convex
obstacle polygons, and fixed evaluation tasks (start pose and goal). Which maps
exist and how one is loaded by name or file is :mod:`scenaug.common.maps.catalog`. Geometry here is pure numpy (no pymunk) so that the evaluator,
learner and CLI can read maps without building a physics world.

File format (all lengths in metres, angles in degrees)::

    {"name": "env1", "description": "...", "bounds": [xmin, ymin, xmax, ymax],
     "obstacles": [
        {"type": "rect", "center": [x, y], "size": [w, h], "angle_deg": 0},
        {"type": "circle", "center": [x, y], "radius": r, "sides": 20},
        {"type": "polygon", "points": [[x, y], ...]}],
     "tasks": [{"name": "task1", "start": [x, y], "yaw_deg": 0, "goal": [x, y]}],
     "walls": [[x0, y0, x1, y1], ...]}

``walls`` (optional; written by ``scenaug maps import``, :mod:`scenaug.common.maps.geometry`) is the
exact boundary of the obstacles' union, free space on each segment's left: the LiDAR and
:meth:`MapSpec.segments` use it in place of every obstacle edge. A task may store its
``optimal_length_m`` (the shortest feasible path, :mod:`scenaug.common.maps.planning`).

Every key outside this format is an error naming the file, the object and
the closest known key (a misspelt ``"angle"`` must not give an unrotated wall),
and every task's start and goal must lie inside the bounds and clear of the
obstacles by more than the robot radius.

A circle is stored as the regular polygon inscribed in it (``sides`` vertices):
the physics world and the LiDAR then hold exactly the same shape.

    >>> from scenaug.common.maps.catalog import load_map
    >>> spec = load_map("env1")
    >>> [t.name for t in spec.tasks]
    ['env1/task1', 'env1/task2']
    >>> big = spec.scaled(2.0)
    >>> big.bounds[2] == 2 * spec.bounds[2]
    True
"""

from __future__ import annotations

import difflib
import json
import math
from dataclasses import dataclass, field, replace
from functools import lru_cache
from pathlib import Path
from collections.abc import Callable
from typing import Any

import numpy as np

from scenaug.common.errors import MapError
from scenaug.common.maps.geometry import Walls, parse_walls, polygons_signed_distance

Point = tuple[float, float]
Polygon = tuple[Point, ...]

ROBOT_RADIUS_M = 0.2
"""Tasks must be clear of obstacles by more than this (the full-size robot)."""


@dataclass(frozen=True)
class Task:
    """A fixed evaluation task: start pose and goal position."""

    name: str
    start_xy: Point
    start_yaw: float
    """Radians, world frame."""
    goal_xy: Point
    optimal_length_m: float | None = None
    """The shortest feasible path's length when the map file stores it (imported maps do)."""

    def scaled(self, factor: float) -> Task:
        """The task in the map enlarged by ``factor``; the stored length is dropped (the optimum
        there is the enlarged one only for a robot enlarged with it)."""
        (sx, sy), (gx, gy) = self.start_xy, self.goal_xy
        return replace(self, start_xy=(sx * factor, sy * factor), goal_xy=(gx * factor, gy * factor), optimal_length_m=None)


@dataclass(frozen=True)
class MapSpec:
    """A loaded map: bounds, convex obstacles (counter-clockwise) and tasks."""

    name: str
    bounds: tuple[float, float, float, float]
    """(xmin, ymin, xmax, ymax); the four sides are walls."""
    obstacles: tuple[Polygon, ...]
    tasks: tuple[Task, ...]
    description: str = ""
    kinds: tuple[str, ...] = field(default=())
    """The file's shape type of each obstacle (rect, circle, polygon), for drawing."""
    walls: Walls = field(default=())
    """The obstacles' union boundary (``"walls"``, free on the left); () = every obstacle edge."""

    @property
    def size(self) -> tuple[float, float]:
        return self.bounds[2] - self.bounds[0], self.bounds[3] - self.bounds[1]

    def scaled(self, factor: float) -> MapSpec:
        """The same map enlarged by ``factor`` about the origin.

        This is the imagined world of scenario augmentation: a full-size robot
        in ``spec.scaled(rho)`` sees what the 1/rho robot sees in ``spec``.
        """
        if not (math.isfinite(factor) and factor > 0):
            raise MapError(f"map {self.name}: scale factor must be finite and > 0, got {factor!r}")
        b = tuple(v * factor for v in self.bounds)
        obstacles = tuple(tuple((x * factor, y * factor) for x, y in poly) for poly in self.obstacles)
        tasks = tuple(t.scaled(factor) for t in self.tasks)
        walls = tuple(tuple(v * factor for v in w) for w in self.walls)
        return replace(self, bounds=b, obstacles=obstacles, tasks=tasks, walls=walls)  # type: ignore[arg-type]

    def segments(self) -> tuple[np.ndarray, np.ndarray]:
        """Every wall and obstacle edge as arrays A, B of shape (M, 2).

        Edges run so that free space is on their left: the boundary runs
        counter-clockwise, obstacle edges clockwise (their outside is free).
        The LiDAR uses this to cull edges that face away from the robot. With
        ``walls``, those stand for the obstacle edges (the bounds' four come first).
        """
        xmin, ymin, xmax, ymax = self.bounds
        corners = [(xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax)]  # CCW: inside on the left
        if self.walls:
            ends = np.array([(*corners[i], *corners[(i + 1) % 4]) for i in range(4)] + list(self.walls))
            return np.ascontiguousarray(ends[:, :2]), np.ascontiguousarray(ends[:, 2:])
        a: list[Point] = []
        b: list[Point] = []
        for poly in [tuple(corners), *self.obstacles]:
            for i, p in enumerate(poly):
                a.append(p)
                b.append(poly[(i + 1) % len(poly)])
        # Obstacles are CCW, so free space (outside) is on the right of A->B;
        # flip them so that "free space on the left" holds for every edge.
        n_wall = 4
        arr_a = np.array(a, dtype=np.float64)
        arr_b = np.array(b, dtype=np.float64)
        obs_a = arr_b[n_wall:].copy()
        arr_b[n_wall:] = arr_a[n_wall:]
        arr_a[n_wall:] = obs_a
        return arr_a, arr_b

    def clearance(self, points: np.ndarray) -> np.ndarray:
        """Signed distance from each point (N, 2) to the nearest obstacle or wall:
        negative inside an obstacle or outside the bounds."""
        pts = np.atleast_2d(np.asarray(points, dtype=np.float64))
        xmin, ymin, xmax, ymax = self.bounds
        best = np.minimum.reduce(
            [pts[:, 0] - xmin, xmax - pts[:, 0], pts[:, 1] - ymin, ymax - pts[:, 1]]
        )
        if self.obstacles and len(pts):
            best = np.minimum(best, obstacle_signed_distances(self, pts).min(axis=1))
        return best


@lru_cache(maxsize=16)
def _edge_table(spec: MapSpec) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Every obstacle's edges a -> b (each polygon's vertices and their roll by one), stacked,
    and the first edge of each polygon: one numpy pass measures every obstacle."""
    polys = [np.array(poly) for poly in spec.obstacles]
    a = np.concatenate(polys)
    b = np.concatenate([np.roll(poly, -1, axis=0) for poly in polys])
    starts = np.cumsum([0] + [len(poly) for poly in polys[:-1]])
    return a, b, starts


_POINTS_PER_PASS = 256
"""Points measured against every edge at once (memory: points x edges)."""


def obstacle_signed_distances(spec: MapSpec, pts: np.ndarray) -> np.ndarray:
    """(N, P) :func:`~scenaug.common.maps.geometry.polygon_signed_distance` of each point to each
    obstacle, all obstacles at once (an imported map holds thousands of rectangles, and one
    call per rectangle was most of loading its file), ``_POINTS_PER_PASS`` points at a time."""
    a, b, starts = _edge_table(spec)
    out = [polygons_signed_distance(a, b, starts, pts[k : k + _POINTS_PER_PASS])
           for k in range(0, len(pts), _POINTS_PER_PASS)]  # fmt: skip
    return np.concatenate(out) if out else np.zeros((0, len(spec.obstacles)))


# ---------------------------------------------------------------- parsing


# The keys each object of a map file may hold. A key outside these is an error,
# as in configs (typed_config.build_dataclass): a misspelt "angle" for
# "angle_deg" would otherwise give an axis-aligned wall without a word.
_TOP_KEYS = ("name", "description", "bounds", "obstacles", "tasks", "walls")
_OBSTACLE_KEYS = {
    "rect": ("type", "center", "size", "angle_deg"),
    "circle": ("type", "center", "radius", "sides"),
    "polygon": ("type", "points"),
}
_ANY_OBSTACLE_KEYS = tuple(dict.fromkeys(k for keys in _OBSTACLE_KEYS.values() for k in keys))
_TASK_KEYS = ("name", "start", "yaw_deg", "goal", "optimal_length_m")


def _fail(src: str, where: str, msg: str) -> MapError:
    return MapError(f"map file {src}: {where}: {msg}")


Fail = Callable[[str, str, str], MapError]
"""``fail(src, where, problem)``: the error of one field of a map or suite file, naming the file."""


def json_object(src: str, where: str, item: Any, known: tuple[str, ...], fail: Fail = _fail) -> dict[str, Any]:
    """``item`` if it is an object of ``known`` keys; else raise on it or on its first unknown key:
    "unknown key 'x'; did you mean 'y'? (known keys: ...)" (map and suite files share these readers)."""
    if not isinstance(item, dict):
        raise fail(src, where, "expected an object")
    for key in item:
        if key not in known:
            close = difflib.get_close_matches(str(key), known, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise fail(src, where, f"unknown key {key!r}{hint} (known keys: {', '.join(known)})")
    return item


def json_number(src: str, where: str, value: Any, fail: Fail = _fail) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise fail(src, where, f"expected a finite number, got {value!r}")
    return float(value)


def json_xy(src: str, where: str, value: Any, fail: Fail = _fail) -> Point:
    if not isinstance(value, list) or len(value) != 2:
        raise fail(src, where, f"expected [x, y], got {value!r}")
    return json_number(src, f"{where}[0]", value[0], fail), json_number(src, f"{where}[1]", value[1], fail)


def _ccw_convex(src: str, where: str, pts: list[Point]) -> Polygon:
    if len(pts) < 3:
        raise _fail(src, where, f"a polygon needs at least 3 points, got {len(pts)}")
    arr = np.array(pts)
    area2 = float(np.sum(arr[:, 0] * np.roll(arr[:, 1], -1) - np.roll(arr[:, 0], -1) * arr[:, 1]))
    if abs(area2) < 1e-9:
        raise _fail(src, where, "polygon has zero area")
    if area2 < 0:
        arr = arr[::-1]
    e = np.roll(arr, -1, axis=0) - arr
    turn = e[:, 0] * np.roll(e[:, 1], -1) - e[:, 1] * np.roll(e[:, 0], -1)
    if np.any(turn <= 1e-12):
        raise _fail(src, where, "polygon must be convex with distinct vertices (split it into convex parts)")
    return tuple((float(x), float(y)) for x, y in arr)


def _obstacle(src: str, i: int, item: Any) -> tuple[str, Polygon]:
    where = f"obstacles[{i}]"
    if not isinstance(item, dict):
        raise _fail(src, where, "expected an object")
    kind = item.get("type")
    # With an unknown type, any key of any type is allowed: the type's own error names the problem.
    json_object(src, where, item, _OBSTACLE_KEYS.get(str(kind), _ANY_OBSTACLE_KEYS))
    if kind == "rect":
        cx, cy = json_xy(src, f"{where}.center", item.get("center"))
        w, h = json_xy(src, f"{where}.size", item.get("size"))
        if w <= 0 or h <= 0:
            raise _fail(src, f"{where}.size", "width and height must be > 0")
        ang = math.radians(json_number(src, f"{where}.angle_deg", item.get("angle_deg", 0.0)))
        c, s = math.cos(ang), math.sin(ang)
        corners = [(-w / 2, -h / 2), (w / 2, -h / 2), (w / 2, h / 2), (-w / 2, h / 2)]
        pts = [(cx + c * x - s * y, cy + s * x + c * y) for x, y in corners]
    elif kind == "circle":
        cx, cy = json_xy(src, f"{where}.center", item.get("center"))
        r = json_number(src, f"{where}.radius", item.get("radius"))
        sides = item.get("sides", 20)
        if r <= 0:
            raise _fail(src, f"{where}.radius", "must be > 0")
        if isinstance(sides, bool) or not isinstance(sides, int) or sides < 3:
            raise _fail(src, f"{where}.sides", f"expected an integer >= 3, got {sides!r}")
        pts = [
            (cx + r * math.cos(2 * math.pi * k / sides), cy + r * math.sin(2 * math.pi * k / sides))
            for k in range(sides)
        ]
    elif kind == "polygon":
        raw = item.get("points")
        if not isinstance(raw, list):
            raise _fail(src, f"{where}.points", "expected a list of [x, y]")
        pts = [json_xy(src, f"{where}.points[{k}]", p) for k, p in enumerate(raw)]
    else:
        raise _fail(src, f"{where}.type", f"expected 'rect', 'circle' or 'polygon', got {kind!r}")
    return str(kind), _ccw_convex(src, where, pts)


def _task(src: str, map_name: str, i: int, item: Any) -> Task:
    where = f"tasks[{i}]"
    json_object(src, where, item, _TASK_KEYS)
    name = item.get("name", f"task{i + 1}")
    if not isinstance(name, str) or not name:
        raise _fail(src, f"{where}.name", "expected a non-empty string")
    start = json_xy(src, f"{where}.start", item.get("start"))
    goal = json_xy(src, f"{where}.goal", item.get("goal"))
    yaw = math.radians(json_number(src, f"{where}.yaw_deg", item.get("yaw_deg", 0.0)))
    yaw = math.atan2(math.sin(yaw), math.cos(yaw))
    length = item.get("optimal_length_m")
    length = None if length is None else json_number(src, f"{where}.optimal_length_m", length)
    return Task(f"{map_name}/{name}", start, yaw, goal, length)


def parse_map(data: Any, src: str, robot_radius_m: float = ROBOT_RADIUS_M) -> MapSpec:
    """Validate a decoded map file; ``src`` names the file in error messages."""
    if not isinstance(data, dict):
        raise _fail(src, "top level", "expected a JSON object")
    json_object(src, "top level", data, _TOP_KEYS)
    name = data.get("name", Path(src).stem)
    if not isinstance(name, str) or not name:
        raise _fail(src, "name", "expected a non-empty string")
    raw_bounds = data.get("bounds")
    if not isinstance(raw_bounds, list) or len(raw_bounds) != 4:
        raise _fail(src, "bounds", f"expected [xmin, ymin, xmax, ymax], got {raw_bounds!r}")
    bounds = tuple(json_number(src, f"bounds[{k}]", v) for k, v in enumerate(raw_bounds))
    if bounds[2] <= bounds[0] or bounds[3] <= bounds[1]:
        raise _fail(src, "bounds", "need xmin < xmax and ymin < ymax")
    raw_obs = data.get("obstacles", [])
    if not isinstance(raw_obs, list):
        raise _fail(src, "obstacles", "expected a list")
    parsed = [_obstacle(src, i, item) for i, item in enumerate(raw_obs)]
    raw_tasks = data.get("tasks", [])
    if not isinstance(raw_tasks, list):
        raise _fail(src, "tasks", "expected a list")
    tasks = tuple(_task(src, name, i, t) for i, t in enumerate(raw_tasks))
    description = data.get("description", "")
    if not isinstance(description, str):
        raise _fail(src, "description", "expected a string")
    spec = MapSpec(
        name=name,
        bounds=bounds,  # type: ignore[arg-type]
        obstacles=tuple(p for _, p in parsed),
        tasks=tasks,
        description=description,
        kinds=tuple(k for k, _ in parsed),
        walls=parse_walls(data.get("walls", []), f"map file {src}: walls"),
    )
    for i, task in enumerate(tasks):
        for label, xy in (("start", task.start_xy), ("goal", task.goal_xy)):
            problem = placement_problem(spec, xy, robot_radius_m)
            if problem:
                raise _fail(src, f"tasks[{i}].{label}", problem)
    return spec


def placement_problem(spec: MapSpec, xy: Point, robot_radius_m: float) -> str:
    """Why the full-size robot cannot stand at ``xy`` ("" if it can).

    Outside the bounds or inside an obstacle the signed clearance is negative,
    and "-12.000 m from an obstacle" would hide which it is, so those say so."""
    xmin, ymin, xmax, ymax = spec.bounds
    if not (xmin < xy[0] < xmax and ymin < xy[1] < ymax):
        return f"{xy} is outside the map (bounds [{xmin:g}, {ymin:g}, {xmax:g}, {ymax:g}])"
    pts = np.array([xy], dtype=np.float64)
    if spec.obstacles:
        within = np.flatnonzero(obstacle_signed_distances(spec, pts)[0] <= 0)
        if len(within):
            return f"{xy} is inside obstacles[{int(within[0])}]"
    gap = float(spec.clearance(pts)[0])
    if gap <= robot_radius_m:
        return (
            f"{xy} is {gap:.3f} m from an obstacle or wall; it must be more than "
            f"the robot radius {robot_radius_m} m"
        )
    return ""


def read_json_file(path: Path, what: str) -> Any:
    """The JSON in ``path``; a MapError line naming ``what`` (e.g. "map file"), the path and the problem."""
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError) as exc:
        raise MapError(f"{what} {path}: cannot read: {exc}") from exc
    except json.JSONDecodeError as exc:
        raise MapError(f"{what} {path}: invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}") from exc


def map_text(data: dict[str, Any]) -> str:
    """The file bytes of a generated (or imported) map: one obstacle, task or wall per line,
    sorted nowhere, so that the same dict always gives the same text."""
    head = [f" {json.dumps(key)}: {json.dumps(data[key])}" for key in ("name", "description", "bounds")]
    lists = [key for key in ("obstacles", "tasks", "walls") if key in data]
    body = [f' "{key}": [\n' + ",\n".join(f"  {json.dumps(item)}" for item in data[key]) + "\n ]" for key in lists]
    return "{\n" + ",\n".join([*head, *body]) + "\n}\n"
