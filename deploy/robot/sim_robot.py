"""`scenaug sim-robot --map env3`: one pymunk world behind a fake ``zenoh-bridge-ros2dds``.

It is a zenoh router (as the bridge on a robot is) that, every control period,
executes the latest ``cmd_vel`` Twist along the exact arc for one period
(``World.move``; a Twist older than ``--cmd-timeout-s`` counts as zero, like a
base controller's watchdog), then publishes a LaserScan and an Odometry as CDR
on the bridge's keys. Goals on ``goal_pose`` are accepted and reported when
reached; ``--goal X Y`` also sends one, repeated every second as a stand-in
for RViz (a receiver sees the same goal each time).

With ``--key-format rmw_zenoh`` it behaves as an rmw_zenoh graph does: its
topics carry rmw_zenoh's attachments and liveliness tokens, and a ``cmd_vel``
without an attachment is dropped, as rmw_zenoh's subscription drops it
(``rmw_zenoh.py``). ``--scan-stops-after-s`` makes the LiDAR go silent after that
long (odometry goes on), to try the drive node's watchdog.

The LiDAR is configurable (``--lidar-beams``, ``--lidar-fov-deg``,
``--lidar-range-m``) so that a policy can be tried against another sensor. As
on a real LiDAR a missing return reads +inf, not the training's 5 m: the drive
node must map it.

    scenaug sim-robot --map env3 --task env3/task1 --listen tcp/127.0.0.1:7447 --goal 2.0 1.5
"""

from __future__ import annotations

import argparse
import logging
import math
import threading
import time

import numpy as np

from scenaug.actors.world.lidar import Lidar
from scenaug.actors.world.robot import Pose
from scenaug.actors.world.scene import World
from scenaug.common.config.sections import EnvConfig, RuntimeConfig
from scenaug.common.errors import ConfigError
from scenaug.common.frames import goal_polar
from scenaug.common.lifecycle import Status, install_stop_handlers
from scenaug.common.maps.catalog import load_map
from scenaug.common.transport import Transport, open_transport
from scenaug.deploy.robot.cdr import LASER_SCAN, ODOMETRY, POSE_STAMPED, TWIST, CdrError, Goal, Odom, RosKeys, Scan
from scenaug.deploy.robot.cdr import decode_goal, decode_twist, encode_goal, encode_odom, encode_scan
from scenaug.deploy.robot.drive import add_ros_arguments, ros_keys
from scenaug.deploy.robot.rmw_zenoh import RosNode

log = logging.getLogger("scenaug.sim_robot")

GOAL_REPEAT_S = 1.0


class SimRobot:
    """The world, the robot's pose and velocity, and the last command and goal."""

    def __init__(self, world: World, lidar: Lidar, pose: Pose, cmd_timeout_s: float) -> None:
        self.world, self.lidar, self.pose, self.cmd_timeout_s = world, lidar, pose, cmd_timeout_s
        self.v = self.w = 0.0
        self.cmd: tuple[float, float] = (0.0, 0.0)
        self.cmd_at = -math.inf
        self.goal: Goal | None = None
        self.reached: Goal | None = None
        self.collided = False
        self.steps = 0
        self.lock = threading.Lock()

    def on_cmd(self, _key: str, payload: bytes) -> None:
        try:
            v, w = decode_twist(payload)
        except CdrError as exc:
            log.warning("skipped a malformed cmd_vel: %s", exc)
            return
        with self.lock:
            self.cmd, self.cmd_at = (v, w), time.monotonic()

    def on_goal(self, _key: str, payload: bytes) -> None:
        try:
            goal = decode_goal(payload)
        except CdrError as exc:
            log.warning("skipped a malformed goal: %s", exc)
            return
        with self.lock:
            if goal != self.goal:
                log.info("goal (%.2f, %.2f)", goal.x, goal.y)
                self.goal = goal

    def step(self, period_s: float) -> None:
        """Hold the latest command for one period (zero if it is stale or the robot has crashed)."""
        with self.lock:
            v, w = self.cmd if time.monotonic() - self.cmd_at <= self.cmd_timeout_s else (0.0, 0.0)
        if self.collided:
            v = w = 0.0
        self.pose, hit = self.world.move(self.pose, v, w, self.world.cfg.robot_radius_m, duration=period_s)
        self.v, self.w = (0.0, 0.0) if hit else (v, w)
        self.steps += 1
        if hit and not self.collided:
            self.collided = True
            log.warning("collided at (%.2f, %.2f) after %d steps", self.pose[0], self.pose[1], self.steps)
        goal = self.goal
        if goal is not None and goal != self.reached:
            d, _ = goal_polar(self.pose, (goal.x, goal.y))
            if d < self.world.cfg.goal_tolerance_m:
                self.reached = goal
                log.info("reached goal (%.2f, %.2f) after %d steps: %.3f m away", goal.x, goal.y, self.steps, d)

    def scan(self, stamp_s: float) -> Scan:
        ranges = self.lidar.scan(np.array([self.pose]))[0].astype(np.float32)
        return Scan(stamp_s, "laser", float(self.lidar.angles[0]), float(self.lidar.step_rad), 0.0,
                    float(self.lidar.max_range), ranges)

    def odom(self, stamp_s: float) -> Odom:
        return Odom(stamp_s, "odom", self.pose[0], self.pose[1], self.pose[2], self.v, self.w)


def serve(transport: Transport, robot: SimRobot, keys: RosKeys, period_s: float, stop: threading.Event,
          goal: Goal | None, scan_stops_after_s: float = math.inf) -> Status:
    """Publish scan and odometry every period, executing commands in between, until ``stop``."""
    ros = RosNode(transport, keys, "sim_robot", require_attachment=True)
    scan_pub = ros.publisher(keys.scan_topic, LASER_SCAN)
    odom_pub = ros.publisher(keys.odom_topic, ODOMETRY)
    goal_pub = ros.publisher(keys.goal_topic, POSE_STAMPED)
    ros.subscribe(keys.cmd_topic, TWIST, robot.on_cmd, capacity=8)
    ros.subscribe(keys.goal_topic, POSE_STAMPED, robot.on_goal, capacity=8)
    log.info("sim robot at (%.2f, %.2f, %.2f): scan %s, odom %s, cmd_vel %s, goal %s", *robot.pose, keys.scan,
             keys.odom, keys.cmd_vel, keys.goal)
    next_tick = time.monotonic()
    next_goal = next_tick
    scan_until = next_tick + scan_stops_after_s
    while not stop.is_set():
        now = time.monotonic()
        if goal is not None and now >= next_goal:
            goal_pub.put(encode_goal(goal))
            next_goal = now + GOAL_REPEAT_S
        stamp = time.time()
        # Odometry first: a drive node that acts on each scan then sees the pose of that scan.
        odom_pub.put(encode_odom(robot.odom(stamp)))
        if now < scan_until:
            scan_pub.put(encode_scan(robot.scan(stamp)))
        elif scan_until > -math.inf:
            log.warning("LiDAR silent from now on (--scan-stops-after-s) at (%.2f, %.2f) after %d steps",
                        robot.pose[0], robot.pose[1], robot.steps)
            scan_until = -math.inf
        next_tick += period_s
        if stop.wait(max(0.0, next_tick - time.monotonic())):
            break
        robot.step(period_s)
    log.info("sim robot stopped at (%.2f, %.2f) after %d steps", robot.pose[0], robot.pose[1], robot.steps)
    return Status.INTERRUPTED


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--map", default="env3", help="map name (see `scenaug maps`), map .json or ROS map .yaml file")
    parser.add_argument("--listen", default="tcp/127.0.0.1:7447", help="the endpoint the drive node connects to")
    parser.add_argument("--zenoh", action="append", default=[], metavar="KEY:VALUE", help="zenoh config override")
    parser.add_argument("--task", default=None, help="start at this task's start pose (default: the map's first)")
    parser.add_argument("--start", type=float, nargs=3, default=None, metavar=("X", "Y", "YAW"), help="start pose")
    parser.add_argument("--goal", type=float, nargs=2, default=None, metavar=("X", "Y"),
                        help="also publish this goal on the goal topic (every second, like a patient RViz user)")
    parser.add_argument("--lidar-beams", type=int, default=1080)
    parser.add_argument("--lidar-fov-deg", type=float, default=270.0)
    parser.add_argument("--lidar-range-m", type=float, default=5.0)
    parser.add_argument("--period-s", type=float, default=0.2, help="control period: scan, odometry, motion")
    parser.add_argument("--cmd-timeout-s", type=float, default=0.5, help="a cmd_vel older than this reads zero")
    parser.add_argument("--scan-stops-after-s", type=float, default=math.inf,
                        help="the LiDAR goes silent after this long (to try a drive node's watchdog)")
    add_ros_arguments(parser)


def build_robot(args: argparse.Namespace) -> SimRobot:
    env = EnvConfig(map=args.map, control_period_s=args.period_s, lidar_range_m=args.lidar_range_m,
                    lidar_beams=args.lidar_beams, lidar_fov_deg=args.lidar_fov_deg, pooled_beams=1)
    spec = load_map(env.map, env.robot_radius_m)
    world = World(spec, env)
    seg_a, seg_b = spec.segments()
    lidar = Lidar(seg_a, seg_b, env.lidar_beams, math.radians(env.lidar_fov_deg), env.lidar_range_m, no_return=math.inf)
    if args.start is not None:
        pose: Pose = (args.start[0], args.start[1], args.start[2])
    else:
        tasks = {t.name: t for t in spec.tasks}
        name = args.task or spec.tasks[0].name
        task = tasks.get(name) or tasks.get(name.split("/")[-1])
        if task is None:
            raise ConfigError(f"--task {name!r}: map {spec.name} has tasks {', '.join(tasks)}")
        pose = (float(task.start_xy[0]), float(task.start_xy[1]), float(task.start_yaw))
    if world.clearance(pose[0], pose[1]) <= env.robot_radius_m:
        raise ConfigError(f"start ({pose[0]:.2f}, {pose[1]:.2f}) is inside an obstacle of {spec.name}")
    return SimRobot(world, lidar, pose, args.cmd_timeout_s)


def run(args: argparse.Namespace) -> int:
    stop = install_stop_handlers()
    robot = build_robot(args)
    goal = None if args.goal is None else Goal(time.time(), "odom", args.goal[0], args.goal[1])
    with open_transport(RuntimeConfig(listen=args.listen), "router", args.zenoh) as transport:
        return int(serve(transport, robot, ros_keys(args), args.period_s, stop, goal, args.scan_stops_after_s))


