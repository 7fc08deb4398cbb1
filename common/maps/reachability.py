"""Which points a disc robot can reach in a map: grid flood fill at a radius.

A map's free space for a disc of radius r is the set of points whose signed
clearance (``MapSpec.clearance``) exceeds r. Here it is sampled on a grid of
cells of side h: cell (i, j) is free when the clearance c_ij of its centre
exceeds r, and 4-connected free cells form the connected parts. The validation
suite (``actors/evaluation/validation.py``) rejects tasks whose goal lies in another part
than the start; the map generator (``common/maps/generator/worlds.py``) rejects worlds so.

Clearance is 1-Lipschitz, so on the segment of length h between two adjacent
free centres it is above c_min - h/2: a grid path at radius r + h/2 proves a
continuous path at radius r (:func:`solvable` uses that margin).

    >>> from scenaug.common.maps.catalog import load_map
    >>> spec = load_map("env1")
    >>> task = spec.tasks[0]
    >>> Reachability(spec, 0.2).connected(task.start_xy, task.goal_xy)
    True
    >>> solvable(spec, task.start_xy, task.goal_xy, 0.2)
    True

Labelling works on vertical runs of free cells (a run-length union-find), not
cell by cell: a 16 x 16 m map at 5 cm has 100k cells but a few thousand runs.
"""

from __future__ import annotations

import numpy as np

from scenaug.common.maps.geometry import polygon_signed_distance
from scenaug.common.maps.spec import MapSpec, Point

GRID_CELL_M = 0.05
"""Cell size of the reachability grid: finer than the narrowest gap a 0.2 m robot can pass."""
CAP_M = 1.5
"""Clearances are exact up to this; a disc robot of up to about 1 m radius is served."""
SOLVABLE_CELL_M = 0.1
"""Cell size of :func:`solvable`: with its h/2 margin, coarser cells stay exact."""


def clearance_grid(spec: MapSpec, cell_m: float, cap_m: float) -> np.ndarray:
    """min(clearance, ``cap_m``) at the centres of a grid of square cells over the bounds.

    Shape (nx, ny) with nx = max(1, int(width / h)); cell (i, j) is centred at
    (xmin + (i + 1/2) h, ymin + (j + 1/2) h). A point farther than ``cap_m``
    from an obstacle's bounding box is farther than that from the obstacle,
    so each obstacle is measured only on the block of cells within ``cap_m``
    of its box: the cost grows with the obstacles' extent, not with
    (cells x obstacles). Exact (= ``MapSpec.clearance``) wherever the clearance is below ``cap_m``.
    """
    if not (cell_m > 0 and cap_m > 0):
        raise ValueError(f"map {spec.name}: clearance_grid needs cell_m > 0 and cap_m > 0, got {cell_m}, {cap_m}")
    xmin, ymin, xmax, ymax = spec.bounds
    nx, ny = max(1, int((xmax - xmin) / cell_m)), max(1, int((ymax - ymin) / cell_m))
    xs = xmin + (np.arange(nx) + 0.5) * cell_m
    ys = ymin + (np.arange(ny) + 0.5) * cell_m
    best = np.minimum(np.minimum.outer(np.minimum(xs - xmin, xmax - xs), np.minimum(ys - ymin, ymax - ys)), cap_m)
    for poly in spec.obstacles:
        arr = np.asarray(poly, dtype=np.float64)
        (x0, y0), (x1, y1) = arr.min(axis=0) - cap_m, arr.max(axis=0) + cap_m
        i0, i1 = np.searchsorted(xs, x0), np.searchsorted(xs, x1, side="right")
        j0, j1 = np.searchsorted(ys, y0), np.searchsorted(ys, y1, side="right")
        if i0 >= i1 or j0 >= j1:
            continue
        gx, gy = np.meshgrid(xs[i0:i1], ys[j0:j1], indexing="ij")
        block = polygon_signed_distance(arr, np.stack([gx.ravel(), gy.ravel()], axis=1))
        best[i0:i1, j0:j1] = np.minimum(best[i0:i1, j0:j1], block.reshape(gx.shape))
    return best


class ClearanceGrid:
    """Clearance of every cell centre of a map, computed once for many radii.

    ``clearance[i, j]`` belongs to the cell centred at
    (xmin + (i + 1/2) h, ymin + (j + 1/2) h); clearances above ``cap_m`` read
    ``cap_m`` (:func:`clearance_grid`), so radii must stay below it.
    """

    def __init__(self, spec: MapSpec, cell_m: float = GRID_CELL_M, cap_m: float = CAP_M) -> None:
        self.origin, self.cell_m, self.cap_m = (spec.bounds[0], spec.bounds[1]), cell_m, cap_m
        self.clearance = clearance_grid(spec, cell_m, cap_m)

    def cell(self, xy: Point) -> tuple[int, int]:
        """The cell holding ``xy`` (clamped to the grid)."""
        nx, ny = self.clearance.shape
        i = int((xy[0] - self.origin[0]) / self.cell_m)
        j = int((xy[1] - self.origin[1]) / self.cell_m)
        return min(max(i, 0), nx - 1), min(max(j, 0), ny - 1)

    def labels(self, radius_m: float) -> np.ndarray:
        """Part label of each cell (-1 where the clearance is <= ``radius_m``)."""
        return label_parts(self.clearance > radius_m)

    def connected(self, radius_m: float, a: Point, b: Point) -> bool:
        labels = self.labels(radius_m)
        la, lb = labels[self.cell(a)], labels[self.cell(b)]
        return bool(la >= 0 and la == lb)


class Reachability:
    """Connected parts of the free space for a disc of ``radius_m``, on a grid.

    A cell is free when its centre's clearance exceeds the radius; 4-connected
    free cells form the parts. Two points are connected when their cells lie
    in one part: a task whose goal is walled off from its start is rejected.
    """

    def __init__(self, spec: MapSpec, radius_m: float, cell_m: float = GRID_CELL_M) -> None:
        self.grid = ClearanceGrid(spec, cell_m)
        self.labels = self.grid.labels(radius_m)

    def connected(self, a: Point, b: Point) -> bool:
        la, lb = self.labels[self.grid.cell(a)], self.labels[self.grid.cell(b)]
        return bool(la >= 0 and la == lb)


def solvable(spec: MapSpec, start: Point, goal: Point, radius_m: float, cell_m: float = SOLVABLE_CELL_M) -> bool:
    """Whether a disc of ``radius_m`` can drive from ``start`` to ``goal``.

    Conservative: the flood fill runs at ``radius_m + cell_m / 2`` (module
    docstring), so True proves a path; a gap narrower than that margin counts
    as closed. ``start`` and ``goal`` themselves need clearance > radius +
    0.3 h to join their cells' centres (tasks placed by the generator have more)."""
    return ClearanceGrid(spec, cell_m, radius_m + cell_m).connected(radius_m + cell_m / 2, start, goal)


def bottleneck_clearance(
    spec: MapSpec, start: Point, goal: Point, cell_m: float = GRID_CELL_M, cap_m: float = CAP_M
) -> float:
    """The widest route's narrowest clearance from ``start`` to ``goal`` (m).

    max over routes P of min over cells c on P of clearance(c): the largest
    disc radius that still gets through, to within one cell (bisection on the
    flood fill over the cells' own clearances). Twice it is the width of the
    narrowest gap that every route must pass. 0.0 when no route exists;
    ``cap_m`` when the bottleneck is that wide or wider.
    """
    grid = ClearanceGrid(spec, cell_m, cap_m)
    levels = np.unique(grid.clearance[grid.clearance > 0])
    lo, hi = 0, len(levels)  # connected at levels[k] - eps for k < lo; not for k >= hi
    while lo < hi:  # largest k such that cells with clearance >= levels[k] connect a and b
        mid = (lo + hi) // 2
        if grid.connected(float(levels[mid]) - 1e-12, start, goal):
            lo = mid + 1
        else:
            hi = mid
    return float(levels[lo - 1]) if lo > 0 else 0.0


def label_parts(free: np.ndarray) -> np.ndarray:
    """Label the 4-connected components of the boolean grid ``free`` (-1 where not free).

    Each column i splits into vertical runs of free cells [s, e); a run joins
    every run of column i+1 whose rows overlap its own (union-find over runs).
    Labels are numbered in the order of each component's first run (column
    major), so they do not depend on how the unions happened.
    """
    nx, ny = free.shape
    padded = np.zeros((nx, ny + 2), dtype=np.int8)
    padded[:, 1:-1] = free
    step = np.diff(padded, axis=1)
    cols, run_start = np.nonzero(step == 1)  # row-major order: by column, then row
    run_end = np.nonzero(step == -1)[1]
    first = np.searchsorted(cols, np.arange(nx + 1)).tolist()  # runs of column i: first[i] .. first[i+1]-1
    starts, ends = run_start.tolist(), run_end.tolist()
    parent = list(range(len(starts)))

    def find(k: int) -> int:
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    for i in range(nx - 1):
        p, q = first[i], first[i + 1]
        p_end, q_end = first[i + 1], first[i + 2]
        while p < p_end and q < q_end:  # two-pointer sweep of overlapping runs
            if starts[p] < ends[q] and starts[q] < ends[p]:
                ra, rb = find(p), find(q)
                if ra != rb:
                    parent[max(ra, rb)] = min(ra, rb)
            if ends[p] < ends[q]:
                p += 1
            else:
                q += 1
    roots = [find(k) for k in range(len(starts))]
    names = {root: n for n, root in enumerate(dict.fromkeys(roots))}
    labels = np.full(free.shape, -1, dtype=np.int32)
    for k, root in enumerate(roots):
        labels[cols[k], starts[k] : ends[k]] = names[root]
    return labels
