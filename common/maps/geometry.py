"""Planar geometry of a map that needs no map object: polygon distances and wall lists.

``polygon_signed_distance`` measures points against one convex obstacle
(``MapSpec.clearance`` takes the minimum over all of them). ``parse_walls``
reads a map file's optional ``"walls"``: segments [x0, y0, x1, y1] with free
space on their left, the exact boundary of the obstacles' union that
``scenaug maps import`` writes (:func:`scenaug.common.maps.occupancy.boundary_segments`).
An imported floor plan is hundreds of touching rectangles; their shared
sides are interior and no beam can reach them, so the LiDAR casts against
the boundary alone::

    walls = parse_walls([[0.0, 1.0, 2.0, 1.0]], "map file lab.json: walls")   # ((0.0, 1.0, 2.0, 1.0),)
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from scenaug.common.errors import MapError

Wall = tuple[float, float, float, float]
"""(x0, y0, x1, y1): a segment from (x0, y0) to (x1, y1), free space on its left."""
Walls = tuple[Wall, ...]


def polygon_signed_distance(poly: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """Distance from points to a convex CCW polygon's boundary, negative inside."""
    return polygons_signed_distance(poly, np.roll(poly, -1, axis=0), np.zeros(1, dtype=np.intp), pts)[:, 0]


def polygons_signed_distance(a: np.ndarray, b: np.ndarray, starts: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """(N, P) :func:`polygon_signed_distance` of each point to each of P convex CCW polygons,
    given as their edges a -> b stacked (polygon p's from ``starts[p]``): one numpy pass over
    all of them, for a map of thousands of rectangles. Memory is N x (edges) per call."""
    e = b - a  # (V, 2)
    rel = pts[:, None, :] - a[None, :, :]  # (N, V, 2)
    t = np.clip(np.einsum("nvk,vk->nv", rel, e) / np.einsum("vk,vk->v", e, e), 0.0, 1.0)
    nearest = rel - t[..., None] * e[None]
    dist = np.minimum.reduceat(np.sqrt(np.einsum("nvk,nvk->nv", nearest, nearest)), starts, axis=1)
    cross = e[None, :, 0] * rel[..., 1] - e[None, :, 1] * rel[..., 0]
    inside = np.logical_and.reduceat(cross > 0, starts, axis=1)
    return np.where(inside, -dist, dist)


def parse_walls(raw: Any, where: str) -> Walls:
    """A file's ``"walls"`` list as a tuple of (x0, y0, x1, y1); a MapError line names
    ``where`` and the first bad entry (not four finite numbers, or zero length)."""
    if not isinstance(raw, list):
        raise MapError(f"{where}: expected a list of [x0, y0, x1, y1]")
    walls: list[Wall] = []
    for k, item in enumerate(raw):
        ok = isinstance(item, list) and len(item) == 4
        ok = ok and all(not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v) for v in item)
        if not ok:
            raise MapError(f"{where}[{k}]: expected [x0, y0, x1, y1] of finite numbers, got {item!r}")
        x0, y0, x1, y1 = (float(v) for v in item)
        if x0 == x1 and y0 == y1:
            raise MapError(f"{where}[{k}]: the segment has zero length")
        walls.append((x0, y0, x1, y1))
    return tuple(walls)
