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
