"""Maps: loading, validation errors, geometry, and the 8 evaluation tasks."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from scenaug.common.errors import MapError
from scenaug.common.maps.catalog import BUILTIN_MAPS, eval_tasks, load_map, map_names
from scenaug.common.maps.spec import parse_map

T_MAX, STEP_M = 800, 0.1  # eval cap, and v_max * control period


def test_builtin_maps_and_the_eight_tasks_in_order() -> None:
    assert map_names()[:4] == ["env1", "env2", "env3", "env4"]
    tasks = eval_tasks()
    assert [m for m, _ in tasks] == ["env1", "env1", "env2", "env2", "env3", "env3", "env4", "env4"]
    assert len({t.name for _, t in tasks}) == 8
    assert load_map("env1").size == (8.0, 8.0)
    assert load_map("env4").size[0] > 8.0  # spacious and larger


def free_grid(spec, h: float, r: float) -> tuple[np.ndarray, float, float]:
    xmin, ymin, xmax, ymax = spec.bounds
    xs, ys = np.arange(xmin + h / 2, xmax, h), np.arange(ymin + h / 2, ymax, h)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    free = spec.clearance(np.c_[gx.ravel(), gy.ravel()]).reshape(gx.shape) > r
    return free, xmin, ymin


def path_steps(spec, start, goal, r: float = 0.22, h: float = 0.1) -> int | None:
    """8-connected wavefront on a grid of cells with clearance > r; the number of
    waves times h * sqrt(2) bounds a feasible path's length from above."""
    free, xmin, ymin = free_grid(spec, h, r)
    cell = lambda p: (int((p[0] - xmin) / h), int((p[1] - ymin) / h))  # noqa: E731
    reached = np.zeros_like(free)
    reached[cell(start)] = True
    for wave in range(1, free.size):
        grown = reached.copy()
        grown[1:] |= reached[:-1]
        grown[:-1] |= reached[1:]
        grown[:, 1:] |= grown[:, :-1].copy()
        grown[:, :-1] |= grown[:, 1:].copy()
        grown &= free
        if grown[cell(goal)]:
            return wave
        if np.array_equal(grown, reached):
            return None
        reached = grown
    return None


@pytest.mark.parametrize("map_name", BUILTIN_MAPS)
def test_tasks_are_feasible_and_non_trivial(map_name: str) -> None:
    spec = load_map(map_name)
    assert len(spec.tasks) == 2
    blocked = 0
    for task in spec.tasks:
        s, g = np.array(task.start_xy), np.array(task.goal_xy)
        assert np.all(spec.clearance(np.array([s, g])) > 0.2)
        line = s + np.linspace(0, 1, 500)[:, None] * (g - s)
        blocked += bool(spec.clearance(line).min() <= 0.2)  # the straight line hits something
        waves = path_steps(spec, s, g)
        assert waves is not None, f"{task.name}: no collision-free path"
        length_bound = waves * 0.1 * math.sqrt(2)
        assert length_bound / STEP_M < T_MAX / 2, f"{task.name}: path too long for T_max"
    assert blocked >= 1


def test_scaled_map() -> None:
    spec = load_map("env2")
    big = spec.scaled(2.5)
    assert big.bounds == tuple(2.5 * b for b in spec.bounds)
    np.testing.assert_allclose(np.array(big.obstacles[3]), 2.5 * np.array(spec.obstacles[3]))
    assert big.tasks[0].start_xy == pytest.approx(tuple(2.5 * v for v in spec.tasks[0].start_xy))
    pts = np.array([[1.0, 1.0], [3.3, 2.2], [4.0, 6.5]])
    np.testing.assert_allclose(big.clearance(2.5 * pts), 2.5 * spec.clearance(pts), atol=1e-12)
    with pytest.raises(MapError):
        spec.scaled(0.0)


def test_clearance_is_signed_and_segments_keep_free_space_on_the_left() -> None:
    spec = parse_map({"name": "box", "bounds": [0, 0, 4, 4],
                      "obstacles": [{"type": "rect", "center": [2, 2], "size": [1, 1]}]}, "<box>")
    np.testing.assert_allclose(spec.clearance(np.array([[2, 2], [3, 2], [0.5, 2]])), [-0.5, 0.5, 0.5])
    a, b = spec.segments()
    assert a.shape == (8, 2)
    mid = (a + b) / 2
    e = b - a
    left = mid + 1e-3 * np.c_[-e[:, 1], e[:, 0]] / np.linalg.norm(e, axis=1)[:, None]
    assert np.all(spec.clearance(left) > 0)


def write(tmp_path: Path, data: object, name: str = "m.json") -> Path:
    p = tmp_path / name
    p.write_text(json.dumps(data) if not isinstance(data, str) else data)
    return p


GOOD = {"name": "mine", "bounds": [0, 0, 5, 5],
        "obstacles": [{"type": "circle", "center": [2.5, 2.5], "radius": 0.5}],
        "tasks": [{"name": "t", "start": [1, 1], "yaw_deg": 90, "goal": [4, 4]}]}


def test_user_file_by_path(tmp_path: Path) -> None:
    spec = load_map(write(tmp_path, GOOD))
    assert spec.name == "mine" and spec.tasks[0].name == "mine/t"
    assert spec.tasks[0].start_yaw == pytest.approx(math.pi / 2)
    assert len(spec.obstacles[0]) == 20 and spec.kinds == ("circle",)


def test_unknown_name_lists_known_maps() -> None:
    with pytest.raises(MapError, match=r"unknown map 'env9'; known maps: env1, env2, env3, env4"):
        load_map("env9")
    with pytest.raises(MapError, match="no such file"):
        load_map("/nonexistent/map.json")


@pytest.mark.parametrize(
    ("patch", "field"),
    [
        ({"bounds": [0, 0, 5]}, "bounds"),
        ({"bounds": [0, 0, "x", 5]}, r"bounds\[2\]"),
        ({"bounds": [5, 0, 0, 5]}, "bounds"),
        ({"obstacles": [{"type": "blob"}]}, r"obstacles\[0\].type"),
        ({"obstacles": [{"type": "rect", "center": [1, 1]}]}, r"obstacles\[0\].size"),
        ({"obstacles": [{"type": "circle", "center": [1, 1], "radius": -1}]}, r"obstacles\[0\].radius"),
        ({"obstacles": [{"type": "polygon", "points": [[0, 0], [1, 0]]}]}, r"obstacles\[0\]"),
        ({"obstacles": [{"type": "polygon", "points": [[0, 0], [2, 0], [1, 0.2], [1, 2]]}]}, "convex"),
        ({"tasks": [{"start": [1, 1], "goal": [4]}]}, r"tasks\[0\].goal"),
        ({"tasks": [{"start": [1, 1], "goal": [4, 4], "yaw_deg": float("nan")}]}, r"tasks\[0\].yaw_deg"),
    ],
)
def test_malformed_files_name_file_and_field(tmp_path: Path, patch: dict, field: str) -> None:
    path = write(tmp_path, {**GOOD, **patch}, "bad.json")
    with pytest.raises(MapError, match=field) as err:
        load_map(path)
    assert "bad.json" in str(err.value) and "\n" not in str(err.value)


def test_invalid_json_names_the_position(tmp_path: Path) -> None:
    with pytest.raises(MapError, match=r"bad.json: invalid JSON at line 1"):
        load_map(write(tmp_path, "{nope", "bad.json"))


def test_obstacle_overlapping_a_task_start_is_rejected(tmp_path: Path) -> None:
    data = {**GOOD, "obstacles": [{"type": "rect", "center": [1.1, 1.0], "size": [0.3, 0.3]}]}
    with pytest.raises(MapError, match=r"tasks\[0\].start"):
        load_map(write(tmp_path, data))
    near_wall = {**GOOD, "tasks": [{"start": [0.1, 1.0], "goal": [4, 4]}]}
    with pytest.raises(MapError, match=r"tasks\[0\].start.*robot radius"):
        load_map(write(tmp_path, near_wall))


def test_all_obstacles_at_once_measure_as_each_alone() -> None:
    """MapSpec.clearance and placement checks measure every obstacle in one pass (an imported
    warehouse's file took 18 s to load with one call per rectangle); the figures are the same."""
    from scenaug.common.maps.geometry import polygon_signed_distance
    from scenaug.common.maps.spec import obstacle_signed_distances

    for name in ("env1", "env2", "env3", "env4"):
        spec = load_map(name)
        pts = np.random.default_rng(0).uniform(spec.bounds[:2], spec.bounds[2:], (700, 2))
        alone = np.stack([polygon_signed_distance(np.array(p), pts) for p in spec.obstacles], axis=1)
        assert np.array_equal(obstacle_signed_distances(spec, pts), alone)
