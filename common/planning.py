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

from scenaug.common.maps import MapSpec, Point

ARC_SIDES = 32
"""Sides of the polygon that stands for the robot's disc (see the module docstring)."""
EPS_M = 1e-9
"""Geometric tolerance: a segment touching a grown obstacle's boundary is free."""
_CHUNK = 4096
"""Queries box-tested against every polygon at once."""


def inflate(poly: np.ndarray, radius_m: float, sides: int = ARC_SIDES) -> np.ndarray:
    """The convex polygon P ⊕ Q_N (CCW, (V, 2)) for a convex CCW polygon P: every vertex of P
    plus every vertex q_k = r / cos(π/N) · (cos 2πk/N, sin 2πk/N) of Q_N, convex hull."""
    k = np.arange(sides)
    ring = radius_m / math.cos(math.pi / sides) * np.stack([np.cos(2 * np.pi * k / sides), np.sin(2 * np.pi * k / sides)], 1)
    return convex_hull((poly[:, None, :] + ring[None, :, :]).reshape(-1, 2))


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
        self.polys = [inflate(np.asarray(p, dtype=np.float64), radius_m) for p in spec.obstacles]
        normals, offsets, starts = [], [], [0]
        for poly in self.polys:
            e = np.roll(poly, -1, axis=0) - poly
            n = np.stack([e[:, 1], -e[:, 0]], 1) / np.linalg.norm(e, axis=1)[:, None]  # outward for CCW
            normals.append(n)
            offsets.append(np.einsum("vk,vk->v", n, poly))
            starts.append(starts[-1] + len(poly))
        self.normals = np.concatenate(normals) if normals else np.zeros((0, 2))
        self.offsets = np.concatenate(offsets) if offsets else np.zeros(0)
        self.starts = np.array(starts)
        self.sizes = np.diff(self.starts)
        self.poly_lo = np.array([p.min(axis=0) for p in self.polys]).reshape(-1, 2) - EPS_M
        self.poly_hi = np.array([p.max(axis=0) for p in self.polys]).reshape(-1, 2) + EPS_M
        # An axis-aligned rectangle obstacle lies inside its grown polygon: a segment through the
        # rectangle shrunk by 2ε (for more than 2ε) is blocked, which a slab test shows cheaply.
        rect = [len(q) == 4 and len({x for x, _ in q}) == 2 and len({y for _, y in q}) == 2 for q in spec.obstacles]
        self.has_core = np.array(rect, dtype=bool)
        self.core_lo = np.array([np.min(q, axis=0) for q in spec.obstacles]).reshape(-1, 2) + 2 * EPS_M
        self.core_hi = np.array([np.max(q, axis=0) for q in spec.obstacles]).reshape(-1, 2) - 2 * EPS_M

    def _near(self, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(item, polygon) index pairs whose boxes overlap, for items with boxes [lo_e, hi_e]."""
        items, polys = [], []
        for k in range(0, len(lo), _CHUNK):  # (chunk, P) box tests keep the memory bounded
            hit = np.all(lo[k : k + _CHUNK, None, :] <= self.poly_hi[None], axis=2)
            hit &= np.all(hi[k : k + _CHUNK, None, :] >= self.poly_lo[None], axis=2)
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

    def free(self, pts: np.ndarray) -> np.ndarray:
        """(N,) whether each point lies in the shrunk bounds and strictly inside no grown obstacle."""
        xmin, ymin, xmax, ymax = self.box
        ok = (pts[:, 0] >= xmin - EPS_M) & (pts[:, 0] <= xmax + EPS_M)
        ok &= (pts[:, 1] >= ymin - EPS_M) & (pts[:, 1] <= ymax + EPS_M)
        if len(self.polys) and len(pts):
            item, poly = self._near(pts, pts)
            rows, first, pair = self._rows(poly)
            if len(item):
                p = pts[item[pair]]
                f = p[:, 0] * self.normals[rows, 0] + p[:, 1] * self.normals[rows, 1] - self.offsets[rows]
                inside = np.maximum.reduceat(f, first) < -EPS_M  # f < 0 inside half-plane h
                ok[item[inside]] = False
        return ok

    def clear(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """(E,) whether each segment a_e b_e (endpoints free) crosses no grown obstacle's interior.

        Cyrus-Beck: on a_e + t d_e, half-plane h holds strictly where f_h(t) = α_eh + t β_eh < -ε;
        the segment enters polygon j's interior iff max_h lower bound < min_h upper bound in [0, 1]."""
        ok = np.ones(len(a), dtype=bool)
        if not len(self.polys) or not len(a):
            return ok
        item, poly = self._near(np.minimum(a, b), np.maximum(a, b))
        span = _slab_span(a[item], b[item] - a[item], self.poly_lo[poly], self.poly_hi[poly])
        item, poly = item[span >= 0], poly[span >= 0]  # the segment crosses the polygon's box
        core = self.has_core[poly]
        through = _slab_span(a[item[core]], b[item[core]] - a[item[core]], self.core_lo[poly[core]], self.core_hi[poly[core]])
        ok[item[core][through > 2 * EPS_M]] = False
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
            prev.append(np.roll(poly, 1, axis=0))
            nxt.append(np.roll(poly, -1, axis=0))
        all_v = np.concatenate(verts) if verts else np.zeros((0, 2))
        keep = self.space.free(all_v)
        self.nodes = all_v[keep]
        self.to_prev = (np.concatenate(prev) if prev else np.zeros((0, 2)))[keep] - self.nodes
        self.to_next = (np.concatenate(nxt) if nxt else np.zeros((0, 2)))[keep] - self.nodes
        n = len(self.nodes)
        self.adj: list[list[tuple[int, float]]] = [[] for _ in range(n)]
        for i, j in _pair_blocks(n):
            d = self.nodes[j] - self.nodes[i]
            # The line i-j must be tangent at both ends; d_ji = -d_ij, and the sign cancels in _cone.
            cand = _cone(d, self.to_prev[i], self.to_next[i]) & _cone(d, self.to_prev[j], self.to_next[j])
            i, j = i[cand], j[cand]
            ok = self.space.clear(self.nodes[i], self.nodes[j])
            for u, v in zip(i[ok].tolist(), j[ok].tolist()):
                w = math.dist(self.nodes[u], self.nodes[v])
                self.adj[u].append((v, w))
                self.adj[v].append((u, w))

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


def _cone(d: np.ndarray, to_prev: np.ndarray, to_next: np.ndarray) -> np.ndarray:
    """(d × to_prev)(d × to_next) >= 0 row by row: both neighbours of a vertex on one side of d."""
    side_p = d[:, 0] * to_prev[:, 1] - d[:, 1] * to_prev[:, 0]
    side_n = d[:, 0] * to_next[:, 1] - d[:, 1] * to_next[:, 0]
    return side_p * side_n >= -1e-12


def _pair_blocks(n: int, block: int = 1 << 20) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Every pair i < j of n nodes, in blocks of about ``block`` pairs (rows i, then j > i)."""
    i0 = 0
    while i0 < n - 1:
        i1 = i0 + 1
        while i1 < n - 1 and (i1 - i0 + 1) * (n - i1) <= block:
            i1 += 1
        rows = np.arange(i0, i1)
        i = np.repeat(rows, n - 1 - rows)
        j = np.arange(len(i)) - np.repeat(np.cumsum(n - 1 - rows) - (n - 1 - rows), n - 1 - rows) + i + 1
        yield i, j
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

    >>> from scenaug.common.maps import MapSpec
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
