"""The vectorised LiDAR equals pymunk's per-beam segment_query_first."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scenaug.actors.world.lidar import Lidar, pool_min, reference_scan
from scenaug.actors.world.scene import World
from scenaug.common.config.sections import EnvConfig
from scenaug.common.errors import ConfigError, MapError
from scenaug.common.maps.catalog import load_map
from scenaug.common.maps.spec import MapSpec, parse_map

CFG = EnvConfig()


def random_scene(seed: int) -> MapSpec:
    """Random boxes, discs and triangles (overlaps allowed) in a random-size room."""
    rng = np.random.default_rng(seed)
    w, h = rng.uniform(3.0, 12.0, size=2)
    obstacles = []
    for _ in range(int(rng.integers(0, 14))):
        cx, cy = rng.uniform((0, 0), (w, h))
        kind = rng.integers(3)
        if kind == 0:
            obstacles.append({"type": "rect", "center": [cx, cy], "size": list(rng.uniform(0.01, 2.0, 2)),
                              "angle_deg": float(rng.uniform(0, 180))})
        elif kind == 1:
            obstacles.append({"type": "circle", "center": [cx, cy], "radius": float(rng.uniform(0.05, 1.0)),
                              "sides": int(rng.integers(3, 24))})
        else:
            r = rng.uniform(0.1, 1.0)
            angs = np.sort(rng.uniform(0, 2 * math.pi, 3))
            if np.max(np.diff(np.r_[angs, angs[0] + 2 * math.pi])) >= math.pi - 0.05:
                angs = np.array([0.0, 2.1, 4.2])
            obstacles.append({"type": "polygon", "points": [[cx + r * math.cos(a), cy + r * math.sin(a)] for a in angs]})
    return parse_map({"name": f"scene{seed}", "bounds": [0, 0, w, h], "obstacles": obstacles}, "<random>")


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), max_range=st.sampled_from([5.0, 2.0, 20.0]))
def test_vectorised_scan_matches_pymunk_per_beam(seed: int, max_range: float) -> None:
    spec = random_scene(seed)
    world = World(spec, EnvConfig(lidar_range_m=max_range))
    rng = np.random.default_rng(seed)
    poses = []
    for _ in range(4):
        try:
            x, y = world.sample_free(rng, 1e-3, max_tries=500)
        except MapError:  # a scene with no free space: nothing to test here
            assume(False)
        poses.append((x, y, rng.uniform(-math.pi, math.pi)))
    batch = world.scan(np.array(poses))
    for pose, ranges in zip(poses, batch):
        ref = reference_scan(world.space, np.array(pose), world.lidar)
        np.testing.assert_allclose(ranges, ref, atol=1e-5, rtol=0)
        assert np.all(ranges <= max_range) and np.all(ranges > 0)


def test_two_sided_mode_equals_one_sided_in_free_space() -> None:
    world = World(load_map("env2"), CFG)
    two = Lidar(world.lidar.a, world.lidar.b, CFG.lidar_beams, math.radians(CFG.lidar_fov_deg),
                CFG.lidar_range_m, one_sided=False)
    rng = np.random.default_rng(1)
    poses = np.array([(*world.sample_free(rng, 0.05), rng.uniform(-3, 3)) for _ in range(20)])
    np.testing.assert_allclose(two.scan(poses), world.scan(poses), atol=1e-12)


def test_beam_geometry_is_symmetric_about_heading() -> None:
    lidar = World(load_map("env1"), CFG).lidar
    assert lidar.angles.size == 1080
    np.testing.assert_allclose(lidar.angles, -lidar.angles[::-1], atol=1e-12)
    np.testing.assert_allclose(np.diff(lidar.angles), math.radians(0.25))
    assert math.isclose(lidar.angles[-1] - lidar.angles[0], math.radians(270 - 0.25))


def test_known_ranges_in_an_empty_room() -> None:
    spec = parse_map({"name": "room", "bounds": [-2, -3, 4, 3]}, "<room>")
    lidar = World(spec, CFG).lidar
    yaw = 0.3
    ranges = lidar.scan(np.array([[0.0, 0.0, yaw]]))[0]
    c, s = np.cos(lidar.angles + yaw), np.sin(lidar.angles + yaw)
    with np.errstate(divide="ignore"):
        tx = np.where(c > 0, 4 / c, -2 / c)
        ty = np.where(s > 0, 3 / s, -3 / s)
    np.testing.assert_allclose(ranges, np.minimum(np.minimum(tx, ty), 5.0), atol=1e-12)


def test_min_pooling() -> None:
    rng = np.random.default_rng(0)
    raw = rng.uniform(0, 5, size=(3, 1080))
    pooled = pool_min(raw, 36)
    assert pooled.shape == (3, 30)
    for k in range(30):
        np.testing.assert_array_equal(pooled[:, k], raw[:, 36 * k : 36 * (k + 1)].min(axis=1))
    with pytest.raises(ValueError):
        pool_min(raw, 7)


def test_spacing_must_divide_a_turn() -> None:
    with pytest.raises(ConfigError, match="lidar_beams"):
        Lidar(np.zeros((1, 2)), np.ones((1, 2)), beams=7, fov_rad=1.0, max_range=5.0)


def test_a_missing_return_can_read_other_than_the_range() -> None:
    """The authors' LiDAR: a 20 m range whose misses read 5 m (``env.lidar_no_return_m``)."""
    a, b = np.array([[12.0, -3.0]]), np.array([[12.0, 3.0]])  # one wall 12 m ahead, the rest open
    lidar = Lidar(a, b, beams=8, fov_rad=np.pi / 2, max_range=20.0, no_return=5.0, one_sided=False)
    ranges = lidar.scan(np.array([[0.0, 0.0, 0.0]]))[0]
    angles = lidar.angles
    hit = np.abs(12.0 * np.tan(angles)) <= 3.0
    assert hit.any() and (~hit).any()
    assert np.allclose(ranges[hit], 12.0 / np.cos(angles[hit]))  # a return past no_return reads as it is
    assert np.all(ranges[~hit] == 5.0)
