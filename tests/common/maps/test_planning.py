"""The shortest-path planner: analytic answers on hand-made maps, feasibility and accuracy on the shipped maps."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scenaug.common.maps.catalog import BUILTIN_MAPS, load_map
from scenaug.common.maps.spec import MapSpec, Polygon
from scenaug.common.maps.planning import ARC_SIDES, line_of_sight, path_length, shortest_path, shortest_path_length

R = 0.2


def room(*obstacles: Polygon, size: float = 10.0) -> MapSpec:
    return MapSpec("room", (-size / 2, -size / 2, size / 2, size / 2), tuple(obstacles), ())


def square(cx: float, cy: float, half: float) -> Polygon:
    return ((cx - half, cy - half), (cx + half, cy - half), (cx + half, cy + half), (cx - half, cy + half))


def rect(x0: float, y0: float, x1: float, y1: float) -> Polygon:
    return ((x0, y0), (x1, y0), (x1, y1), (x0, y1))


def test_empty_room_is_the_straight_line() -> None:
    spec = room()
    assert shortest_path(spec, (-3.0, -2.0), (4.0, 1.5), R) == [(-3.0, -2.0), (4.0, 1.5)]
    assert shortest_path_length(spec, (-3.0, -2.0), (4.0, 1.5), R) == pytest.approx(math.hypot(7.0, 3.5), abs=1e-12)


def test_one_square_between_start_and_goal_gives_the_tangent_path() -> None:
    # Square [-a, a]^2, start (-d, 0), goal (d, 0): the path runs S -> tangent to the disc of
    # radius r about corner (-a, a) -> arc -> along y = a + r -> arc about (a, a) -> tangent -> G.
    a, d = 1.0, 3.0
    dist_c = math.hypot(d - a, a)  # |S - corner|
    heading = math.atan2(a, d - a) + math.asin(R / dist_c)  # of the tangent line; the arc turns by it
    expected = 2 * (math.sqrt(dist_c**2 - R**2) + R * heading) + 2 * a
    got = shortest_path_length(room(square(0.0, 0.0, a)), (-d, 0.0), (d, 0.0), R)
    assert got is not None
    assert expected <= got < expected + 0.002  # conservative (never shorter), within 2 mm
    # The error bound of the module docstring: Θ r (1 / cos(π/N) - 1), Θ = 2 · heading here.
    assert got - expected <= 2 * heading * R * (1 / math.cos(math.pi / ARC_SIDES) - 1) + 1e-9


def test_walled_off_goal_and_a_gap_too_narrow_are_unreachable() -> None:
    wall = rect(-0.1, -5.0, 0.1, 5.0)  # wall across the whole room
    assert shortest_path_length(room(wall), (-2.0, 0.0), (2.0, 0.0), R) is None
    # Two half walls leaving a gap of width w at y = 0: a 0.4 m robot passes 0.45, not 0.38.
    for w, passes in ((0.38, False), (0.45, True)):
        halves = (rect(-0.1, -5.0, 0.1, -w / 2), rect(-0.1, w / 2, 0.1, 5.0))
        length = shortest_path_length(room(*halves), (-2.0, 0.0), (2.0, 0.0), R)
        assert (length is not None) is passes, w
        if length is not None:
            assert length == pytest.approx(4.0, abs=1e-9)  # straight through the middle of the gap


def test_start_or_goal_in_collision_has_no_path() -> None:
    spec = room(square(0.0, 0.0, 1.0))
    assert shortest_path(spec, (0.0, 1.1), (3.0, 3.0), R) is None  # 0.1 m from the square
    assert shortest_path(spec, (3.0, 3.0), (4.9, 0.0), R) is None  # 0.1 m from the wall


@pytest.mark.slow
@pytest.mark.parametrize("map_name", BUILTIN_MAPS)
def test_paths_on_the_shipped_maps_are_feasible_and_within_a_centimetre(map_name: str) -> None:
    spec = load_map(map_name)
    for task in spec.tasks:
        path = shortest_path(spec, task.start_xy, task.goal_xy, R)
        assert path is not None
        dense = np.concatenate([np.linspace(p, q, max(2, int(math.dist(p, q) / 0.005))) for p, q in zip(path, path[1:])])
        assert float(spec.clearance(dense).min()) >= R - 1e-9  # the robot never touches anything
        # With the disc's *inscribed* N-gon (radius r cos(π/N) circumscribes it) the grown
        # obstacles lie inside the true ones: a lower bound on the true length.
        lower = shortest_path_length(spec, task.start_xy, task.goal_xy, R * math.cos(math.pi / ARC_SIDES))
        assert lower is not None
        assert lower <= path_length(path) < lower + 0.01


def test_bad_radius_is_a_clear_error() -> None:
    with pytest.raises(ValueError, match="radius_m must be finite and > 0"):
        shortest_path(room(), (0.0, 0.0), (1.0, 1.0), 0.0)


def test_line_of_sight_ignores_the_robot_size() -> None:
    spec = room(square(0.0, 0.0, 1.0))
    assert not line_of_sight(spec, (-3.0, 0.0), (3.0, 0.0))  # through the square
    assert line_of_sight(spec, (-3.0, 1.1), (3.0, 1.1))  # 0.1 m above it: seen, yet no robot passes
    assert shortest_path_length(spec, (-3.0, 1.1), (3.0, 1.1), R) > 6.0


def _plain_blocked(space: object, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Every segment against every grown polygon's half-planes (Cyrus-Beck, no pruning): the
    planner's test before it skipped the polygons whose box a segment misses."""
    from scenaug.common.maps.planning import EPS_M

    normals, offsets, starts = space.normals, space.offsets, space.starts  # type: ignore[attr-defined]
    d = b - a
    alpha = a @ normals.T - offsets + EPS_M
    beta = d @ normals.T
    with np.errstate(divide="ignore", invalid="ignore"):
        t = -alpha / beta
    lo = np.where(beta < 0, t, np.where((beta == 0) & (alpha >= 0), np.inf, -np.inf))
    hi = np.where(beta > 0, t, np.where((beta == 0) & (alpha >= 0), -np.inf, np.inf))
    t_lo = np.maximum(np.maximum.reduceat(lo, starts[:-1], axis=1), 0.0)
    t_hi = np.minimum(np.minimum.reduceat(hi, starts[:-1], axis=1), 1.0)
    return ((t_hi - t_lo) * np.maximum(np.linalg.norm(d, axis=1), EPS_M)[:, None] > EPS_M).any(axis=1)


@pytest.mark.slow
@pytest.mark.parametrize("radius", [0.0, R])
def test_pruned_segment_tests_equal_the_plain_test_on_many_touching_rectangles(radius: float) -> None:
    """An imported floor plan: touching and overlapping axis-aligned rectangles (the rectangle
    shortcut and the box pruning apply), segments between grown vertices (where the borderline
    cases are) and random points."""
    from scenaug.common.maps.planning import _Free

    rng = np.random.default_rng(11)
    cells = rng.random((16, 16)) < 0.3
    obstacles = tuple(rect(c * 0.5 - 4, r * 0.5 - 4, c * 0.5 - 3.5, r * 0.5 - 3.5) for r, c in zip(*np.nonzero(cells)))
    obstacles += (square(0.3, 0.2, 0.6), ((1.0, 1.0), (2.0, 1.5), (1.2, 2.4)))  # overlapping; a triangle
    space = _Free(room(*obstacles), radius)
    verts = np.concatenate(space.polys)
    pts = np.concatenate([verts[rng.integers(0, len(verts), 1500)], rng.uniform(-5, 5, (1500, 2))])
    a = pts[rng.permutation(len(pts))]
    b = np.concatenate([pts[rng.permutation(len(pts))][:1500], a[1500:] + rng.uniform(-0.8, 0.8, (1500, 2))])  # long, short
    b[::7] = a[::7] + np.array([0.7, 0.0])  # horizontal segments: the slabs' d = 0 case
    clear = space.clear(a, b)
    assert np.array_equal(clear, ~_plain_blocked(space, a, b))
    assert 0.1 < clear.mean() < 0.9  # both answers are common
    inside = np.maximum.reduceat(pts @ space.normals.T - space.offsets, space.starts[:-1], axis=1) < -1e-9
    box = space.box
    in_box = (pts[:, 0] >= box[0] - 1e-9) & (pts[:, 0] <= box[2] + 1e-9) & (pts[:, 1] >= box[1] - 1e-9) & (pts[:, 1] <= box[3] + 1e-9)
    assert np.array_equal(space.free(pts), in_box & ~inside.any(axis=1))


def _sieve_map() -> MapSpec:
    """Touching and overlapping axis-aligned rectangles (an imported floor plan's), a duplicate,
    a thin one, a triangle and a rotated square (these two get no rectangle sieve)."""
    rng = np.random.default_rng(23)
    cells = rng.random((8, 8)) < 0.4
    obstacles = tuple(rect(c * 0.5 - 2, r * 0.5 - 2, c * 0.5 - 1.5, r * 0.5 - 1.5) for r, c in zip(*np.nonzero(cells)))
    obstacles += (square(0.3, 0.2, 0.6), square(0.3, 0.2, 0.6), rect(3.0, -4.0, 3.03, -1.0))
    obstacles += (((1.0, 3.0), (2.0, 3.5), (1.2, 4.4)), ((-3.5, 3.0), (-3.0, 3.5), (-3.5, 4.0), (-4.0, 3.5)))
    return room(*obstacles)


def _plain_free(space: object, pts: np.ndarray) -> np.ndarray:
    """Every point against every grown polygon's half-planes, with the arithmetic of the exact
    test (f_h = p_x n_x + p_y n_y - c_h, inside where max_h f_h < -ε): no bucket index, no
    rectangle sieve, no owner skipped."""
    from scenaug.common.maps.planning import EPS_M

    normals, offsets, starts = space.normals, space.offsets, space.starts  # type: ignore[attr-defined]
    f = pts[:, 0, None] * normals[None, :, 0] + pts[:, 1, None] * normals[None, :, 1] - offsets[None, :]
    inside = (np.maximum.reduceat(f, starts[:-1], axis=1) < -EPS_M).any(axis=1)
    x0, y0, x1, y1 = space.box  # type: ignore[attr-defined]
    in_box = (pts[:, 0] >= x0 - EPS_M) & (pts[:, 0] <= x1 + EPS_M) & (pts[:, 1] >= y0 - EPS_M) & (pts[:, 1] <= y1 + EPS_M)
    return in_box & ~inside


@pytest.mark.parametrize("radius", [0.0, R, 0.35])
def test_point_sieve_agrees_with_the_half_plane_test_on_random_and_boundary_points(radius: float) -> None:
    """free()'s rectangle sieve and its skipping of a vertex's own polygon give the exact test's
    answer: on random points, on every grown vertex and points of the grown edges (with their
    owner), at the sieve's thresholds (distance r - 1e-6 and r' - ε/2 from a rectangle) and
    just around depth ε inside a grown edge, where the exact test itself flips."""
    from scenaug.common.maps.planning import EPS_M, _Free

    rng = np.random.default_rng(5)
    space = _Free(_sieve_map(), radius)
    outer = radius / math.cos(math.pi / ARC_SIDES)
    verts = np.concatenate(space.polys)
    owner = np.repeat(np.arange(len(space.polys)), space.sizes)
    nxt = np.arange(len(verts)) + 1
    nxt[space.starts[1:] - 1] = space.starts[:-1]
    t = rng.random(len(verts))[:, None]
    on_edge = verts + t * (verts[nxt] - verts)  # on grown edge v -> next, owned by v's polygon
    # At depth ε (times 1 ± a few ulps, 0.5, 2) inside the middle of every grown edge.
    mid = (verts + verts[nxt]) / 2
    depth = EPS_M * np.array([0.0, 0.5, 1 - 1e-6, 1.0, 1 + 1e-6, 2.0, 1e3])
    near_eps = (mid[:, None, :] - space.normals[:, None, :] * depth[None, :, None]).reshape(-1, 2)
    # At the thresholds from each rectangle: beside a side's middle and off a corner diagonally.
    lo, hi = space.rect_lo[space.has_core], space.rect_hi[space.has_core]
    gaps = np.array([0.0, radius - 1e-6, radius, (radius + outer) / 2, outer - EPS_M / 2, outer, outer + 1e-6])
    side = np.stack([hi[:, 0, None] + gaps[None, :], np.repeat(((lo[:, 1] + hi[:, 1]) / 2)[:, None], len(gaps), 1)], 2)
    angle = rng.uniform(0, math.pi / 2, (len(hi), len(gaps)))
    corner = hi[:, None, :] + gaps[None, :, None] * np.stack([np.cos(angle), np.sin(angle)], 2)
    thresholds = np.concatenate([side.reshape(-1, 2), corner.reshape(-1, 2)])
    scattered = rng.uniform(-5.5, 5.5, (5000, 2))
    loose = np.concatenate([scattered, near_eps, thresholds])

    for pts, own in ((loose, None), (verts, owner), (on_edge, owner)):
        got = space.free(pts, own)
        assert np.array_equal(got, _plain_free(space, pts))
        assert 0.05 < got.mean() < 0.95  # both answers are common
    # The sieve does the work: most (point, rectangle) pairs of scattered points are settled
    # before the exact test, and some points are found blocked by it alone.
    if radius > 0:
        item, poly = space._near_points(scattered)
        rect = space.has_core[poly]
        ok = np.ones(len(scattered), dtype=bool)
        left, _ = space._rect_point_sieve(scattered, item[rect], poly[rect], ok)
        assert len(left) < 0.1 * rect.sum() and not ok.all()


def test_batched_growth_and_tangent_pairs_equal_the_one_at_a_time_arithmetic() -> None:
    """The set-up done in batches gives the numbers that one polygon (one pair) at a time gives:
    the grown polygons, their half-planes and boxes, and the visibility graph's tangent pairs."""
    from scenaug.common.maps.planning import EPS_M, _cone, _Free, _Graph, _tangent_pairs, inflate

    spec = _sieve_map()
    for radius in (0.0, R):
        space = _Free(spec, radius)
        grown = [inflate(np.asarray(q, dtype=np.float64), radius) for q in spec.obstacles]
        assert len(grown) == len(space.polys)
        assert all(a.dtype == b.dtype and np.array_equal(a, b) for a, b in zip(grown, space.polys))
        normals, offsets = [], []
        for poly in grown:  # the planner's arithmetic before the batches
            e = np.concatenate([poly[1:], poly[:1]]) - poly
            n = np.stack([e[:, 1], -e[:, 0]], 1) / np.linalg.norm(e, axis=1)[:, None]
            normals.append(n)
            offsets.append(np.einsum("vk,vk->v", n, poly))
        assert np.array_equal(space.normals, np.concatenate(normals))
        assert np.array_equal(space.offsets, np.concatenate(offsets))
        assert np.array_equal(space.poly_lo, np.array([p.min(axis=0) for p in grown]) - EPS_M)
        assert np.array_equal(space.rect_hi, np.array([np.max(q, axis=0) for q in spec.obstacles]))
    graph = _Graph(spec, R)
    i, j = np.triu_indices(len(graph.nodes), 1)
    d = graph.nodes[j] - graph.nodes[i]
    keep = _cone(d, graph.to_prev[i], graph.to_next[i]) & _cone(d, graph.to_prev[j], graph.to_next[j])
    got = list(_tangent_pairs(graph.nodes, graph.to_prev, graph.to_next, block=5000))  # many blocks
    assert len(got) > 3 and keep.sum() > 100
    assert np.array_equal(np.concatenate([a for a, _ in got]), i[keep])
    assert np.array_equal(np.concatenate([b for _, b in got]), j[keep])
