"""Any LiDAR into the 30 training sectors: exact for the training geometry, by angle for others."""

from __future__ import annotations

import math

import numpy as np
import pytest

from scenaug.actors.world.env import NavEnv
from scenaug.actors.world.lidar import Lidar
from scenaug.common.maps.catalog import load_map
from scenaug.deploy.robot.cdr import Scan
from scenaug.deploy.robot.scan import ScanGeometryError, SectorPooler, TrainedLidar

TRAINED = TrainedLidar(270.0, 1080, 30, 5.0, 5.0)


def lidar_scan(beams: int, fov_deg: float, pose: tuple[float, float, float], no_return: float = math.inf) -> Scan:
    """What sim-robot publishes: a centred scan of ``beams`` beams, misses as +inf."""
    spec = load_map("env3")
    lidar = Lidar(*spec.segments(), beams=beams, fov_rad=math.radians(fov_deg), max_range=5.0, no_return=no_return)
    ranges = lidar.scan(np.array([pose]))[0].astype(np.float32)
    return Scan(0.0, "laser", float(np.float32(lidar.angles[0])), float(np.float32(lidar.step_rad)), 0.0, 5.0, ranges)


def test_training_geometry_gives_the_envs_own_sectors() -> None:
    env = NavEnv(map="env3", evaluation=True)
    pooler = SectorPooler(TRAINED)
    rng = np.random.default_rng(0)
    for _ in range(20):
        obs, _ = env.reset(seed=int(rng.integers(1 << 30)))
        for _ in range(5):
            raw = env.last_scan
            scan = Scan(0.0, "laser", float(np.float32(env.world.lidar.angles[0])),
                        float(np.float32(env.world.lidar.step_rad)), 0.0, 5.0, raw.astype(np.float32))
            np.testing.assert_array_equal(pooler.pool(scan), obs[:30])
            obs, _, term, trunc, _ = env.step(rng.uniform(-1, 1, 2))
            if term or trunc:
                break


@pytest.mark.parametrize("beams,fov_deg,per_sector", [(1080, 270.0, 36), (720, 270.0, 24), (360, 360.0, 9)])
def test_each_beam_lands_in_the_sector_of_its_angle(beams: int, fov_deg: float, per_sector: int) -> None:
    pose = (1.0, 1.2, 0.3)
    scan = lidar_scan(beams, fov_deg, pose)
    pooler = SectorPooler(TRAINED)
    mapping = pooler.mapping(scan.angle_min, scan.angle_increment, beams)
    counts = np.bincount(mapping.sector_of_beam[mapping.sector_of_beam >= 0], minlength=30)
    assert (counts == per_sector).all()
    # The pooled ranges are the minimum over the beams inside each 9-degree sector, misses at 5 m.
    angles = scan.angle_min + scan.angle_increment * np.arange(beams)
    r = np.where(np.isfinite(scan.ranges), scan.ranges, 5.0)
    edges = np.radians(-135.0 + 9.0 * np.arange(31))
    expected = [r[(angles >= edges[k] - 1e-6) & (angles < edges[k + 1] - 1e-6)].min() for k in range(30)]
    np.testing.assert_allclose(pooler.pool(scan), expected, rtol=0, atol=1e-6)
    # And they agree with the training LiDAR up to the finer sampling of its beams.
    truth = lidar_scan(1080, 270.0, pose)
    assert np.abs(pooler.pool(scan) - pooler.pool(truth)).max() < 0.1


def test_a_360_scan_that_starts_behind_the_robot_pools_the_same() -> None:
    scan = lidar_scan(360, 360.0, (1.0, 1.2, 0.3))
    rolled = Scan(0.0, "laser", float(scan.angle_min + 180 * scan.angle_increment), scan.angle_increment, 0.0, 5.0,
                  np.roll(scan.ranges, -180))  # angle_min about 0, up to 2 pi: common on 360-degree LiDARs
    pooler = SectorPooler(TRAINED)
    np.testing.assert_array_equal(pooler.pool(rolled), pooler.pool(scan))


def test_nan_inf_and_out_of_range_returns_read_as_no_return() -> None:
    n = 1080
    step = math.radians(270) / n
    ranges = np.full(n, 3.0, dtype=np.float32)
    ranges[:36] = np.nan          # sector 0: all NaN
    ranges[36:72] = np.inf        # sector 1: all inf
    ranges[72:108] = 0.01         # sector 2: below range_min
    ranges[108:144] = 7.0         # sector 3: beyond range_max
    ranges[144] = -np.inf
    scan = Scan(0.0, "l", -math.radians(135) + step / 2, step, 0.05, 6.0, ranges)
    pooled = SectorPooler(TRAINED).pool(scan)
    assert pooled[:4].tolist() == [5.0, 5.0, 5.0, 5.0] and pooled[4] == 3.0
    authors = SectorPooler(TrainedLidar(270.0, 1080, 30, 20.0, 5.0))  # 20 m range whose misses read 5 m
    assert authors.pool(scan)[3] == 5.0 and authors.pool(Scan(0.0, "l", scan.angle_min, step, 0.05, 30.0, ranges))[3] == 7.0


@pytest.mark.parametrize("beams,fov_deg,match", [(720, 180.0, "does not cover"), (1080, 260.0, "does not cover"),
                                                  (20, 270.0, "too sparse")])
def test_a_scan_that_cannot_fill_the_trained_sectors_is_refused(beams: int, fov_deg: float, match: str) -> None:
    step = math.radians(fov_deg) / beams
    scan = Scan(0.0, "l", -math.radians(fov_deg) / 2 + step / 2, step, 0.0, 5.0, np.ones(beams, np.float32))
    with pytest.raises(ScanGeometryError, match=match) as info:
        SectorPooler(TRAINED).pool(scan)
    assert "\n" not in str(info.value)


def test_a_wide_scan_off_centre_is_refused_where_it_misses_the_fov() -> None:
    step = math.radians(1.0)
    scan = Scan(0.0, "l", math.radians(-90), step, 0.0, 5.0, np.ones(270, np.float32))  # -90 .. +179 deg
    with pytest.raises(ScanGeometryError, match="first gap at -135"):
        SectorPooler(TRAINED).pool(scan)
