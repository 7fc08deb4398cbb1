"""Shortest collision-free paths of a disc robot on a map: the SPL denominator.

A suite stores, for every start/goal pair, the length of the shortest path
that the full-size robot (a disc of radius r) can follow. That is the
shortest path of a *point* in the configuration space: the map's bounds
shrunk by r, minus every convex obstacle P_j grown by the disc,
P_j ⊕ D(r). The shortest path in a polygonal domain bends only at reflex
vertices of the free space, so it lies on the visibility graph whose nodes
are the start, the goal and the vertices of the grown obstacles; Dijkstra
(stdlib ``heapq``) finds it::

    spec = load_map("env2")
    length = shortest_path_length(spec, (0.5, 0.5), (7.4, 7.4), radius_m=0.2)   # metres, or None
    path = shortest_path(spec, (0.5, 0.5), (7.4, 7.4), radius_m=0.2)            # [start, ..., goal]

How close to the true length, and why. The grown obstacle P_j ⊕ D(r) has
rounded corners. Here the disc is replaced by the regular N-gon Q_N
circumscribed about it (N = ``ARC_SIDES`` = 32, vertices at radius
r / cos(π / N)), so P_j ⊕ Q_N is a convex polygon that contains the true
grown obstacle: every path found keeps the robot at least r from every
obstacle, i.e. is feasible (conservative). It is also contained in the
obstacle grown by r' = r / cos(π / N), so with L(ρ) the true shortest length
at clearance ρ:  L(r) <= length <= L(r'). The derivative of L in the
clearance is the total angle Θ the path turns around obstacles (the arcs
grow by Θ·dρ; the tangents' changes cancel to first order), so
length - L(r) <= Θ (r' - r) = Θ r (1 / cos(π / 32) - 1) ≈ 0.97 mm · Θ for
r = 0.2 m: under 1 cm for any path turning less than 10 rad in total.
The bounds [xmin + r, xmax - r] × [ymin + r, ymax - r] are exact.

Pure numpy: no pymunk, so the suite builder and its tests run without the
physics world. The graph between obstacle vertices depends only on
(map, r) and is cached; a query adds its start and goal.
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Iterator
from functools import lru_cache

import numpy as np

from scenaug.common.errors import MapError
from scenaug.common.maps.spec import ROBOT_RADIUS_M, MapSpec, Point, Task

ARC_SIDES = 32
"""Sides of the polygon that stands for the robot's disc (see the module docstring)."""
EPS_M = 1e-9
"""Geometric tolerance: a segment touching a grown obstacle's boundary is free."""
_CHUNK = 4096
"""Queries box-tested against every polygon at once."""
_BUCKET_M = 0.5
"""Side of the buckets that index the grown obstacles' boxes for point queries."""
_RASTER_M = 0.025
"""Cell side of the raster that proves segments blocked before the exact test (:meth:`_Free.clear`)."""
_RASTER_MIN_SEGMENTS = 256
"""Fewer segments than this go straight to the exact test (the raster is not worth building)."""
_SEGMENT_CHUNK = 8192
"""Segments tested at once (the memory of the exact test grows with their count)."""


def inflate(poly: np.ndarray, radius_m: float, sides: int = ARC_SIDES) -> np.ndarray:
    """The convex polygon P ⊕ Q_N (CCW, (V, 2)) for a convex CCW polygon P: every vertex of P
    plus every vertex q_k = r / cos(π/N) · (cos 2πk/N, sin 2πk/N) of Q_N, convex hull."""
    k = np.arange(sides)
    ring = radius_m / math.cos(math.pi / sides) * np.stack([np.cos(2 * np.pi * k / sides), np.sin(2 * np.pi * k / sides)], 1)
    if sides % 4 == 0 and _axis_aligned_rect(poly):
        if radius_m == 0:  # the ring is the origin repeated: the hull is the rectangle, lowest-left first
            (x0, x1), (y0, y1) = sorted(set(poly[:, 0].tolist())), sorted(set(poly[:, 1].tolist()))
            return np.round(np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]]), 12) + 0.0
        return _rect_hull(poly, ring)
    return convex_hull((poly[:, None, :] + ring[None, :, :]).reshape(-1, 2))


def _axis_aligned_rect(poly: np.ndarray) -> bool:
    return len(poly) == 4 and len(set(poly[:, 0].tolist())) == 2 and len(set(poly[:, 1].tolist())) == 2


def _rect_hull(poly: np.ndarray, ring: np.ndarray) -> np.ndarray:
    """:func:`convex_hull` of an axis-aligned rectangle plus the ring, without the sort: each corner
    keeps the ring's vertices of its own quadrant (both ends included), in the order and with the
    rounding that the monotone chain gives (from the lowest-left point counter-clockwise). An
    imported map holds thousands of rectangles; the general hull is the slow part of growing them."""
    (x0, x1), (y0, y1) = sorted(set(poly[:, 0].tolist())), sorted(set(poly[:, 1].tolist()))
    q = len(ring) // 4
    corners = ((x0, y0, [*range(2 * q, 3 * q + 1)]), (x1, y0, [*range(3 * q, 4 * q), 0]),
               (x1, y1, [*range(0, q + 1)]), (x0, y1, [*range(q, 2 * q + 1)]))
    pts = np.concatenate([np.array([x, y]) + ring[idx] for x, y, idx in corners])
    return np.round(pts, 12) + 0.0  # + 0.0: no -0.0, as the chain's float tuples give none


def _grow_all(obstacles: list[np.ndarray], is_rect: np.ndarray, radius_m: float, sides: int = ARC_SIDES) -> list[np.ndarray]:
    """:func:`inflate` of every obstacle, the axis-aligned rectangles (``is_rect``) all at once: an
    imported map holds thousands of them, and one call each was a third of its planner's set-up.
    The rectangles get :func:`_rect_hull`'s vertices by the same additions and rounding, so the
    same numbers; the other polygons go through :func:`inflate`."""
    grown: list[np.ndarray] = [np.zeros((0, 2))] * len(obstacles)
    rects = np.nonzero(is_rect)[0] if sides % 4 == 0 else np.zeros(0, dtype=np.intp)
    for j in np.setdiff1d(np.arange(len(obstacles)), rects).tolist():
        grown[j] = inflate(obstacles[j], radius_m, sides)
    if not len(rects):
        return grown
    box = np.stack([obstacles[j] for j in rects.tolist()])  # (R, 4, 2)
    x0, x1, y0, y1 = box[:, :, 0].min(axis=1), box[:, :, 0].max(axis=1), box[:, :, 1].min(axis=1), box[:, :, 1].max(axis=1)
    if radius_m == 0:  # as inflate: the rectangle itself, lowest-left first
        pts = np.stack([np.stack([x0, y0], 1), np.stack([x1, y0], 1), np.stack([x1, y1], 1), np.stack([x0, y1], 1)], 1)
    else:
        k = np.arange(sides)
        ring = radius_m / math.cos(math.pi / sides) * np.stack([np.cos(2 * np.pi * k / sides), np.sin(2 * np.pi * k / sides)], 1)
        q = sides // 4  # _rect_hull's corners: (x0, y0), (x1, y0), (x1, y1), (x0, y1), each with its quadrant
        idx = np.array([*range(2 * q, 3 * q + 1), *range(3 * q, 4 * q), 0, *range(0, q + 1), *range(q, 2 * q + 1)])
        cx = np.concatenate([np.repeat(c[:, None], q + 1, axis=1) for c in (x0, x1, x1, x0)], axis=1)
        cy = np.concatenate([np.repeat(c[:, None], q + 1, axis=1) for c in (y0, y0, y1, y1)], axis=1)
        pts = np.stack([cx + ring[idx, 0], cy + ring[idx, 1]], axis=2)
    pts = np.round(pts, 12) + 0.0
    for n, j in enumerate(rects.tolist()):
        grown[j] = pts[n]
    return grown


def convex_hull(points: np.ndarray) -> np.ndarray:
    """Counter-clockwise convex hull (Andrew's monotone chain), collinear points dropped."""
    pts = sorted(set(map(tuple, np.round(points, 12).tolist())))
    if len(pts) < 3:
        return np.array(pts, dtype=np.float64)

    def cross(o: tuple[float, ...], a: tuple[float, ...], b: tuple[float, ...]) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple[float, ...]] = []
    upper: list[tuple[float, ...]] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 1e-14:
            lower.pop()
        lower.append(p)
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 1e-14:
            upper.pop()
        upper.append(p)
    return np.array(lower[:-1] + upper[:-1], dtype=np.float64)


class _Free:
    """The configuration space of one (map, r): grown obstacles as half-planes n_h · x <= c_h
    (unit outward normals, polygon j owning rows ``start[j]:start[j + 1]``) and the shrunk bounds.

    A query only meets the polygons whose bounding box (grown by ε) overlaps its own: an
    imported floor plan holds hundreds of rectangles, and a segment crosses the boxes of a few."""

    def __init__(self, spec: MapSpec, radius_m: float) -> None:
        xmin, ymin, xmax, ymax = spec.bounds
        self.box = (xmin + radius_m, ymin + radius_m, xmax - radius_m, ymax - radius_m)
        self.obstacles = [np.asarray(q, dtype=np.float64) for q in spec.obstacles]
        # An axis-aligned rectangle obstacle lies inside its grown polygon: a segment through the
        # rectangle shrunk by 2ε (for more than 2ε) is blocked, which a slab test shows cheaply.
        rect = [len(q) == 4 and len({x for x, _ in q}) == 2 and len({y for _, y in q}) == 2 for q in spec.obstacles]
        self.has_core = np.array(rect, dtype=bool)
        self.polys = _grow_all(self.obstacles, self.has_core, radius_m)
        # Every polygon's half-planes at once: e_v = v_next - v, n_v = (e_y, -e_x) / |e_v| (outward
        # for CCW), elementwise as one polygon at a time would compute them. The offsets n_v · v
        # stay one einsum per polygon, the reduction exactly as before.
        sizes = np.array([len(q) for q in self.polys], dtype=np.intp)
        self.starts = np.concatenate([[0], np.cumsum(sizes)]).astype(np.intp)
        self.sizes = np.diff(self.starts)
        verts = np.concatenate(self.polys) if self.polys else np.zeros((0, 2))
        following = np.arange(len(verts)) + 1
        following[self.starts[1:] - 1] = self.starts[:-1]  # each polygon's last vertex is followed by its first
        e = verts[following] - verts
        self.normals = np.stack([e[:, 1], -e[:, 0]], 1) / np.linalg.norm(e, axis=1)[:, None]
        offsets = [np.einsum("vk,vk->v", self.normals[a:b], poly) for a, b, poly in zip(self.starts[:-1].tolist(), self.starts[1:].tolist(), self.polys)]
        self.offsets = np.concatenate(offsets) if offsets else np.zeros(0)
        first = self.starts[:-1]
        self.poly_lo = (np.minimum.reduceat(verts, first, axis=0) if len(first) else np.zeros((0, 2))) - EPS_M
        self.poly_hi = (np.maximum.reduceat(verts, first, axis=0) if len(first) else np.zeros((0, 2))) + EPS_M
        corners = np.concatenate(self.obstacles) if self.obstacles else np.zeros((0, 2))
        corner_first = np.concatenate([[0], np.cumsum([len(q) for q in self.obstacles])[:-1]]).astype(np.intp)
        self.rect_lo = np.minimum.reduceat(corners, corner_first, axis=0) if len(self.obstacles) else np.zeros((0, 2))
        self.rect_hi = np.maximum.reduceat(corners, corner_first, axis=0) if len(self.obstacles) else np.zeros((0, 2))
        self.core_lo, self.core_hi = self.rect_lo + 2 * EPS_M, self.rect_hi - 2 * EPS_M
        self._index_boxes()
        self.radius_m, self.bounds = radius_m, spec.bounds
        self.raster: np.ndarray | None = None
        """Lazily built: upper bounds of the obstacles' distance at the raster's cell centres."""

    def _index_boxes(self) -> None:
        """A uniform grid of ``_BUCKET_M`` buckets over the polygons' boxes: bucket b holds every
        polygon whose box overlaps it (sorted by bucket, ``bucket_poly[bucket_start[b]:bucket_start[b + 1]]``).
        A point query meets only its bucket's polygons: a superset of the boxes that hold it."""
        if not len(self.polys):
            self.bucket_origin, self.bucket_shape = np.zeros(2), (1, 1)
            self.bucket_start, self.bucket_poly = np.zeros(2, dtype=np.intp), np.zeros(0, dtype=np.intp)
            return
        self.bucket_origin = self.poly_lo.min(axis=0)
        top = np.floor((self.poly_hi.max(axis=0) - self.bucket_origin) / _BUCKET_M).astype(np.intp)
        self.bucket_shape = (int(top[0]) + 1, int(top[1]) + 1)
        lo = np.floor((self.poly_lo - self.bucket_origin) / _BUCKET_M).astype(np.intp)
        hi = np.floor((self.poly_hi - self.bucket_origin) / _BUCKET_M).astype(np.intp)
        nx, ny = hi[:, 0] - lo[:, 0] + 1, hi[:, 1] - lo[:, 1] + 1
        count = nx * ny
        poly = np.repeat(np.arange(len(self.polys)), count)
        k = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
        bx, by = lo[poly, 0] + k // ny[poly], lo[poly, 1] + k % ny[poly]
        bucket = bx * self.bucket_shape[1] + by
        order = np.argsort(bucket, kind="stable")
        self.bucket_poly = poly[order]
        self.bucket_start = np.searchsorted(bucket[order], np.arange(self.bucket_shape[0] * self.bucket_shape[1] + 1))

    def _near_points(self, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(point, polygon) index pairs for every polygon whose box may hold the point (its bucket's)."""
        b = np.floor((pts - self.bucket_origin) / _BUCKET_M).astype(np.intp)
        inside = (b[:, 0] >= 0) & (b[:, 0] < self.bucket_shape[0]) & (b[:, 1] >= 0) & (b[:, 1] < self.bucket_shape[1])
        item = np.nonzero(inside)[0]
        bucket = b[item, 0] * self.bucket_shape[1] + b[item, 1]
        first, count = self.bucket_start[bucket], self.bucket_start[bucket + 1] - self.bucket_start[bucket]
        rep = np.repeat(np.arange(len(item)), count)
        k = np.arange(int(count.sum())) - np.repeat(np.cumsum(count) - count, count)
        poly = self.bucket_poly[first[rep] + k]
        p = pts[item[rep]]
        hit = np.all((p >= self.poly_lo[poly]) & (p <= self.poly_hi[poly]), axis=1)
        return item[rep][hit], poly[hit]

    def _near(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(item, polygon) index pairs whose boxes overlap, for items with boxes [lo_e, hi_e]."""
        items, polys = [], []
        for k in range(0, len(lo), _CHUNK):  # (chunk, P) box tests keep the memory bounded
            lo_k, hi_k = lo[k : k + _CHUNK], hi[k : k + _CHUNK]
            hit = lo_k[:, 0, None] <= self.poly_hi[None, :, 0]  # 2-D compares: no (chunk, P, 2) arrays
            hit &= lo_k[:, 1, None] <= self.poly_hi[None, :, 1]
            hit &= hi_k[:, 0, None] >= self.poly_lo[None, :, 0]
            hit &= hi_k[:, 1, None] >= self.poly_lo[None, :, 1]
            e, p = np.nonzero(hit)
            items.append(e + k)
            polys.append(p)
        return np.concatenate(items), np.concatenate(polys)

    def _rows(self, poly: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Each pair's half-planes flattened: (rows h, first row of each pair, pair of each row)."""
        count = self.sizes[poly]
        first = np.cumsum(count) - count
        pair = np.repeat(np.arange(len(poly)), count)
        return np.arange(int(count.sum())) - first[pair] + self.starts[poly][pair], first, pair

    def free(self, pts: np.ndarray, owner: np.ndarray | None = None) -> np.ndarray:
        """(N,) whether each point lies in the shrunk bounds and strictly inside no grown obstacle
        (max_h f_h(p) < -ε over some polygon's half-planes, f_h = n_h · p - c_h).

        ``owner`` (optional, (N,)) names for each point a grown polygon on whose boundary it lies:
        the graph asks this for every grown vertex (tens of thousands on an imported map), and the
        polygon owning a vertex cannot hold it strictly inside (the two edges through the vertex
        give f_h = 0 up to rounding, about 1e-14 ≪ ε), so that pair is not tested. Grown
        rectangles are then settled by the point's distance to the rectangle
        (:meth:`_rect_point_sieve`); only the pairs it leaves get the half-plane test."""
        if len(pts) > _SEGMENT_CHUNK:  # bounded memory, as in clear()
            return np.concatenate([self.free(pts[k : k + _SEGMENT_CHUNK], None if owner is None else owner[k : k + _SEGMENT_CHUNK])
                                   for k in range(0, len(pts), _SEGMENT_CHUNK)])
        xmin, ymin, xmax, ymax = self.box
        ok = (pts[:, 0] >= xmin - EPS_M) & (pts[:, 0] <= xmax + EPS_M)
        ok &= (pts[:, 1] >= ymin - EPS_M) & (pts[:, 1] <= ymax + EPS_M)
        if len(self.polys) and len(pts):
            item, poly = self._near_points(pts)
            if owner is not None:
                other = poly != owner[item]
                item, poly = item[other], poly[other]
            if self.has_core.any():
                item, poly = self._rect_point_sieve(pts, item, poly, ok)
                item, poly = item[ok[item]], poly[ok[item]]
            ok[self._inside(pts, item, poly)] = False
        return ok

    def _inside(self, pts: np.ndarray, item: np.ndarray, poly: np.ndarray) -> np.ndarray:
        """The points pts[item_k] that lie strictly inside grown polygon poly_k (max_h f_h < -ε):
        the exact test of :meth:`free`, one (point, polygon) pair at a time."""
        if not len(item):
            return item
        rows, first, pair = self._rows(poly)
        p = pts[item[pair]]
        f = p[:, 0] * self.normals[rows, 0] + p[:, 1] * self.normals[rows, 1] - self.offsets[rows]
        inside = np.maximum.reduceat(f, first) < -EPS_M  # f < 0 inside half-plane h
        return item[inside]

    def _rect_point_sieve(self, pts: np.ndarray, item: np.ndarray, poly: np.ndarray, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Settle (point, grown rectangle) pairs of :meth:`free` by the point's distance δ to the
        rectangle R, as :meth:`_rect_distance_sieve` does for segments: R ⊕ D(r) ⊆ G ⊆ R ⊕ D(r')
        with r' = r / cos(π/N) (the grown vertices' rounding to 1e-12 and the half-planes' own
        rounding, about 1e-13 for coordinates of hundreds of metres, are far inside both margins).
        If δ < r - 1e-6, the point lies more than 1e-6 (> ε) deep in G: it is not free. If 0 < δ and
        δ >= r' - ε/2, it lies at most ε/2 deep in G, so some f_h >= -ε/2 and G does not hold it
        strictly: the pair is dropped. Only the pairs in between (a band of r' - r, 1 mm for
        r = 0.2 m, around the grown rectangle's boundary) stay for the half-plane test: 5 numbers
        per pair instead of the 36 half-planes of a grown rectangle."""
        rect = self.has_core[poly]
        e, j = item[rect], poly[rect]
        p = pts[e]
        gap = np.linalg.norm(np.maximum(np.maximum(self.rect_lo[j] - p, p - self.rect_hi[j]), 0.0), axis=1)
        outer = self.radius_m / math.cos(math.pi / ARC_SIDES)
        settled_free = (gap > 0) & (gap >= outer - EPS_M / 2)
        blocked = gap < self.radius_m - 1e-6
        ok[e[blocked]] = False
        keep = np.ones(len(item), dtype=bool)
        keep[np.nonzero(rect)[0][settled_free | blocked]] = False
        return item[keep], poly[keep]

    def clear(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(E,) whether each segment a_e b_e (endpoints free) crosses no grown obstacle's interior.

        Many segments are first sieved by :meth:`_surely_blocked` (a segment it marks is blocked
        for the exact test too), and the rest get the exact test, :meth:`_clear_exact`."""
        if len(a) > _SEGMENT_CHUNK:  # bounded memory: the exact test's rows grow with polygons x segments
            return np.concatenate([self.clear(a[k : k + _SEGMENT_CHUNK], b[k : k + _SEGMENT_CHUNK])
                                   for k in range(0, len(a), _SEGMENT_CHUNK)])
        if len(a) < _RASTER_MIN_SEGMENTS or not len(self.polys) or self.radius_m <= 4 * _RASTER_M:
            return self._clear_exact(a, b)
        ok = ~self._surely_blocked(a, b)
        rest = np.nonzero(ok)[0]
        ok[rest] = self._clear_exact(a[rest], b[rest])
        return ok

    def _build_raster(self) -> np.ndarray:
        """(nx, ny) upper bounds u_c of the distance from cell centre c to the nearest obstacle:
        the distance to the nearest centre that lies in an obstacle (scipy's exact Euclidean
        distance transform); inf where no centre lies in one."""
        from scipy import ndimage  # local: only a planner over many obstacles needs it

        xmin, ymin, xmax, ymax = self.bounds
        self.raster_origin = np.array([xmin, ymin])
        nx, ny = max(1, math.ceil((xmax - xmin) / _RASTER_M)), max(1, math.ceil((ymax - ymin) / _RASTER_M))
        inside = np.zeros((nx, ny), dtype=bool)
        xs, ys = xmin + (np.arange(nx) + 0.5) * _RASTER_M, ymin + (np.arange(ny) + 0.5) * _RASTER_M
        # Each obstacle's box of centres, all at once: [i0, i1) the centres with x0 <= x <= x1.
        i0s, i1s = np.searchsorted(xs, self.rect_lo[:, 0]), np.searchsorted(xs, self.rect_hi[:, 0], side="right")
        j0s, j1s = np.searchsorted(ys, self.rect_lo[:, 1]), np.searchsorted(ys, self.rect_hi[:, 1], side="right")
        for poly, is_rect, i0, i1, j0, j1 in zip(self.obstacles, self.has_core.tolist(), i0s.tolist(), i1s.tolist(), j0s.tolist(), j1s.tolist()):
            if i0 >= i1 or j0 >= j1:
                continue
            if is_rect:  # every centre of an axis-aligned rectangle's box is in it: the edge test below says so too
                inside[i0:i1, j0:j1] = True
                continue
            gx, gy = np.meshgrid(xs[i0:i1], ys[j0:j1], indexing="ij")
            e = np.roll(poly, -1, axis=0) - poly  # CCW: inside is left of every edge
            cross = e[:, 0, None, None] * (gy - poly[:, 1, None, None]) - e[:, 1, None, None] * (gx - poly[:, 0, None, None])
            inside[i0:i1, j0:j1] |= np.all(cross >= 0, axis=0)
        if not inside.any():
            return np.full((nx, ny), np.inf)
        return np.asarray(ndimage.distance_transform_edt(~inside), dtype=np.float64) * _RASTER_M

    def _surely_blocked(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(E,) segments proven to cross a grown obstacle's interior: a point p on the segment
        whose obstacle distance is below r - 1e-6 lies inside the obstacle grown by the disc,
        which lies inside the grown polygon (module docstring), so the exact test blocks it too.
        The distance is bounded above by |p - c| + u_c for p's raster cell c (1-Lipschitz).
        Points every 0.5 m first, then every 0.1 m on the segments still open."""
        if self.raster is None:
            self.raster = self._build_raster()
        raster, nx, ny = self.raster, self.raster.shape[0], self.raster.shape[1]
        out = np.zeros(len(a), dtype=bool)
        limit = self.radius_m - 1e-6
        for spacing in (0.5, 0.1):
            todo = np.nonzero(~out)[0]
            count = np.ceil(np.linalg.norm(b[todo] - a[todo], axis=1) / spacing).astype(np.intp) + 1
            edges = np.concatenate([[0], np.cumsum(count)])
            k0 = 0
            while k0 < len(todo):  # chunks of about 400k sample points
                k1 = int(np.searchsorted(edges, edges[k0] + 400_000, side="right")) - 1
                k1 = max(k1, k0 + 1)
                seg = np.repeat(np.arange(k0, k1), count[k0:k1])
                step = np.arange(len(seg)) - (edges[seg] - edges[k0])
                t = step / np.maximum(count[seg] - 1, 1)
                e = todo[seg]
                p = a[e] + t[:, None] * (b[e] - a[e])
                cell = np.floor((p - self.raster_origin) / _RASTER_M).astype(np.intp)
                ci, cj = np.clip(cell[:, 0], 0, nx - 1), np.clip(cell[:, 1], 0, ny - 1)
                centre = self.raster_origin + (np.stack([ci, cj], axis=1) + 0.5) * _RASTER_M
                upper = np.linalg.norm(p - centre, axis=1) + raster[ci, cj]
                out[np.unique(e[upper < limit])] = True
                k0 = k1
        return out

    def _rect_distance_sieve(
        self, a: np.ndarray, b: np.ndarray, item: np.ndarray, poly: np.ndarray, ok: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Settle (segment, grown rectangle) pairs by the segment's distance δ to the rectangle R:
        R ⊕ D(r) ⊆ G ⊆ R ⊕ D(r') with r' = r / cos(π/N). If 0 < δ and δ >= r' - ε/2, no point of
        the segment lies deeper than ε/2 in G, so Cyrus-Beck (which needs depth > ε) passes it: the
        pair is dropped. If δ < r - 1e-6, a point of the segment lies 1e-6 deep in G, and not at an
        end (the ends are free): the segment is blocked. Only the pairs in between stay; a segment
        along a wall's grown face (δ = r') no longer costs a Cyrus-Beck per rectangle it passes."""
        rect = self.has_core[poly]
        e, j = item[rect], poly[rect]
        lo, hi = self.rect_lo[j], self.rect_hi[j]
        pa, pb = a[e], b[e]
        d = pb - pa
        apart = _slab_span(pa, d, lo, hi) < 0
        box_a = np.linalg.norm(np.maximum(np.maximum(lo - pa, pa - hi), 0.0), axis=1)
        box_b = np.linalg.norm(np.maximum(np.maximum(lo - pb, pb - hi), 0.0), axis=1)
        gap = np.minimum(box_a, box_b)
        dd = np.maximum(np.einsum("nk,nk->n", d, d), 1e-300)
        for cx, cy in ((lo[:, 0], lo[:, 1]), (hi[:, 0], lo[:, 1]), (hi[:, 0], hi[:, 1]), (lo[:, 0], hi[:, 1])):
            t = np.clip(((cx - pa[:, 0]) * d[:, 0] + (cy - pa[:, 1]) * d[:, 1]) / dd, 0.0, 1.0)
            gap = np.minimum(gap, np.hypot(pa[:, 0] + t * d[:, 0] - cx, pa[:, 1] + t * d[:, 1] - cy))
        gap = np.where(apart, gap, 0.0)
        outer = self.radius_m / math.cos(math.pi / ARC_SIDES)
        settled_clear = apart & (gap > 0) & (gap >= outer - EPS_M / 2)
        blocked = gap < self.radius_m - 1e-6
        ok[e[blocked]] = False
        keep = np.ones(len(item), dtype=bool)
        keep[np.nonzero(rect)[0][settled_clear | blocked]] = False
        return item[keep], poly[keep]

    def _clear_exact(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """:meth:`clear` by Cyrus-Beck: on a_e + t d_e, half-plane h holds strictly where
        f_h(t) = α_eh + t β_eh < -ε; the segment enters polygon j's interior iff max_h lower
        bound < min_h upper bound in [0, 1]."""
        ok = np.ones(len(a), dtype=bool)
        if not len(self.polys) or not len(a):
            return ok
        item, poly = self._near(np.minimum(a, b), np.maximum(a, b))
        span = _slab_span(a[item], b[item] - a[item], self.poly_lo[poly], self.poly_hi[poly])
        item, poly = item[span >= 0], poly[span >= 0]  # the segment crosses the polygon's box
        core = self.has_core[poly]
        through = _slab_span(a[item[core]], b[item[core]] - a[item[core]], self.core_lo[poly[core]], self.core_hi[poly[core]])
        ok[item[core][through > 2 * EPS_M]] = False
        item, poly = item[ok[item]], poly[ok[item]]
        if self.has_core.any():  # grown rectangles: their distance to the segment decides most pairs
            item, poly = self._rect_distance_sieve(a, b, item, poly, ok)
        item, poly = item[ok[item]], poly[ok[item]]  # Cyrus-Beck for the segments still open
        if not len(item):
            return ok
        rows, first, pair = self._rows(poly)
        e = item[pair]
        d = b[e] - a[e]
        nx, ny = self.normals[rows, 0], self.normals[rows, 1]
        alpha = a[e, 0] * nx + a[e, 1] * ny - self.offsets[rows] + EPS_M  # want alpha + t beta < 0
        beta = d[:, 0] * nx + d[:, 1] * ny
        with np.errstate(divide="ignore", invalid="ignore"):
            t = -alpha / beta
        lo = np.where(beta < 0, t, np.where((beta == 0) & (alpha >= 0), np.inf, -np.inf))
        hi = np.where(beta > 0, t, np.where((beta == 0) & (alpha >= 0), -np.inf, np.inf))
        t_lo = np.maximum(np.maximum.reduceat(lo, first), 0.0)
        t_hi = np.minimum(np.minimum.reduceat(hi, first), 1.0)
        seg_len = np.maximum(np.linalg.norm(b[item] - a[item], axis=1), EPS_M)
        ok[item[(t_hi - t_lo) * seg_len > EPS_M]] = False
        return ok


def _slab_span(a: np.ndarray, d: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(N,) length (m) of segment a_n + t d_n, t in [0, 1], inside the box [lo_n, hi_n]; negative
    when it misses (slabs; along an axis with d = 0, inside iff lo <= a <= hi)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t0, t1 = (lo - a) / d, (hi - a) / d
    flat, within = d == 0, (lo <= a) & (a <= hi)
    enter_k = np.where(flat, np.where(within, -np.inf, np.inf), np.minimum(t0, t1))
    leave_k = np.where(flat, np.where(within, np.inf, -np.inf), np.maximum(t0, t1))
    enter = np.maximum(enter_k.max(axis=1), 0.0)
    leave = np.minimum(leave_k.min(axis=1), 1.0)
    gap = leave - enter
    with np.errstate(invalid="ignore"):  # a miss may be -inf; only gaps >= 0 are scaled
        return np.where(gap >= 0, gap * np.linalg.norm(d, axis=1), gap)


class _Graph:
    """Visibility graph between the grown obstacles' free vertices, for one (map, r)."""

    def __init__(self, spec: MapSpec, radius_m: float) -> None:
        self.space = _Free(spec, radius_m)
        verts, prev, nxt = [], [], []
        for poly in self.space.polys:
            verts.append(poly)
            prev.append(np.concatenate([poly[-1:], poly[:-1]]))
            nxt.append(np.concatenate([poly[1:], poly[:1]]))
        all_v = np.concatenate(verts) if verts else np.zeros((0, 2))
        owner = np.repeat(np.arange(len(verts)), [len(v) for v in verts]).astype(np.intp)
        keep = self.space.free(all_v, owner)  # a vertex lies on its own polygon's boundary
        if verts:
            keep[np.nonzero(keep)[0][self._flat(all_v[keep], owner[keep])]] = False
        self.nodes = all_v[keep]
        self.to_prev = (np.concatenate(prev) if prev else np.zeros((0, 2)))[keep] - self.nodes
        self.to_next = (np.concatenate(nxt) if nxt else np.zeros((0, 2)))[keep] - self.nodes
        n = len(self.nodes)
        self.adj: list[list[tuple[int, float]]] = [[] for _ in range(n)]
        for i, j in _tangent_pairs(self.nodes, self.to_prev, self.to_next):
            ok = self.space.clear(self.nodes[i], self.nodes[j])
            for u, v in zip(i[ok].tolist(), j[ok].tolist()):
                w = math.dist(self.nodes[u], self.nodes[v])
                self.adj[u].append((v, w))
                self.adj[v].append((u, w))

    def _flat(self, nodes: np.ndarray, owner: np.ndarray) -> np.ndarray:
        """(N,) whether each free vertex touches another grown polygon so that, at the vertex,
        the two polygons together fill at least a half-plane: there the free space is flat or
        concave, and a shortest path never bends at a point where the free space is not reflex
        (module docstring), so the vertex is no node. An imported map's rectangles meet along
        shared sides, and their grown corners there would otherwise be thousands of idle nodes."""
        out = np.zeros(len(nodes), dtype=bool)
        space = self.space
        item, poly = space._near_points(nodes)
        other = owner[item] != poly
        item, poly = item[other], poly[other]
        if not len(item):
            return out
        rows, first, pair = space._rows(poly)
        p = nodes[item[pair]]
        f = p[:, 0] * space.normals[rows, 0] + p[:, 1] * space.normals[rows, 1] - space.offsets[rows]
        touching = np.maximum.reduceat(f, first) <= 1e-7  # in the closed polygon
        for k, b in zip(item[touching].tolist(), poly[touching].tolist()):
            if out[k]:
                continue
            a_start, a_span = _cone_arc(self._own_polygon(owner[k], nodes[k]))
            b_start, b_span = _cone_arc(_local_cone(space.polys[b], nodes[k]))
            out[k] = _arc_union(a_start, a_span, b_start, b_span) >= math.pi - 1e-9
        return out

    def _own_polygon(self, j: int, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(to_next, to_prev) of vertex ``v`` of grown polygon ``j``."""
        return _local_cone(self.space.polys[j], v)

    def _tangent(self, idx: np.ndarray, other: np.ndarray) -> np.ndarray:
        """Whether the line from node idx_e to point other_e is tangent to the node's polygon there
        (both polygon neighbours on one side): only such edges can lie on a shortest path."""
        return _cone(other - self.nodes[idx], self.to_prev[idx], self.to_next[idx])

    def links(self, p: np.ndarray) -> list[tuple[int, float]]:
        """(node, distance) for every node visible from the free point p along a tangent."""
        n = len(self.nodes)
        if n == 0:
            return []
        idx = np.arange(n)
        cand = idx[self._tangent(idx, np.broadcast_to(p, (n, 2)))]
        ok = self.space.clear(np.broadcast_to(p, (len(cand), 2)), self.nodes[cand])
        return [(int(k), math.dist(p, self.nodes[k])) for k in cand[ok]]


def _local_cone(poly: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The directions (to_next, to_prev) that bound convex CCW ``poly``'s interior at the boundary
    point ``v``: its neighbours' directions at a vertex, (e, -e) on the interior of an edge e."""
    gap = np.linalg.norm(poly - v, axis=1)
    k = int(np.argmin(gap))
    if gap[k] <= 1e-7:
        return poly[(k + 1) % len(poly)] - poly[k], poly[k - 1] - poly[k]
    e = np.roll(poly, -1, axis=0) - poly
    cross = e[:, 0] * (v[1] - poly[:, 1]) - e[:, 1] * (v[0] - poly[:, 0])
    k = int(np.argmin(np.abs(cross) / np.linalg.norm(e, axis=1)))  # the edge v lies on
    return e[k], -e[k]


def _cone_arc(cone: tuple[np.ndarray, np.ndarray]) -> tuple[float, float]:
    """(start angle, span) of the interior cone from to_next counter-clockwise to to_prev."""
    to_next, to_prev = cone
    start = math.atan2(float(to_next[1]), float(to_next[0]))
    span = (math.atan2(float(to_prev[1]), float(to_prev[0])) - start) % (2 * math.pi)
    return start, span


def _arc_union(a0: float, a_span: float, b0: float, b_span: float) -> float:
    """The angle the union of two arcs of the circle covers when they meet (0.0 when they do not)."""
    tol = 1e-9
    d = (b0 - a0) % (2 * math.pi)
    if d <= a_span + tol:
        return min(2 * math.pi, max(a_span, d + b_span))
    d = (a0 - b0) % (2 * math.pi)
    if d <= b_span + tol:
        return min(2 * math.pi, max(b_span, d + a_span))
    return 0.0


def _cone(d: np.ndarray, to_prev: np.ndarray, to_next: np.ndarray) -> np.ndarray:
    """(d × to_prev)(d × to_next) >= 0 row by row: both neighbours of a vertex on one side of d."""
    side_p = d[:, 0] * to_prev[:, 1] - d[:, 1] * to_prev[:, 0]
    side_n = d[:, 0] * to_next[:, 1] - d[:, 1] * to_next[:, 0]
    return side_p * side_n >= -1e-12


def _tangent_pairs(
    nodes: np.ndarray, to_prev: np.ndarray, to_next: np.ndarray, block: int = 1 << 20
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Every pair i < j of nodes whose line is tangent at both ends, i.e. :func:`_cone` holds at i
    and at j for d = p_j - p_i (d_ji = -d_ij, and the sign cancels in the cone test), in blocks of
    rows i, ordered by i then j.

    The arithmetic is :func:`_cone`'s, operation for operation, so the answers are the same; only
    the work is less. All n²/2 pairs are tested at i (a map's few thousand nodes give millions),
    a block of about ``block`` pairs at a time: rows i0..i1 against the columns j > i0 by
    broadcasting, with no gathered copy of each pair's coordinates. The test at j then runs only
    on the pairs that pass at i: a grown vertex's tangent directions are two wedges of its
    exterior angle (2π/32 at a grown rectangle's vertex), so about 6 % of them."""
    n = len(nodes)
    x, y = np.ascontiguousarray(nodes[:, 0]), np.ascontiguousarray(nodes[:, 1])
    px, py = np.ascontiguousarray(to_prev[:, 0]), np.ascontiguousarray(to_prev[:, 1])
    qx, qy = np.ascontiguousarray(to_next[:, 0]), np.ascontiguousarray(to_next[:, 1])
    i0 = 0
    while i0 < n - 1:
        i1 = min(n - 1, i0 + max(1, block // (n - 1 - i0)))
        rows = slice(i0, i1)
        dx = x[None, i0 + 1 :] - x[rows, None]  # column c is node j = i0 + 1 + c
        dy = y[None, i0 + 1 :] - y[rows, None]
        side_p = dx * py[rows, None] - dy * px[rows, None]
        side_n = dx * qy[rows, None] - dy * qx[rows, None]
        hit = side_p * side_n >= -1e-12
        hit &= np.arange(n - 1 - i0)[None, :] >= np.arange(i1 - i0)[:, None]  # j > i
        r, c = np.nonzero(hit)
        i, j = r + i0, c + i0 + 1
        dx_ij, dy_ij = dx[r, c], dy[r, c]
        at_j = (dx_ij * py[j] - dy_ij * px[j]) * (dx_ij * qy[j] - dy_ij * qx[j]) >= -1e-12
        yield i[at_j], j[at_j]
        i0 = i1


@lru_cache(maxsize=32)
def _graph(spec: MapSpec, radius_m: float) -> _Graph:
    return _Graph(spec, radius_m)


def shortest_path(spec: MapSpec, start: Point, goal: Point, radius_m: float) -> list[Point] | None:
    """The shortest feasible path [start, corner, ..., goal] of a disc of ``radius_m``, or None
    when the goal is unreachable or start or goal is itself in collision (see the module docstring)."""
    if not (math.isfinite(radius_m) and radius_m > 0):
        raise ValueError(f"shortest_path: radius_m must be finite and > 0, got {radius_m!r}")
    graph = _graph(spec, float(radius_m))
    s, g = np.asarray(start, dtype=np.float64), np.asarray(goal, dtype=np.float64)
    if not graph.space.free(np.stack([s, g])).all():
        return None
    if graph.space.clear(s[None], g[None])[0]:
        return [(float(s[0]), float(s[1])), (float(g[0]), float(g[1]))]
    n = len(graph.nodes)
    goal_links = dict(graph.links(g))  # node -> distance to the goal
    dist = {-1: 0.0}  # -1 is the start, n the goal
    back: dict[int, int] = {}
    heap: list[tuple[float, int]] = [(0.0, -1)]
    while heap:
        d_u, u = heapq.heappop(heap)
        if u == n:
            return _trace(back, graph.nodes, s, g)
        if d_u > dist.get(u, math.inf):
            continue
        edges = graph.links(s) if u == -1 else graph.adj[u] + ([(n, goal_links[u])] if u in goal_links else [])
        for v, w in edges:
            if d_u + w < dist.get(v, math.inf) - 1e-15:
                dist[v], back[v] = d_u + w, u
                heapq.heappush(heap, (d_u + w, v))
    return None


def _trace(back: dict[int, int], nodes: np.ndarray, s: np.ndarray, g: np.ndarray) -> list[Point]:
    n = len(nodes)
    order, u = [], n
    while u != -1:
        order.append(u)
        u = back[u]
    pts = [s] + [nodes[k] for k in reversed(order[1:])] + [g]
    return [(float(p[0]), float(p[1])) for p in pts]


def line_of_sight(spec: MapSpec, a: Point, b: Point) -> bool:
    """Whether the segment a b crosses no obstacle's interior (a point's view, the robot's size
    ignored; the bounds are convex, so a segment between points inside them stays inside)."""
    return bool(_bare(spec).clear(np.asarray([a], dtype=np.float64), np.asarray([b], dtype=np.float64))[0])


@lru_cache(maxsize=32)
def _bare(spec: MapSpec) -> _Free:
    return _Free(spec, 0.0)  # radius 0: the hull of each vertex's repeats is the obstacle itself


def path_length(path: list[Point]) -> float:
    """Σ_i |p_{i+1} - p_i| of a polyline."""
    return float(sum(math.dist(a, b) for a, b in zip(path, path[1:])))


def shortest_path_length(spec: MapSpec, start: Point, goal: Point, radius_m: float) -> float | None:
    """Length in metres of :func:`shortest_path`, or None when there is none.

    >>> from scenaug.common.maps.catalog import MapSpec
    >>> room = MapSpec("room", (0.0, 0.0, 4.0, 4.0), (), ())
    >>> shortest_path_length(room, (1.0, 1.0), (3.0, 1.0), 0.2)
    2.0
    """
    return _length(spec, (float(start[0]), float(start[1])), (float(goal[0]), float(goal[1])), float(radius_m))


@lru_cache(maxsize=4096)
def _length(spec: MapSpec, start: Point, goal: Point, radius_m: float) -> float | None:
    """Cached: a pair generator checks a pair's path, then its writer stores the same length."""
    path = shortest_path(spec, start, goal, radius_m)
    return None if path is None else path_length(path)


def optimal_length(spec: MapSpec, task: Task, robot_radius_m: float = ROBOT_RADIUS_M) -> float:
    """The task's shortest feasible path length; MapError when the goal is unreachable."""
    length = shortest_path_length(spec, task.start_xy, task.goal_xy, robot_radius_m)
    if length is None:
        raise MapError(f"map {spec.name}: task {task.name}: goal {task.goal_xy} unreachable from {task.start_xy}")
    return length
