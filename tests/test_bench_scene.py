"""The env benchmark's peer scene and brute-force caster (correctness only, never speed)."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from scenaug.actors.world.env import NavEnv
from scenaug.actors.world.scene import World
from scenaug.common.config.sections import EnvConfig, load_config
from scenaug.common.maps.catalog import load_map

BENCH = Path(__file__).resolve().parents[1] / "bench"
ROOM = str(BENCH / "scenes" / "navground_room.json")
sys.path.insert(0, str(BENCH))
from raycast import BruteForceLidar  # noqa: E402


def test_peer_scene_loads_through_the_config_override() -> None:
    cfg = load_config(overrides=[f"env.map={ROOM}"])
    spec = load_map(cfg.env.map)
    assert spec.kinds.count("circle") == 5 and spec.kinds.count("rect") == 5
    assert spec.bounds == (0.0, 0.0, 8.0, 8.0)
    env = NavEnv(cfg.env)
    env.reset(seed=0)
    env.step(np.zeros(2, dtype=np.float32))


@pytest.mark.parametrize("map_path", ["env1", "env2", ROOM])
def test_brute_force_matches_the_lidar(map_path: str) -> None:
    world = World(load_map(map_path), EnvConfig())
    rng = np.random.default_rng(3)
    poses = np.array([(*world.sample_free(rng, 0.2), rng.uniform(-np.pi, np.pi)) for _ in range(8)])
    lid = world.lidar
    brute = BruteForceLidar(lid.a, lid.b, lid.angles, lid.max_range).scan(poses)
    np.testing.assert_allclose(brute, lid.scan(poses), atol=1e-9, rtol=0)
