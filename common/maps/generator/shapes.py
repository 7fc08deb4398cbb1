"""Geometry pieces of the map generator: obstacle dicts, scattering, grid walls.

Everything returns map-file dicts (the format of ``common/maps/catalog.py``) with
coordinates rounded to 0.1 mm, so that a generated map's bytes, and the checks
run on them, are those of the file that ships. ``common/maps/generator/families.py``
composes these into the five families:

    rng = derive_rng(seed, "mapgen", "clutter", 0)
    placed = scatter(rng, (0, 0, 9, 9), ShapeRange(0.2, 0.55), keep_out=[(1, 1, 0.5)], gap_m=0.15,
                     target_area_m2=16.0, max_count=30)
    walls = grid_walls(closed_edges, cell_m=1.4, thickness_m=0.1, size=(6, 6))
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

import numpy as np

Cell = tuple[int, int]
Edge = tuple[Cell, Cell]
"""Two 4-adjacent grid cells, the lower (i, j) first."""
Obstacle = dict[str, Any]

DIGITS = 4
"""Decimals kept in every coordinate (0.1 mm)."""
DISC_SIDES = 12
"""Vertices of a disc's inscribed polygon: fewer edges than the hand maps' 20 keep the LiDAR cheap."""


def r4(value: float) -> float:
    """A coordinate as it is written to the file."""
    return round(float(value), DIGITS) + 0.0  # + 0.0 turns -0.0 into 0.0


def rect(cx: float, cy: float, w: float, h: float, angle_deg: float = 0.0) -> Obstacle:
    return {"type": "rect", "center": [r4(cx), r4(cy)], "size": [r4(w), r4(h)], "angle_deg": r4(angle_deg)}


def disc(cx: float, cy: float, radius: float) -> Obstacle:
    return {"type": "circle", "center": [r4(cx), r4(cy)], "radius": r4(radius), "sides": DISC_SIDES}


def convex(points: Iterable[tuple[float, float]]) -> Obstacle:
    return {"type": "polygon", "points": [[r4(x), r4(y)] for x, y in points]}


@dataclass(frozen=True)
class ShapeRange:
    """Bounding radii R of scattered obstacles, drawn uniformly in [min_m, max_m]."""

    min_m: float
    max_m: float


@dataclass(frozen=True)
class Placed:
    """A scattered obstacle, its bounding disc (x, y, R) and its area."""

    obstacle: Obstacle
    x: float
    y: float
    radius_m: float
    area_m2: float


def random_shape(rng: np.random.Generator, cx: float, cy: float, radius: float) -> tuple[Obstacle, float]:
    """A box, disc or convex polygon inside the disc (cx, cy, radius), with its area.

    Box: half-diagonal = radius, aspect drawn in [0.25, 1]. Polygon: k = 3..6
    vertices on the circle at angles 2 pi m / k + jitter (all on one circle, so
    strictly convex). Disc: the inscribed 12-gon, area (n / 2) R^2 sin(2 pi / n).
    """
    kind = int(rng.integers(3))
    if kind == 0:
        aspect = float(rng.uniform(0.25, 1.0))
        w = 2 * radius / math.sqrt(1 + aspect**2)
        h = aspect * w
        return rect(cx, cy, w, h, float(rng.uniform(0, 180))), w * h
    if kind == 1:
        n = DISC_SIDES
        return disc(cx, cy, radius), 0.5 * n * radius**2 * math.sin(2 * math.pi / n)
    k = int(rng.integers(3, 7))
    base = 2 * math.pi * np.arange(k) / k
    angles = base + rng.uniform(-0.25, 0.25, size=k) * (2 * math.pi / k) + rng.uniform(0, 2 * math.pi)
    pts = [(cx + radius * math.cos(a), cy + radius * math.sin(a)) for a in angles]
    gaps = np.diff(np.append(angles, angles[0] + 2 * math.pi))
    return convex(pts), float(0.5 * radius**2 * np.sum(np.sin(gaps)))


def scatter(
    rng: np.random.Generator,
    bounds: tuple[float, float, float, float],
    sizes: ShapeRange,
    keep_out: list[tuple[float, float, float]],
    gap_m: float,
    target_area_m2: float,
    max_count: int,
    tries: int = 600,
) -> list[Placed]:
    """Drop random shapes until their area reaches ``target_area_m2`` or ``max_count``.

    A shape with bounding disc (x, y, R) is kept when |c - c_k| >= R + R_k + gap_m
    for every kept shape k, its disc stays ``gap_m`` inside ``bounds``, and
    |c - p| >= R + r_p for every keep-out disc (p, r_p) (starts and goals).
    Bounding discs never overlap, so the areas add up exactly.
    """
    xmin, ymin, xmax, ymax = bounds
    placed: list[Placed] = []
    area = 0.0
    for _ in range(tries):
        if area >= target_area_m2 or len(placed) >= max_count:
            break
        radius = float(rng.uniform(sizes.min_m, sizes.max_m))
        lo_x, hi_x = xmin + radius + gap_m, xmax - radius - gap_m
        lo_y, hi_y = ymin + radius + gap_m, ymax - radius - gap_m
        if lo_x > hi_x or lo_y > hi_y:  # this radius does not fit the area with its gap
            continue
        x, y = float(rng.uniform(lo_x, hi_x)), float(rng.uniform(lo_y, hi_y))
        if any(math.hypot(x - px, y - py) < radius + pr for px, py, pr in keep_out):
            continue
        if any(math.hypot(x - p.x, y - p.y) < radius + p.radius_m + gap_m for p in placed):
            continue
        obstacle, shape_area = random_shape(rng, x, y, radius)
        placed.append(Placed(obstacle, x, y, radius, shape_area))
        area += shape_area
    return placed


def grid_walls(closed: Iterable[Edge], cell_m: float, thickness_m: float, size: tuple[int, int]) -> list[Obstacle]:
    """Thin wall rectangles on the closed edges between grid cells, collinear runs merged.

    Cell (i, j) spans [i L, (i+1) L] x [j L, (j+1) L]. The edge between (i, j)
    and (i+1, j) is the vertical segment x = (i+1) L, y in [j L, (j+1) L]; the
    edge between (i, j) and (i, j+1) the horizontal one y = (j+1) L. A run of
    consecutive closed edges on one grid line becomes one rectangle of
    thickness t, lengthened by t/2 at each end (so that walls meeting at a
    corner close it) and clipped to the map. Edges on the map's border are the
    boundary walls and are never passed in.
    """
    nx, ny = size
    vertical: dict[int, list[int]] = {}
    horizontal: dict[int, list[int]] = {}
    for (i, j), (k, m) in closed:
        if k == i + 1 and m == j:
            vertical.setdefault(i + 1, []).append(j)
        elif k == i and m == j + 1:
            horizontal.setdefault(j + 1, []).append(i)
        else:
            raise ValueError(f"grid_walls: {(i, j)} and {(k, m)} are not an ordered 4-adjacent pair")
    walls: list[Obstacle] = []
    half = thickness_m / 2
    for line, along in sorted(vertical.items()):
        for lo, hi in _runs(along):
            y0, y1 = max(0.0, lo * cell_m - half), min(ny * cell_m, hi * cell_m + half)
            walls.append(rect(line * cell_m, (y0 + y1) / 2, thickness_m, y1 - y0))
    for line, along in sorted(horizontal.items()):
        for lo, hi in _runs(along):
            x0, x1 = max(0.0, lo * cell_m - half), min(nx * cell_m, hi * cell_m + half)
            walls.append(rect((x0 + x1) / 2, line * cell_m, x1 - x0, thickness_m))
    return walls


def _runs(indices: list[int]) -> list[tuple[int, int]]:
    """Maximal runs of consecutive integers as [lo, hi) pairs: [0, 1, 2, 5] -> [(0, 3), (5, 6)]."""
    out: list[tuple[int, int]] = []
    for k in sorted(set(indices)):
        if out and out[-1][1] == k:
            out[-1] = (out[-1][0], k + 1)
        else:
            out.append((k, k + 1))
    return out


def edge(a: Cell, b: Cell) -> Edge:
    """The edge between two 4-adjacent cells, in the order :func:`grid_walls` takes."""
    return (a, b) if a <= b else (b, a)


def neighbours(cell: Cell, size: tuple[int, int]) -> list[Cell]:
    """The 4-adjacent cells inside a grid of ``size`` cells, in a fixed order (E, W, N, S)."""
    i, j = cell
    nx, ny = size
    out = [(i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)]
    return [(a, b) for a, b in out if 0 <= a < nx and 0 <= b < ny]


def internal_edges(size: tuple[int, int]) -> list[Edge]:
    """Every edge between two cells of the grid (border edges excluded), in a fixed order."""
    nx, ny = size
    out = [((i, j), (i + 1, j)) for i in range(nx - 1) for j in range(ny)]
    return out + [((i, j), (i, j + 1)) for i in range(nx) for j in range(ny - 1)]
