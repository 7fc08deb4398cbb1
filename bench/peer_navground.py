"""The navground peer: raw navground and navground_learning's gym env, in our scene.

Both worlds are built from a scenaug map file, so navground and scenaug step
the same geometry: the four bounds and every non-circle obstacle's edges go
in as ``core.LineSegment`` walls, each circle as a true ``core.Disc`` (our
side holds its inscribed polygon). The agent is a disc of our robot radius on
``TwoWheelsDifferentialDriveKinematics`` with wheel speeds wide enough that
every (v, w) our env can command is feasible, and it carries the 1080-beam,
270-degree ``LidarStateEstimation`` that ``lidar()`` builds.

A raw step is: set the command, ``world.actuate(dt)``, ``world.update_dry(dt)``,
``lidar.update(agent, world, state)``, copy the ranges out. The gym step is
navground_learning's own ``NavgroundEnv.step`` with that LiDAR as ``sensor=``.

Importing this module needs navground; ``bench/env.py`` catches the failure.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from navground import core, sim
from navground.learning.config import ControlActionConfig, DefaultObservationConfig
from navground.learning.env import NavgroundEnv
from navground.sim.state_estimations import LidarStateEstimation
from scenaug.common.config.sections import EnvConfig
from scenaug.common.maps.catalog import load_map
from scenaug.common.maps.spec import MapSpec

Segment = tuple[tuple[float, float], tuple[float, float]]
DiscSpec = tuple[tuple[float, float], float]

WHEEL_AXIS_M = 0.4
"""Wheel axis of the peer robot: its diameter at our 0.2 m radius."""


def scene(path: str | Path) -> tuple[MapSpec, list[Segment], list[DiscSpec]]:
    """Our map, and the same map as navground walls and discs.

    Circles are read from the file (centre, radius) because the loaded map
    only keeps their inscribed polygons; every other shape takes the loaded
    polygon, so box corners are computed once, by our loader.
    """
    spec = load_map(path)
    raw = json.loads(Path(path).read_text()).get("obstacles", [])
    xmin, ymin, xmax, ymax = spec.bounds
    corners = [(xmin, ymin), (xmax, ymin), (xmax, ymax), (xmin, ymax)]
    walls: list[Segment] = [(corners[i], corners[(i + 1) % 4]) for i in range(4)]
    discs: list[DiscSpec] = []
    for item, poly in zip(raw, spec.obstacles):
        if item["type"] == "circle":
            discs.append(((float(item["center"][0]), float(item["center"][1])), float(item["radius"])))
        else:
            walls += [(poly[i], poly[(i + 1) % len(poly)]) for i in range(len(poly))]
    return spec, walls, discs


def lidar(cfg: EnvConfig) -> LidarStateEstimation:
    """navground's LiDAR with our beam count, field of view (centred) and range."""
    fov = math.radians(cfg.lidar_fov_deg)
    return LidarStateEstimation(range=cfg.lidar_range_m, start_angle=-0.5 * fov, field_of_view=fov,
                                resolution=cfg.lidar_beams)


def kinematics(cfg: EnvConfig) -> core.Kinematics:
    """Differential drive whose wheel speed allows v_max and w_max at once, as our env does."""
    wheel = cfg.v_max + 0.5 * cfg.w_max * WHEEL_AXIS_M
    return core.kinematics.TwoWheelsDifferentialDriveKinematics(max_speed=wheel, wheel_axis=WHEEL_AXIS_M)


def populate(world: sim.World, walls: list[Segment], discs: list[DiscSpec]) -> None:
    for a, b in walls:
        world.add_wall(core.LineSegment(a, b))
    for c, r in discs:
        world.add_obstacle(core.Disc(c, r))


def free_point(spec: MapSpec, rng: np.random.Generator, clearance: float) -> tuple[float, float]:
    """A uniform point of the map with at least ``clearance`` to every obstacle (true discs included)."""
    xmin, ymin, xmax, ymax = spec.bounds
    while True:
        p = rng.uniform((xmin, ymin), (xmax, ymax))
        if spec.clearance(p[None])[0] > clearance:
            return float(p[0]), float(p[1])


def make_agent(cfg: EnvConfig) -> sim.Agent:
    behavior = core.Behavior.make_type("Dummy")
    behavior.kinematics = kinematics(cfg)
    behavior.radius = cfg.robot_radius_m
    return sim.Agent(radius=cfg.robot_radius_m, behavior=behavior, kinematics=behavior.kinematics)


def place(agent: sim.Agent, spec: MapSpec, rng: np.random.Generator, cfg: EnvConfig) -> None:
    """Random start pose and goal in free space, as our env's reset draws them."""
    margin = cfg.robot_radius_m + 0.1
    agent.pose = core.Pose2(free_point(spec, rng, margin), float(rng.uniform(-math.pi, math.pi)))
    agent.behavior.target = core.Target.Point(free_point(spec, rng, cfg.robot_radius_m), cfg.goal_tolerance_m)


class RawNavground:
    """One agent in a bare navground world: command, actuate, integrate, LiDAR."""

    def __init__(self, path: str | Path, cfg: EnvConfig, seed: int = 0) -> None:
        spec, walls, discs = scene(path)
        self.cfg = cfg
        self.rng = np.random.default_rng(seed)
        self.world = sim.World()
        populate(self.world, walls, discs)
        self.agent = make_agent(cfg)
        place(self.agent, spec, self.rng, cfg)
        self.world.add_agent(self.agent)
        self.world._prepare()
        self.lidar = lidar(cfg)
        self.state = core.SensingState()
        self.lidar.prepare_state(self.state)
        self.ranges = self.scan()

    def scan(self) -> np.ndarray:
        self.lidar.update(self.agent, self.world, self.state)
        return np.array(self.state.buffers["range"].data, dtype=np.float64)

    def scan_at(self, pose: tuple[float, float, float]) -> np.ndarray:
        """navground's ranges from ``pose`` (for the same-scene check)."""
        self.agent.pose = core.Pose2((pose[0], pose[1]), pose[2])
        return self.scan()

    def run(self, steps: int) -> None:
        """``steps`` random (v, w) commands drawn as our env maps its actions."""
        dt = self.cfg.control_period_s
        acts = self.rng.uniform(-1.0, 1.0, (steps, 2))
        for a0, a1 in acts:
            v, w = (a0 + 1.0) * 0.5 * self.cfg.v_max, a1 * self.cfg.w_max
            self.agent.last_cmd = core.Twist2((v, 0.0), w, frame=core.Frame.relative)
            self.world.actuate(dt)
            self.world.update_dry(dt)
            self.ranges = self.scan()


class MapScenario(sim.Scenario):
    """A navground scenario that builds its world from a scenaug map file."""

    def __init__(self, path: str | Path, cfg: EnvConfig) -> None:
        super().__init__()
        self._spec, self._walls, self._discs = scene(path)
        self._cfg = cfg

    def init_world(self, world: sim.World, seed: int | None = None) -> None:
        super().init_world(world, seed=seed)
        populate(world, self._walls, self._discs)
        agent = make_agent(self._cfg)
        place(agent, self._spec, np.random.default_rng(seed), self._cfg)
        world.add_agent(agent)


class GymNavground:
    """navground_learning's gymnasium env in the same scene, random actions, auto-reset."""

    def __init__(self, path: str | Path, cfg: EnvConfig, seed: int = 0) -> None:
        action = ControlActionConfig(max_speed=cfg.v_max, max_angular_speed=cfg.w_max,
                                     use_acceleration_action=False)
        obs = DefaultObservationConfig(include_target_distance=True, include_target_direction=True,
                                       include_velocity=True, include_angular_speed=True,
                                       max_target_distance=cfg.goal_dist_max_m, flat=True)
        self.env = NavgroundEnv(scenario=MapScenario(path, cfg), sensor=lidar(cfg), action=action,
                                observation=obs, time_step=cfg.control_period_s,
                                max_duration=cfg.max_steps * cfg.control_period_s)
        self.env.action_space.seed(seed)
        self.seed = seed
        self.obs: Any = None
        self.reset()

    def reset(self) -> None:
        self.seed += 1
        self.obs, _ = self.env.reset(seed=self.seed)

    def run(self, steps: int) -> None:
        for _ in range(steps):
            self.obs, _, te, tr, _ = self.env.step(self.env.action_space.sample())
            if te or tr:
                self.reset()


def versions() -> str:
    from importlib.metadata import version

    return f"navground {version('navground')}, navground-learning {version('navground-learning')}"


def exact_scan(walls: list[Segment], discs: list[DiscSpec], pose: tuple[float, float, float],
               angles: np.ndarray, max_range: float) -> np.ndarray:
    """Ranges against navground's own geometry (segments and true circles), in float64.

    The same-scene check compares navground's LiDAR with this: it shows that
    walls, boxes and discs sit where our map file puts them, with no polygon
    error in the way.
    """
    from raycast import BruteForceLidar  # bench/ is on sys.path

    a = np.array([w[0] for w in walls], dtype=np.float64)
    b = np.array([w[1] for w in walls], dtype=np.float64)
    best = BruteForceLidar(a, b, angles, max_range).scan(np.array([pose]))[0]
    ang = pose[2] + np.asarray(angles, dtype=np.float64)
    d = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    for (cx, cy), r in discs:
        m = np.array([cx - pose[0], cy - pose[1]])
        along = d @ m  # |D| = 1: t^2 - 2 (D.m) t + |m|^2 - r^2 = 0
        disc2 = along**2 - (m @ m - r * r)
        t = np.where(disc2 >= 0.0, along - np.sqrt(np.maximum(disc2, 0.0)), np.inf)
        best = np.minimum(best, np.where(t >= 0.0, t, np.inf))
    return best
