"""Seeded start/goal pairs for an evaluation suite on one map.

A pair says something about navigation when its goal is not in plain sight:
a straight drive would be a test of the controller, not of the policy's
judgement. So most pairs are drawn with the straight line *blocked*: it
crosses an obstacle (:func:`~scenaug.common.maps.planning.line_of_sight`), so the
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

On an imported grid map, :class:`FreeCells` draws the starts and checks the
goals instead of uniform draws over the bounds and the polygon clearance:
one Euclidean distance transform of the grid bounds the clearance of every
cell at once, so a draw costs a table lookup, and starts come only from the
free cells (a grid whose known part is a small room in a large unknown image
is no harder than the room)::

    free = FreeCells(occupied, resolution_m=0.05, origin_xy=(x0, y0), yaw_rad=0.0)
    tasks = draw_pairs(spec, 20, rng, prefix="pair", free=free)
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np
import numpy.typing as npt

from scenaug.common.errors import MapError
from scenaug.common.maps.spec import ROBOT_RADIUS_M, MapSpec, Point, Task
from scenaug.common.maps.planning import line_of_sight, shortest_path_length

MAX_DRAWS_PER_PAIR = 20000
"""Draws tried for one pair before the map is declared unable to hold it."""
FREE_EVERY = 5
"""Pair i may have a clear straight line when i % FREE_EVERY == FREE_EVERY // 2."""


class FreeCells:
    """Clearance bounds of an occupancy grid's cells, for drawing tasks on the map it became.

    The grid (H, W), row 0 its top, has its lower-left corner at ``origin_xy`` and is rotated
    by ``yaw_rad`` about it; its outside counts as occupied (the map's bounds or border ring).
    With e(c) the Euclidean distance (m) from cell c's centre to the nearest occupied cell's
    centre (``scipy.ndimage.distance_transform_edt``), and since an occupied cell lies within
    res/sqrt(2) of its centre, every point p of the map has clearance

        e(c) - res/sqrt(2) - |p - centre(c)|  <=  clearance(p)  <=  e(c) - res/2 + |p - centre(c)|

    (c the cell holding p; the upper bound: the nearest occupied cell holds the disc of
    radius res/2 round its centre). The lower bound vouches for starts and goals; the upper
    one proves two points apart: no path at clearance > r joins cells of different 8-connected
    parts of {c : e(c) - res/2 + res/sqrt(2) > r}.
    """

    def __init__(self, occupied: npt.NDArray[np.bool_], resolution_m: float, origin_xy: tuple[float, float],
                 yaw_rad: float = 0.0) -> None:
        from scipy import ndimage  # local: only imported grid maps draw this way

        self.resolution_m, self.origin_xy, self.yaw_rad = resolution_m, origin_xy, yaw_rad
        self.shape = occupied.shape
        free = np.pad(~np.asarray(occupied, dtype=bool), 1, constant_values=False)
        self.centre_m = (np.asarray(ndimage.distance_transform_edt(free), dtype=np.float32)[1:-1, 1:-1] * resolution_m)
        """(H, W) e(c) in metres; 0 on occupied cells."""
        self._parts: dict[float, npt.NDArray[np.int32]] = {}

    def cells_clear_of(self, clear_m: float) -> npt.NDArray[np.intp]:
        """Flat indices of the cells whose every point has clearance > ``clear_m``."""
        bound = self.centre_m - math.sqrt(2.0) * self.resolution_m  # e(c) - res/sqrt(2) - (res/sqrt(2))
        return np.flatnonzero(bound > clear_m)

    def to_world(self, uv: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """Grid-frame points (N, 2) (metres from the lower-left corner, x right, y up) in the world."""
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        x0, y0 = self.origin_xy
        return np.stack([x0 + c * uv[:, 0] - s * uv[:, 1], y0 + s * uv[:, 0] + c * uv[:, 1]], axis=1)

    def to_grid(self, xy: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        c, s = math.cos(self.yaw_rad), math.sin(self.yaw_rad)
        dx, dy = xy[:, 0] - self.origin_xy[0], xy[:, 1] - self.origin_xy[1]
        return np.stack([c * dx + s * dy, -s * dx + c * dy], axis=1)

    def _cell(self, xy: npt.NDArray[np.float64]) -> tuple[npt.NDArray[np.intp], npt.NDArray[np.intp], npt.NDArray[np.float64], npt.NDArray[np.bool_]]:
        """(row, col, |p - centre|, inside the grid) of each world point."""
        uv = self.to_grid(xy)
        h, w = self.shape
        col = np.floor(uv[:, 0] / self.resolution_m).astype(np.intp)
        row = h - 1 - np.floor(uv[:, 1] / self.resolution_m).astype(np.intp)
        inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
        col, row = np.clip(col, 0, w - 1), np.clip(row, 0, h - 1)
        centre = np.stack([(col + 0.5) * self.resolution_m, (h - 1 - row + 0.5) * self.resolution_m], axis=1)
        return row, col, np.linalg.norm(uv - centre, axis=1), inside

    def lower(self, xy: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
        """(N,) a lower bound of each world point's clearance (-inf outside the grid)."""
        row, col, off, inside = self._cell(xy)
        bound = self.centre_m[row, col] - self.resolution_m / math.sqrt(2.0) - off
        return np.where(inside, bound, -np.inf)

    def parts(self, radius_m: float) -> npt.NDArray[np.int32]:
        """(H, W) 8-connected part labels of the cells a disc of ``radius_m`` may cross (0: none)."""
        if radius_m not in self._parts:
            from scipy import ndimage

            may = self.centre_m - self.resolution_m / 2 + self.resolution_m / math.sqrt(2.0) > radius_m
            self._parts[radius_m] = np.asarray(ndimage.label(may, structure=np.ones((3, 3), dtype=bool))[0], dtype=np.int32)
        return self._parts[radius_m]

    def apart(self, a: Point, b: Point, radius_m: float) -> bool:
        """Whether no path at clearance > ``radius_m`` can join ``a`` and ``b`` (class docstring)."""
        row, col, _, _ = self._cell(np.array([a, b], dtype=np.float64))
        labels = self.parts(radius_m)
        la, lb = int(labels[row[0], col[0]]), int(labels[row[1], col[1]])
        return la == 0 or lb == 0 or la != lb

    def largest_part_extent(self, clear_m: float) -> float:
        """Diagonal (m) of the bounding box of the largest 4-connected part of the cells clear of
        ``clear_m`` (by their centre's lower bound); 0.0 when no cell is."""
        from scipy import ndimage

        good = self.centre_m - self.resolution_m / math.sqrt(2.0) > clear_m
        labels, count = ndimage.label(good)
        if count == 0:
            return 0.0
        sizes = np.bincount(labels.ravel())
        sizes[0] = 0
        rows, cols = np.nonzero(labels == int(np.argmax(sizes)))
        return float(math.hypot((rows.max() - rows.min() + 1) * self.resolution_m, (cols.max() - cols.min() + 1) * self.resolution_m))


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
    free: FreeCells | None = None,
    progress: Callable[[int], None] | None = None,
) -> list[Task]:
    """``n`` solvable tasks named ``prefix/00`` ...; see the module docstring.

    ``max_distance_m`` defaults to 0.7 of the map's diagonal. No task repeats one of
    ``avoid`` (or the map's own tasks) within ``avoid_within_m``, nor an earlier pair.
    With ``free`` (an imported grid), starts come from its clear cells (:func:`_draw_on_cells`).
    ``progress`` is told the number of tasks drawn after each."""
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
        if free is None:
            task = _draw(spec, rng, name, band, must_block, robot_radius_m + margin_m, robot_radius_m, taken, avoid_within_m)
        else:
            task = _draw_on_cells(spec, free, rng, name, band, must_block, robot_radius_m + margin_m, robot_radius_m,
                                  taken, avoid_within_m)
        tasks.append(task)
        taken.append(task)
        if progress is not None:
            progress(len(tasks))
    return tasks


def _acceptable(spec: MapSpec, task: Task, must_block: bool, radius_m: float, taken: Sequence[Task],
                within_m: float) -> bool:
    """The checks every drawn pair passes, whichever sampler drew it: not near a pair already
    taken, no line of sight when ``must_block``, and a path for the robot (the planner, last:
    the costly one)."""
    if any(near_pair(task, other, within_m) for other in taken):
        return False
    if must_block and line_of_sight(spec, task.start_xy, task.goal_xy):
        return False
    return shortest_path_length(spec, task.start_xy, task.goal_xy, radius_m) is not None


GOALS_PER_START = 64
"""Goal candidates (distance in the band, uniform direction) checked at once for each start."""


def _draw_on_cells(
    spec: MapSpec,
    free: FreeCells,
    rng: np.random.Generator,
    name: str,
    band: tuple[float, float],
    must_block: bool,
    clear_m: float,
    radius_m: float,
    taken: Sequence[Task],
    within_m: float,
) -> Task:
    """One pair on a grid: the start uniform over the cells clear of ``clear_m`` (uniform within
    the cell), the goal the first of ``GOALS_PER_START`` candidates at a distance in ``band``
    whose clearance bound clears ``clear_m``; both rounded before they are checked. Pairs the
    grid proves apart are dropped before the planner sees them."""
    cells = free.cells_clear_of(clear_m)
    if not len(cells):
        raise MapError(f"map {spec.name}: no cell is clear of obstacles by {clear_m:g} m")
    h, w = free.shape
    res = free.resolution_m
    for _ in range(MAX_DRAWS_PER_PAIR):
        cell = int(cells[rng.integers(len(cells))])
        row, col = divmod(cell, w)
        uv = np.array([[(col + rng.uniform()) * res, (h - 1 - row + rng.uniform()) * res]])
        dist = rng.uniform(*band, size=GOALS_PER_START)
        angle = rng.uniform(-math.pi, math.pi, size=GOALS_PER_START)
        yaw_deg = round(float(rng.uniform(-180.0, 180.0)), 1)
        sxy = np.round(free.to_world(uv), 3)
        goals = np.round(sxy + np.stack([dist * np.cos(angle), dist * np.sin(angle)], axis=1), 3)
        if free.lower(sxy)[0] <= clear_m:
            continue
        ok = np.flatnonzero(free.lower(goals) > clear_m)
        if not len(ok):
            continue
        start: Point = (float(sxy[0, 0]), float(sxy[0, 1]))
        goal: Point = (float(goals[ok[0], 0]), float(goals[ok[0], 1]))
        task = Task(name, start, math.radians(yaw_deg), goal)
        if free.apart(start, goal, radius_m):  # the grid proves them apart: no planner call
            continue
        if _acceptable(spec, task, must_block, radius_m, taken, within_m):
            return task
    raise MapError(
        f"map {spec.name}: no pair for {name} with distance in [{band[0]:.2f}, {band[1]:.2f}] m "
        f"found in {MAX_DRAWS_PER_PAIR} draws"
    )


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
        if _acceptable(spec, task, must_block, radius_m, taken, within_m):
            return task
    raise MapError(
        f"map {spec.name}: no pair for {name} with distance in [{band[0]:.2f}, {band[1]:.2f}] m "
        f"found in {MAX_DRAWS_PER_PAIR} draws"
    )
