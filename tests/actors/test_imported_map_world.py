"""The world on an imported ROS map: the LiDAR sees the grid's cells exactly, and the physics
(the rectangles as pymunk boxes) measures the same clearance as the map."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from scenaug.actors.world.scene import World
from scenaug.common.config.sections import EnvConfig
from scenaug.common.maps.ros_import import geometry
from scenaug.common.maps.spec import MapSpec, parse_map
from scenaug.common.maps.occupancy import clean, read_map_yaml

OFFICE = Path(__file__).resolve().parents[1] / "common" / "data" / "office.yaml"


class Grid:
    """An occupancy grid in the world: cell (r, c) spans x in ox + [c, c+1] res, y in oy + [H-1-r, H-r] res."""

    def __init__(self, occ: np.ndarray, res: float, origin: tuple[float, float]) -> None:
        self.occ, self.res, self.origin = occ, res, origin
        h, w = occ.shape
        rows, cols = np.nonzero(occ)
        self.lo = np.stack([origin[0] + cols * res, origin[1] + (h - 1 - rows) * res], axis=1)
        self.hi = self.lo + res
        self.bounds = (origin[0], origin[1], origin[0] + w * res, origin[1] + h * res)

    def spec(self) -> MapSpec:
        return parse_map({"name": "grid", **geometry(self.occ, self.res, self.origin)}, "grid")

    def cast(self, x: float, y: float, angles: np.ndarray, max_range: float, no_return: float) -> np.ndarray:
        """Brute force: every beam against every occupied cell's square (slabs) and the bounds."""
        d = np.stack([np.cos(angles), np.sin(angles)], axis=1)  # (B, 2)
        near = np.all((self.hi > np.array([x, y]) - max_range - self.res) & (self.lo < np.array([x, y]) + max_range + self.res), axis=1)
        lo, hi = self.lo[near], self.hi[near]
        with np.errstate(divide="ignore", invalid="ignore"):
            inv = 1.0 / d  # (B, 2); an axis-parallel beam gives +-inf, which the slabs handle
            t1 = (lo[None, :, :] - np.array([x, y])) * inv[:, None, :]  # (B, N, 2)
            t2 = (hi[None, :, :] - np.array([x, y])) * inv[:, None, :]
            enter = np.minimum(t1, t2).max(axis=2)
            leave = np.maximum(t1, t2).min(axis=2)
            hit = np.where((enter <= leave) & (leave >= 0.0), enter, np.inf).min(axis=1) if len(lo) else np.full(len(d), np.inf)
            b_lo, b_hi = np.array(self.bounds[:2]), np.array(self.bounds[2:])
            out_of_box = np.maximum((b_lo - [x, y]) * inv, (b_hi - [x, y]) * inv).min(axis=1)
        t = np.minimum(hit, out_of_box)
        return np.where(t > max_range, no_return, t)

    def free_poses(self, rng: np.random.Generator, n: int, margin: float) -> np.ndarray:
        """Poses uniform over the free cells, at least ``margin`` inside their cell (off every edge)."""
        rows, cols = np.nonzero(~self.occ)
        pick = rng.integers(0, len(rows), size=n)
        h = self.occ.shape[0]
        u = rng.uniform(margin, self.res - margin, size=(n, 2))
        x = self.origin[0] + cols[pick] * self.res + u[:, 0]
        y = self.origin[1] + (h - 1 - rows[pick]) * self.res + u[:, 1]
        return np.stack([x, y, rng.uniform(-np.pi, np.pi, size=n)], axis=1)


def blocky_grid(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    coarse = rng.random((12, 14)) < 0.3
    occ = np.repeat(np.repeat(coarse, 5, axis=0), 5, axis=1)
    occ ^= rng.random(occ.shape) < 0.03  # speckle and holes: ragged runs
    return occ


@pytest.mark.slow
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_lidar_on_a_random_imported_grid_matches_a_per_cell_ray_caster(seed: int) -> None:
    grid = Grid(blocky_grid(seed), 0.1, (-2.3, 1.7))
    cfg = EnvConfig()
    world = World(grid.spec(), cfg)
    poses = grid.free_poses(np.random.default_rng(seed), 10, margin=1e-3)
    ranges = world.scan(poses)
    lid = world.lidar
    for pose, got in zip(poses, ranges):
        want = grid.cast(pose[0], pose[1], pose[2] + lid.angles, lid.max_range, lid.no_return)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-9)
    assert (ranges < lid.max_range).mean() > 0.5  # most beams hit a cell: the test compares real hits


def test_lidar_on_the_office_map_matches_a_per_cell_ray_caster() -> None:
    source = read_map_yaml(OFFICE)
    grid = Grid(clean(source.occupied(), 4), source.resolution_m, source.origin_xy)
    world = World(grid.spec(), EnvConfig())
    poses = grid.free_poses(np.random.default_rng(7), 3, margin=1e-3)
    lid = world.lidar
    for pose, got in zip(poses, world.scan(poses)):
        np.testing.assert_allclose(got, grid.cast(pose[0], pose[1], pose[2] + lid.angles, lid.max_range, lid.no_return), rtol=0, atol=1e-9)


def test_the_physics_boxes_and_the_map_agree_on_clearance() -> None:
    grid = Grid(blocky_grid(5), 0.1, (0.4, -0.6))
    spec = grid.spec()
    world = World(spec, EnvConfig())
    rng = np.random.default_rng(5)
    pts = rng.uniform(spec.bounds[:2], spec.bounds[2:], size=(300, 2))
    want = spec.clearance(pts)
    free = want > 1e-6
    got = np.array([world.clearance(x, y) for x, y in pts[free]])
    np.testing.assert_allclose(got, want[free], rtol=0, atol=1e-9)
    assert free.sum() > 100


def test_rerun_draws_an_imported_map_by_its_walls(tmp_path: Path) -> None:
    from scenaug.actors.telemetry import log_map
    from scenaug.common.config.sections import MonitorConfig
    from scenaug.common.monitor.recording import Monitor
    from scenaug.common.monitor.sinks import read_recording

    spec = Grid(blocky_grid(3), 0.1, (0.0, 0.0)).spec()
    with Monitor.open(MonitorConfig(rerun="save"), "imported-map", tmp_path, "evaluator", "evaluator") as mon:
        log_map(mon, spec)
    rows = read_recording(tmp_path / "rerun" / "evaluator.rrd").rows
    (logged,) = rows["/maps/grid/obstacles"]
    strips = [np.asarray(s, dtype=np.float64) for s in logged["LineStrips2D:strips"]]
    assert len(strips) == len(spec.walls) and all(s.shape == (2, 2) for s in strips)  # open two-point strips
    np.testing.assert_allclose([s.ravel() for s in strips], np.array(spec.walls), atol=1e-5)  # float32 in rerun
