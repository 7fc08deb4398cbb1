"""`scenaug drive --policy policy.onnx --connect tcp/ROBOT:7447`: the policy as a ROS 2 node over zenoh.

No ROS and no torch: LaserScan, Odometry and PoseStamped come in as CDR on the
keys ``zenoh-bridge-ros2dds`` (or ``rmw_zenoh``) uses, onnxruntime runs the
exported policy, and a Twist goes out on ``cmd_vel``. Per control step::

    sectors = pool(scan)                                   by angle, any LiDAR (scan.py)
    d, phi  = goal in the robot frame, from odometry       (both in the odometry frame)
    obs     = [sectors, d, phi, v_odom, w_odom]            clipped as in training
    (v, w)  = policy(obs)  -> cmd_vel

It stops (publishes zero velocity) and logs why: while there is no goal, when
the goal is in another frame than the odometry (no transform is known here),
when the scan or the odometry is older than ``--stale-after-s`` (the watchdog),
when the scan shows an obstacle in the way of the next command (the collision
guard, :class:`CollisionGuard`), on the goal (within the reach distance), and
on Ctrl-C/SIGTERM; a guard that lets go says so in one line. A malformed
message is one log line and is skipped; a scan that does not cover the trained
field of view ends the node with one error line, since no later scan of that
LiDAR can be better. Until the robot's router answers, it says what it waits
for, and Ctrl-C/SIGTERM end the wait (``open_when_reachable``).

The core (:class:`Controller`) is pure: a clock value and the latest inputs in,
a command out; :class:`DriveNode` is the shell (transport, loop, signals).
"""

from __future__ import annotations

import argparse
import enum
import logging
import math
import threading
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import numpy.typing as npt

from scenaug.common.config.sections import RuntimeConfig
from scenaug.common.errors import ConfigError
from scenaug.common.frames import goal_polar
from scenaug.common.lifecycle import Status, exit_now, install_stop_handlers
from scenaug.common.transport import Transport, open_when_reachable
from scenaug.deploy.robot.cdr import LASER_SCAN, ODOMETRY, POSE_STAMPED, TWIST, CdrError, Goal, Odom, RosKeys, Scan
from scenaug.deploy.robot.cdr import decode_goal, decode_odom, decode_scan, encode_twist
from scenaug.deploy.robot.policy import OnnxPolicy
from scenaug.deploy.robot.rmw_zenoh import RosNode
from scenaug.deploy.robot.scan import SectorPooler

if TYPE_CHECKING:  # rerun is imported only when --rerun asks for the view
    from scenaug.common.monitor.drive_view import DriveView

log = logging.getLogger("scenaug.drive")

MIN_HOLD = 0.75
"""Fraction of the control period a command is held at least, however fast scans come."""
GRACE = 1.25
"""Without a new scan, a command (a stop, once stale) goes out every GRACE control periods."""


class StopReason(enum.StrEnum):
    NO_GOAL = "no goal yet"
    GOAL_FRAME = "goal in another frame"
    NO_SCAN = "no scan yet"
    NO_ODOM = "no odometry yet"
    STALE_SCAN = "scan stale"
    STALE_ODOM = "odometry stale"
    OBSTACLE = "obstacle ahead"
    REACHED = "goal reached"
    INTERRUPTED = "interrupted"
    FAILED = "the node is failing"


GUARDS = frozenset({StopReason.STALE_SCAN, StopReason.STALE_ODOM, StopReason.OBSTACLE})
"""Stops by the watchdog (stale inputs) and the collision guard: their end is logged as a release."""


class Command(NamedTuple):
    v: float
    w: float
    stop: StopReason | None
    """Why the command is zero, or None while driving."""
    detail: str = ""
    obs: npt.NDArray[np.float32] | None = None
    sectors: npt.NDArray[np.float32] | None = None


@dataclass
class Inputs:
    """The latest message of each topic and its arrival time (monotonic); written by transport threads."""

    scan: Scan | None = None
    scan_at: float = -math.inf
    odom: Odom | None = None
    odom_at: float = -math.inf
    goal: Goal | None = None
    lock: threading.Lock = field(default_factory=threading.Lock)
    new_scan: threading.Event = field(default_factory=threading.Event)


@dataclass(frozen=True)
class CollisionGuard:
    """Stops the robot when the scan shows an obstacle in the way of the command.

    The LiDAR is taken to sit at the robot's centre, as in training. With the
    command's linear velocity v != 0 the robot can still cover, before a later
    command takes over, D = (max(|v|, |v_odom|) + |v|) * period: one period for
    the command in flight, one for this. (Taking at least |v| for the first, even
    at rest, keeps a stopped robot stopped: with |v_odom| = 0 the guard would let
    go, creep one period closer and stop again.) A return at (x, y) in the robot frame, ahead in the direction of
    travel (sign(v) x > 0), blocks the command when it lies within
    ``radius_m + margin_m`` of the segment from the centre to (sign(v) D, 0), i.e.
    inside the disk the robot sweeps plus the margin. A turn on the spot (v = 0)
    cannot hit anything with a round robot and is never blocked.
    """

    radius_m: float
    margin_m: float
    period_s: float

    def blocking(self, scan: Scan, v: float, v_odom: float) -> tuple[float, float] | None:
        """(range, bearing in rad) of the nearest blocking return, or None when the way is clear."""
        if v == 0.0:
            return None
        direction = 1.0 if v > 0.0 else -1.0
        reach = (abs(v) + max(abs(v), abs(v_odom))) * self.period_s
        r = np.asarray(scan.ranges, dtype=np.float64)
        theta = scan.angle_min + scan.angle_increment * np.arange(r.size, dtype=np.float64)
        with np.errstate(invalid="ignore"):
            valid = np.isfinite(r) & (r >= scan.range_min) & (r <= scan.range_max)
        ahead_x = direction * r * np.cos(theta)
        y = r * np.sin(theta)
        ahead = valid & (ahead_x > 0.0)
        if not ahead.any():
            return None
        along = np.clip(ahead_x, 0.0, reach)
        dist = np.hypot(ahead_x - along, y)
        inside = ahead & (dist < self.radius_m + self.margin_m)
        if not inside.any():
            return None
        i = int(np.flatnonzero(inside)[np.argmin(r[inside])])
        return float(r[i]), float((theta[i] + math.pi) % (2.0 * math.pi) - math.pi)


class Controller:
    """The drive node's pure core: ``step(now, inputs)`` -> the command to publish."""

    def __init__(self, policy: OnnxPolicy, stale_after_s: float, reach_m: float,
                 guard: CollisionGuard | None = None) -> None:
        self.policy, self.stale_after_s, self.reach_m, self.guard = policy, stale_after_s, reach_m, guard
        self.pooler = SectorPooler(policy.info.lidar)
        self.reached_goal: Goal | None = None

    def step(self, now: float, scan: Scan | None, scan_at: float, odom: Odom | None, odom_at: float,
             goal: Goal | None) -> Command:
        if scan is None:
            return Command(0.0, 0.0, StopReason.NO_SCAN)
        sectors = self.pooler.pool(scan)  # ScanGeometryError: the LiDAR cannot serve this policy
        if now - scan_at > self.stale_after_s:
            return Command(0.0, 0.0, StopReason.STALE_SCAN, f"{now - scan_at:.2f} s since the last scan")
        if odom is None:
            return Command(0.0, 0.0, StopReason.NO_ODOM)
        if now - odom_at > self.stale_after_s:
            return Command(0.0, 0.0, StopReason.STALE_ODOM, f"{now - odom_at:.2f} s since the last odometry")
        if goal is None:
            return Command(0.0, 0.0, StopReason.NO_GOAL)
        if goal.frame_id and odom.frame_id and goal.frame_id != odom.frame_id:
            # e.g. nav2's goal_pose in "map": without the map -> odom transform (TF) its
            # coordinates mean another place; refuse it rather than drive somewhere else.
            return Command(0.0, 0.0, StopReason.GOAL_FRAME,
                           f"goal frame {goal.frame_id!r} is not the odometry frame {odom.frame_id!r} and no "
                           f"transform is known here: send the goal in {odom.frame_id!r}")
        d, phi = goal_polar((odom.x, odom.y, odom.yaw), (goal.x, goal.y))
        if goal == self.reached_goal or d < self.reach_m:
            self.reached_goal = goal
            return Command(0.0, 0.0, StopReason.REACHED, f"({goal.x:.2f}, {goal.y:.2f}), {d:.3f} m away")
        obs = np.concatenate([sectors, np.array([d, phi, odom.v, odom.w], dtype=np.float32)]).astype(np.float32)
        _, (v, w) = self.policy.act(obs)
        if self.guard is not None and (hit := self.guard.blocking(scan, v, odom.v)) is not None:
            return Command(0.0, 0.0, StopReason.OBSTACLE,
                           f"return at {hit[0]:.2f} m, {math.degrees(hit[1]):.0f} deg, within radius "
                           f"{self.guard.radius_m:.2f} + margin {self.guard.margin_m:.2f} m of the way of "
                           f"v {v:.2f} m/s", obs, sectors)
        return Command(v, w, None, f"goal {d:.2f} m at {math.degrees(phi):.0f} deg", obs, sectors)


@dataclass(frozen=True)
class DriveSettings:
    keys: RosKeys
    period_s: float
    stale_after_s: float
    reach_m: float
    guard: CollisionGuard | None = None
    """None: the collision guard is off (``--collision-guard off``)."""


class DriveNode:
    """Subscribes, runs the controller once per scan (at most once per ``MIN_HOLD`` period, at
    least once per period), publishes cmd_vel; ``run(stop)`` returns the exit status."""

    def __init__(self, transport: Transport, policy: OnnxPolicy, settings: DriveSettings, view: DriveView | None = None) -> None:
        self.transport, self.settings, self.view = transport, settings, view
        self.controller = Controller(policy, settings.stale_after_s, settings.reach_m, settings.guard)
        self.inputs = Inputs()
        self.malformed = 0
        self.latencies_s: list[tuple[float, float]] = []
        """(scan arrival -> cmd_vel, scan taken by the loop -> cmd_vel) of each policy command."""
        self._stopped_for: StopReason | None = None
        self.ros: RosNode | None = None

    # --- transport threads -------------------------------------------------------------
    def _bad(self, exc: CdrError) -> None:
        self.malformed += 1
        if self.malformed <= 10 or self.malformed % 100 == 0:
            log.warning("skipped a malformed message (%d so far): %s", self.malformed, exc)

    def on_scan(self, _key: str, payload: bytes) -> None:
        try:
            scan = decode_scan(payload)
        except CdrError as exc:
            return self._bad(exc)
        with self.inputs.lock:
            self.inputs.scan, self.inputs.scan_at = scan, time.monotonic()
        self.inputs.new_scan.set()

    def on_odom(self, _key: str, payload: bytes) -> None:
        try:
            odom = decode_odom(payload)
        except CdrError as exc:
            return self._bad(exc)
        with self.inputs.lock:
            self.inputs.odom, self.inputs.odom_at = odom, time.monotonic()

    def on_goal(self, _key: str, payload: bytes) -> None:
        try:
            goal = decode_goal(payload)
        except CdrError as exc:
            return self._bad(exc)
        with self.inputs.lock:
            if goal == self.inputs.goal:
                return  # the same goal again (a republishing sender): nothing new
            self.inputs.goal = goal
        log.info("new goal (%.2f, %.2f) in frame %r", goal.x, goal.y, goal.frame_id)

    # --- the loop ------------------------------------------------------------------------
    def run(self, stop: threading.Event) -> Status:
        keys, period = self.settings.keys, self.settings.period_s
        self.ros = ros = RosNode(self.transport, keys, "scenaug_drive")
        cmd = ros.publisher(keys.cmd_topic, TWIST)
        for topic, msgtype, callback in ((keys.scan_topic, LASER_SCAN, self.on_scan),
                                         (keys.odom_topic, ODOMETRY, self.on_odom),
                                         (keys.goal_topic, POSE_STAMPED, self.on_goal)):
            ros.subscribe(topic, msgtype, callback, capacity=4)
        log.info("drive: scan %s, odom %s, goal %s -> cmd_vel %s, every %.2f s", keys.scan, keys.odom, keys.goal,
                 keys.cmd_vel, period)
        last_cmd = last_fresh = -math.inf
        try:
            while not stop.is_set():
                # Act on each new scan, but hold a command made on a scan for most of a period (the
                # policy was trained with actions held for one); without scans, act once a period
                # (plus a grace for the scans' jitter, so a late scan does not cost a spare command).
                wait_s = last_fresh + MIN_HOLD * period - time.monotonic()
                if wait_s > 0.0:
                    stop.wait(wait_s)
                    continue
                fresh = self.inputs.new_scan.wait(timeout=max(0.0, last_cmd + GRACE * period - time.monotonic()))
                if stop.is_set():
                    break
                now = time.monotonic()
                self.inputs.new_scan.clear()
                with self.inputs.lock:
                    i = self.inputs
                    args = (i.scan, i.scan_at, i.odom, i.odom_at, i.goal)
                command = self.controller.step(now, *args)
                cmd.put(encode_twist(command.v, command.w))
                last_cmd = time.monotonic()
                if fresh:
                    last_fresh = last_cmd
                    if command.stop is None:
                        self.latencies_s.append((last_cmd - args[1], last_cmd - now))
                self._report(command, args[0])
        except BaseException as exc:  # e.g. a scan the policy cannot use: stop the robot, then say why
            cmd.put(encode_twist(0.0, 0.0))
            self._log_stop(Command(0.0, 0.0, StopReason.FAILED, str(exc).splitlines()[0] if str(exc) else type(exc).__name__))
            raise
        cmd.put(encode_twist(0.0, 0.0))  # the last word on cmd_vel is always a stop
        self._log_stop(Command(0.0, 0.0, StopReason.INTERRUPTED, "shutting down"))
        self._summary()
        return Status.INTERRUPTED

    def _report(self, command: Command, scan: Scan | None) -> None:
        if self._stopped_for in GUARDS and command.stop is not self._stopped_for:
            assert self._stopped_for is not None
            log.info("guard released: %s cleared", self._stopped_for.value)
        if command.stop is None:
            if self._stopped_for is not None:
                log.info("driving: %s", command.detail)
            self._stopped_for = None
        else:
            self._log_stop(command)
        if self.view is not None:
            self._show(command, scan)

    def _show(self, command: Command, scan: Scan | None) -> None:
        assert self.view is not None
        angles = None if scan is None else scan.angle_min + scan.angle_increment * np.arange(scan.ranges.size)
        goal_xy = None
        if command.obs is not None:
            d, phi = float(command.obs[-4]), float(command.obs[-3])
            goal_xy = (d * math.cos(phi), d * math.sin(phi))
        self.view.step(angles, None if scan is None else scan.ranges, command.sectors, goal_xy, command.v, command.w,
                       command.stop.value if command.stop else "")

    def _log_stop(self, command: Command) -> None:
        if command.stop is not self._stopped_for:
            assert command.stop is not None
            log.info("stop: %s%s", command.stop.value, f" ({command.detail})" if command.detail else "")
            self._stopped_for = command.stop

    def _summary(self) -> None:
        if self.ros is not None and (notes := self.ros.summary()):
            log.info("incoming rmw_zenoh samples: %s", notes)
        if self.latencies_s:
            ms = np.percentile(np.array(self.latencies_s) * 1e3, [50, 99], axis=0)
            log.info("drive loop latency over %d commands: scan arrival -> cmd_vel p50 %.2f ms, p99 %.2f ms "
                     "(a scan sooner than %.2f periods after the last command waits); policy step -> cmd_vel "
                     "p50 %.2f ms, p99 %.2f ms", len(self.latencies_s), ms[0, 0], ms[1, 0], MIN_HOLD, ms[0, 1], ms[1, 1])


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--policy", required=True, help="the ONNX file written by `scenaug export`")
    parser.add_argument("--connect", default="tcp/127.0.0.1:7447", help="the robot's zenoh router or bridge")
    parser.add_argument("--zenoh-config", default="", help="zenoh JSON5 file layered under the flags")
    parser.add_argument("--zenoh", action="append", default=[], metavar="KEY:VALUE", help="zenoh config override")
    add_ros_arguments(parser)
    parser.add_argument("--period-s", type=float, default=None, help="control period (default: the training one)")
    parser.add_argument("--stale-after-s", type=float, default=0.5,
                        help="watchdog: stop when the last scan or odometry is older than this (inf: never)")
    parser.add_argument("--collision-guard", choices=("on", "off"), default="on",
                        help="stop when the scan shows an obstacle in the way of the command (default on)")
    parser.add_argument("--robot-radius-m", type=float, default=0.2,
                        help="the base's radius for the collision guard (default 0.2, the training robot's)")
    parser.add_argument("--guard-margin-m", type=float, default=0.05,
                        help="clearance beyond the radius the collision guard keeps (default 0.05)")
    parser.add_argument("--reach-m", type=float, default=None, help="goal reach distance (default: the training tolerance)")
    parser.add_argument("--rerun", nargs="+", default=None, metavar="SINK",
                        help="live view: spawn | save DIR | connect URL")


def add_ros_arguments(parser: argparse.ArgumentParser) -> None:
    """Key format, prefix and topic names (shared with sim-robot)."""
    parser.add_argument("--key-format", choices=("bridge", "rmw_zenoh"), default="bridge",
                        help="zenoh-bridge-ros2dds keys (<prefix>/<topic>) or rmw_zenoh's (<domain>/<topic>/<type>/<hash>)")
    parser.add_argument("--key-prefix", default="", help="prefix of every topic key, e.g. the bridge's namespace")
    parser.add_argument("--domain-id", type=int, default=0, help="ROS_DOMAIN_ID (rmw_zenoh keys)")
    for name, default in (("scan", "scan"), ("odom", "odom"), ("goal", "goal_pose"), ("cmd", "cmd_vel")):
        parser.add_argument(f"--{name}-topic", default=default, help=f"topic name (default {default})")


def ros_keys(args: argparse.Namespace) -> RosKeys:
    return RosKeys(args.key_format, args.key_prefix, args.domain_id, args.scan_topic, args.odom_topic,
                   args.goal_topic, args.cmd_topic)


def settings_from(args: argparse.Namespace, policy: OnnxPolicy) -> DriveSettings:
    """The drive settings of the command line; ConfigError names a bad flag."""
    info = policy.info
    period = args.period_s or info.control_period_s
    if not args.stale_after_s > 0.0:
        raise ConfigError(f"--stale-after-s {args.stale_after_s}: must be > 0 (inf turns the watchdog off)")
    if not (args.robot_radius_m > 0.0 and math.isfinite(args.robot_radius_m)):
        raise ConfigError(f"--robot-radius-m {args.robot_radius_m}: must be a positive number")
    if not (args.guard_margin_m >= 0.0 and math.isfinite(args.guard_margin_m)):
        raise ConfigError(f"--guard-margin-m {args.guard_margin_m}: must be >= 0")
    guard = CollisionGuard(args.robot_radius_m, args.guard_margin_m, period) if args.collision_guard == "on" else None
    return DriveSettings(ros_keys(args), period, args.stale_after_s,
                         info.goal_tolerance_m if args.reach_m is None else args.reach_m, guard)


def run(args: argparse.Namespace) -> int:
    stop = install_stop_handlers()
    policy = OnnxPolicy.load(args.policy)
    info = policy.info
    settings = settings_from(args, policy)
    log.info("policy %s: %s, version %d, LiDAR %g deg / %d sectors, v_max %.2f, w_max %.2f", args.policy,
             info.method.get("name"), info.policy_version, info.lidar.fov_deg, info.lidar.sectors, info.v_max, info.w_max)
    guard = settings.guard
    log.info("watchdog: stop on scan or odometry older than %g s; collision guard %s", settings.stale_after_s,
             f"on (radius {guard.radius_m:g} m + margin {guard.margin_m:g} m)" if guard else "off")
    view: DriveView | None = None
    if args.rerun:
        from scenaug.common.monitor.drive_view import DriveView

        view = DriveView.open(args.rerun, info.lidar.fov_deg, info.lidar.sectors)
    runtime = RuntimeConfig(connect=args.connect, zenoh_config=args.zenoh_config)
    try:
        transport = open_when_reachable(runtime, "client", args.zenoh, stop=stop, peer="robot's zenoh router")
        if transport is None:
            log.info("stopped while waiting for the robot's zenoh router at %s: nothing was sent", args.connect)
        else:
            with transport:
                return int(DriveNode(transport, policy, settings, view).run(stop))
    finally:
        if view is not None:
            view.close()
    exit_now(int(Status.INTERRUPTED))  # the open that never answered cannot be cancelled
    return int(Status.INTERRUPTED)
