"""Flood fill at a radius: run-length labelling, capped clearance grids, bottlenecks."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from scenaug.common.maps.catalog import load_map
from scenaug.common.maps.spec import parse_map
from scenaug.common.maps.reachability import ClearanceGrid, bottleneck_clearance, label_parts, solvable


def bfs_labels(free: np.ndarray) -> np.ndarray:
    """Plain cell-by-cell BFS labelling, components numbered by their first cell."""
    labels = np.full(free.shape, -1, dtype=np.int32)
    part = 0
    for seed in zip(*np.nonzero(free)):
        if labels[seed] >= 0:
            continue
        labels[seed] = part
        queue = deque([seed])
        while queue:
            i, j = queue.popleft()
            for n in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
                if 0 <= n[0] < free.shape[0] and 0 <= n[1] < free.shape[1] and free[n] and labels[n] < 0:
                    labels[n] = part
                    queue.append(n)
        part += 1
    return labels


def test_run_labelling_equals_a_plain_bfs() -> None:
    rng = np.random.default_rng(3)
    for _ in range(40):
        shape = (int(rng.integers(1, 50)), int(rng.integers(1, 50)))
        free = rng.random(shape) < rng.uniform(0.2, 0.9)
        np.testing.assert_array_equal(label_parts(free), bfs_labels(free))


@pytest.mark.parametrize("name", ["env1", "env2", "env4"])
def test_capped_clearance_grid_equals_the_clearance_at_cell_centres(name: str) -> None:
    spec = load_map(name)
    grid = ClearanceGrid(spec, 0.1, cap_m=0.7)
    nx, ny = grid.clearance.shape
    xs = spec.bounds[0] + (np.arange(nx) + 0.5) * 0.1
    ys = spec.bounds[1] + (np.arange(ny) + 0.5) * 0.1
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    full = spec.clearance(np.c_[gx.ravel(), gy.ravel()]).reshape(nx, ny)
    np.testing.assert_allclose(grid.clearance, np.minimum(full, 0.7), atol=1e-12)


def door(gap_m: float) -> dict[str, object]:
    """A 6 x 4 m room cut at x = 3 by a 0.2 m wall with one gap of ``gap_m`` centred at y = 2."""
    lo, hi = 2 - gap_m / 2, 2 + gap_m / 2
    walls = [
        {"type": "rect", "center": [3.0, lo / 2], "size": [0.2, lo]},
        {"type": "rect", "center": [3.0, (hi + 4) / 2], "size": [0.2, 4 - hi]},
    ]
    return {"name": "door", "bounds": [0, 0, 6, 4], "obstacles": walls,
            "tasks": [{"start": [1, 1], "goal": [5, 3]}]}


@pytest.mark.parametrize("gap_m", [0.6, 1.0, 1.17])
def test_bottleneck_is_half_the_door_and_solvable_follows_it(gap_m: float) -> None:
    spec = parse_map(door(gap_m), "door")
    task = spec.tasks[0]
    neck = bottleneck_clearance(spec, task.start_xy, task.goal_xy, cell_m=0.02)
    assert gap_m / 2 - 0.02 <= neck <= gap_m / 2 + 0.02
    assert solvable(spec, task.start_xy, task.goal_xy, 0.2)
    assert solvable(spec, task.start_xy, task.goal_xy, gap_m / 2 - 0.1)
    assert not solvable(spec, task.start_xy, task.goal_xy, gap_m / 2 + 0.01)


def test_a_walled_off_goal_has_no_route() -> None:
    data = door(0.5)
    data["obstacles"] = [{"type": "rect", "center": [3.0, 2.0], "size": [0.2, 4.0]}]
    spec = parse_map(data, "wall")
    task = spec.tasks[0]
    assert bottleneck_clearance(spec, task.start_xy, task.goal_xy) == 0.0
    assert not solvable(spec, task.start_xy, task.goal_xy, 0.05)
