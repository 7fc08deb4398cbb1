"""The static navigation world: map geometry in pymunk, LiDAR, motion, sampling.

A :class:`World` is built once per map and holds no robot state, so one world
serves any number of robots (the batched env steps K of them with one LiDAR
call). pymunk holds the obstacles (static convex polys) and the boundary
(static segments) and answers the clearance queries behind collision
checking; the LiDAR ray-casts the very same edges in numpy.

    world = World(load_map("env1"), EnvConfig())
    pose, collided = world.move((1.0, 1.0, 0.0), v=0.5, w=0.3, radius=0.2)
    ranges = world.scan(np.array([pose]))          # (1, 1080)
    obs = real_observation(pool_min(ranges, 36)[0], pose, goal, 0.5, 0.3)

Everything here is in the *real* (simulated) map. Scenario augmentation only
changes the robot radius and the velocities that callers pass in.
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
import pymunk

from scenaug.actors.world.lidar import Lidar, reference_scan
from scenaug.actors.world.robot import Pose, arc_pose, first_contact
from scenaug.common.config.sections import EnvConfig
from scenaug.common.errors import MapError
from scenaug.common.frames import goal_polar
from scenaug.common.maps.spec import MapSpec

LidarBackend = Literal["numpy", "pymunk"]

_FILTER = pymunk.ShapeFilter()


class World:
    """Map geometry, exact LiDAR and swept-arc collision for one map."""

    def __init__(self, spec: MapSpec, cfg: EnvConfig, lidar_backend: LidarBackend = "numpy") -> None:
        if lidar_backend not in ("numpy", "pymunk"):
            raise ValueError(f"lidar_backend must be 'numpy' or 'pymunk', got {lidar_backend!r}")
        self.spec = spec
        self.cfg = cfg
        self.lidar_backend: LidarBackend = lidar_backend
        self.space = pymunk.Space()
        body = self.space.static_body
        xmin, ymin, xmax, ymax = spec.bounds
        corners = [(xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax)]
        shapes: list[pymunk.Shape] = [
            pymunk.Segment(body, corners[i], corners[(i + 1) % 4], 0.0) for i in range(4)
        ]
        shapes += [pymunk.Poly(body, list(poly), radius=0.0) for poly in spec.obstacles]
        self.space.add(*shapes)
        seg_a, seg_b = spec.segments()
        self.lidar = Lidar(
            seg_a,
            seg_b,
            beams=cfg.lidar_beams,
            fov_rad=math.radians(cfg.lidar_fov_deg),
            max_range=cfg.lidar_range_m,
            no_return=cfg.lidar_no_return_m or None,
        )
        self.pool_window = cfg.lidar_beams // cfg.pooled_beams

    # ------------------------------------------------------------ queries

    def clearance(self, x: float, y: float, cap: float = 1e3) -> float:
        """Signed distance from (x, y) to the nearest obstacle or wall (negative
        inside an obstacle), or ``cap`` if nothing is that close."""
        info = self.space.point_query_nearest((x, y), cap, _FILTER)
        return cap if info is None else float(info.distance)

    def scan(self, poses: np.ndarray) -> np.ndarray:
        """Raw LiDAR ranges (K, beams) for poses (K, 3), clipped at the max range."""
        poses = np.asarray(poses, dtype=np.float64).reshape(-1, 3)
        if self.lidar_backend == "pymunk":
            return np.stack([reference_scan(self.space, p, self.lidar) for p in poses])
        return self.lidar.scan(poses)

    # ------------------------------------------------------------- motion

    def move(
        self,
        pose: Pose,
        v: float,
        w: float,
        radius: float,
        duration: float | None = None,
        d_start: float | None = None,
    ) -> tuple[Pose, bool]:
        """Drive one control period along the exact arc, stopping at first contact.

        Contact means the clearance of the centre is <= ``radius`` (the robot's
        simulated radius r / rho). Returns the end pose and whether it collided.
        """
        dt = self.cfg.control_period_s if duration is None else duration
        cap = radius + abs(v) * dt + 1.0
        t_hit = first_contact(
            lambda x, y: self.clearance(x, y, cap), pose, v, w, dt, radius, d_start=d_start
        )
        if t_hit is None:
            return arc_pose(pose, v, w, dt), False
        return arc_pose(pose, v, w, t_hit), True

    # ----------------------------------------------------------- sampling

    def sample_free(
        self,
        rng: np.random.Generator,
        min_clearance: float,
        center: tuple[float, float] | None = None,
        half_window: float | None = None,
        avoid: tuple[float, float] | None = None,
        min_avoid_dist: float = 0.0,
        max_tries: int = 10_000,
    ) -> tuple[float, float]:
        """A uniform point with clearance > ``min_clearance``, optionally inside the
        square window of half-size ``half_window`` around ``center`` and at least
        ``min_avoid_dist`` from ``avoid``."""
        xmin, ymin, xmax, ymax = self.spec.bounds
        if center is not None and half_window is not None:
            xmin, xmax = max(xmin, center[0] - half_window), min(xmax, center[0] + half_window)
            ymin, ymax = max(ymin, center[1] - half_window), min(ymax, center[1] + half_window)
        for _ in range(max_tries):
            x, y = rng.uniform((xmin, ymin), (xmax, ymax))
            if avoid is not None and math.hypot(x - avoid[0], y - avoid[1]) < min_avoid_dist:
                continue
            if self.clearance(x, y, min_clearance + 1.0) > min_clearance:
                return float(x), float(y)
        raise MapError(
            f"map {self.spec.name}: found no free point with clearance > {min_clearance:.3f} m "
            f"in {max_tries} tries; the map may be too cluttered for this robot"
        )


def real_observation(
    pooled: np.ndarray, pose: Pose, goal: tuple[float, float], v: float, w: float
) -> np.ndarray:
    """The un-augmented observation [pooled ranges, d_goal, phi_goal, v, w] (float64).

    Eq. 10 (``augment.imagined_observation``) scales and clips it for the policy.
    """
    d, phi = goal_polar(pose, goal)
    return np.concatenate([pooled, (d, phi, v, w)])
