"""The drive node: its pure controller, and the real process against a fake robot over zenoh."""

from __future__ import annotations

import math
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from robot_testing import Procs, free_port, loopback, wait_for

from scenaug.actors.world.scene import real_observation
from scenaug.common.transport.zenoh import ZenohTransport
from scenaug.deploy.robot import cdr
from scenaug.deploy.robot.cdr import Goal, Odom, RosKeys, Scan
from scenaug.deploy.robot.drive import Controller, StopReason
from scenaug.deploy.robot.policy import OnnxPolicy
from scenaug.deploy.robot.scan import ScanGeometryError

STEP = math.radians(270) / 1080


def open_scan(beams: int = 1080, fov_deg: float = 270.0, r: float = 3.0) -> Scan:
    step = math.radians(fov_deg) / beams
    return Scan(time.time(), "laser", -math.radians(fov_deg) / 2 + step / 2, step, 0.0, 5.0, np.full(beams, r, np.float32))


def test_controller_stops_for_each_reason_and_drives_otherwise(onnx_path: Path) -> None:
    ctl = Controller(OnnxPolicy.load(onnx_path), stale_after_s=0.5, reach_m=0.2)
    scan, odom, goal = open_scan(), Odom(0.0, "odom", 1.0, 1.0, 0.0, 0.0, 0.0), Goal(0.0, "odom", 3.0, 1.0)
    assert ctl.step(10.0, None, 0.0, odom, 10.0, goal).stop is StopReason.NO_SCAN
    assert ctl.step(10.0, scan, 9.0, odom, 10.0, goal).stop is StopReason.STALE_SCAN
    assert ctl.step(10.0, scan, 10.0, odom, 9.0, goal).stop is StopReason.STALE_ODOM
    assert ctl.step(10.0, scan, 10.0, odom, 10.0, None).stop is StopReason.NO_GOAL
    driving = ctl.step(10.0, scan, 10.0, odom, 10.0, goal)
    assert driving.stop is None and driving.obs is not None and driving.v > 0.0
    assert driving.obs[30:].tolist() == pytest.approx([2.0, 0.0, 0.0, 0.0])  # goal 2 m straight ahead, at rest
    near = Odom(0.0, "odom", 2.9, 1.0, 0.0, 0.0, 0.0)
    assert ctl.step(10.0, scan, 10.0, near, 10.0, goal).stop is StopReason.REACHED
    # A reached goal stays reached (no creeping back when odometry jitters), until a new one comes.
    assert ctl.step(10.0, scan, 10.0, odom, 10.0, goal).stop is StopReason.REACHED
    assert ctl.step(10.0, scan, 10.0, odom, 10.0, Goal(1.0, "odom", 3.0, 1.0)).stop is None


def test_controller_goal_angle_is_in_the_robot_frame(onnx_path: Path) -> None:
    ctl = Controller(OnnxPolicy.load(onnx_path), stale_after_s=0.5, reach_m=0.2)
    odom = Odom(0.0, "odom", 1.0, 1.0, math.pi / 2, 0.3, 0.1)  # facing +y
    cmd = ctl.step(0.0, open_scan(), 0.0, odom, 0.0, Goal(0.0, "odom", 0.0, 1.0))  # goal 1 m to the robot's left
    assert cmd.obs is not None and cmd.obs[30:].tolist() == pytest.approx([1.0, math.pi / 2, 0.3, 0.1], abs=1e-6)


def test_controller_sees_a_goal_behind_as_the_simulator_does(onnx_path: Path) -> None:
    """A goal straight behind is +pi in training (the world's (-pi, pi]); the drive node once
    wrapped to [-pi, pi) and showed the policy -pi, an input it never saw there."""
    ctl = Controller(OnnxPolicy.load(onnx_path), stale_after_s=0.5, reach_m=0.2)
    odom = Odom(0.0, "odom", 1.0, 1.0, 0.0, 0.0, 0.0)  # facing +x; the goal 1 m behind
    cmd = ctl.step(0.0, open_scan(), 0.0, odom, 0.0, Goal(0.0, "odom", 0.0, 1.0))
    sim = real_observation(np.zeros(30), (1.0, 1.0, 0.0), (0.0, 1.0), 0.0, 0.0)
    assert cmd.obs is not None and cmd.obs[31] == np.float32(sim[31]) == np.float32(math.pi)


def test_controller_refuses_a_scan_narrower_than_training(onnx_path: Path) -> None:
    ctl = Controller(OnnxPolicy.load(onnx_path), stale_after_s=0.5, reach_m=0.2)
    with pytest.raises(ScanGeometryError, match="does not cover the trained 270 deg"):
        ctl.step(0.0, open_scan(720, 180.0), 0.0, None, 0.0, None)


class FakeRobot:
    """The test as a robot behind the bridge: a router that publishes odometry and (while
    ``scanning``) scans every 0.1 s, the goal every 0.5 s, and records every cmd_vel."""

    def __init__(self, port: int) -> None:
        self.keys = RosKeys()
        self.transport = ZenohTransport.open("router", listen=[loopback(port)])
        self.cmds: list[tuple[float, float, float]] = []
        self.transport.subscribe(self.keys.cmd_vel, self._on_cmd)
        self.scanning = threading.Event()
        self.scanning.set()
        self.obstacle = threading.Event()
        """While set, the scans show a return 0.22 m straight ahead (inside radius 0.2 + margin 0.05)."""
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._publish, daemon=True)
        self.thread.start()

    def _on_cmd(self, _key: str, payload: bytes) -> None:
        self.cmds.append((time.monotonic(), *cdr.decode_twist(payload)))

    def _publish(self) -> None:
        goal = cdr.encode_goal(Goal(1.0, "odom", 4.0, 1.0))
        n = 0
        while not self.stop.wait(0.1):  # the robot's own sensor clock
            self.transport.publish(self.keys.odom, cdr.encode_odom(Odom(time.time(), "odom", 1.0, 1.0, 0.0, 0.0, 0.0)))
            if self.scanning.is_set():
                scan = open_scan()
                if self.obstacle.is_set():
                    scan.ranges[535:545] = 0.22
                self.transport.publish(self.keys.scan, cdr.encode_scan(scan))
            if n % 5 == 0:
                self.transport.publish(self.keys.goal, goal)
            n += 1

    def moving_since(self, t: float) -> bool:
        return any(v > 0.0 for at, v, _ in self.cmds if at > t)

    def stopped_since(self, t: float) -> bool:
        later = [(v, w) for at, v, w in self.cmds if at > t]
        return bool(later) and later[-1] == (0.0, 0.0)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=5)
        self.transport.close()


@pytest.fixture
def robot() -> Iterator[tuple[FakeRobot, int]]:
    port = free_port()
    fake = FakeRobot(port)
    try:
        yield fake, port
    finally:
        fake.close()


@pytest.mark.slow
def test_drive_stops_when_scans_stop_skips_bad_payloads_and_stops_on_ctrl_c(
    robot: tuple[FakeRobot, int], onnx_path: Path, tmp_path: Path
) -> None:
    fake, port = robot
    with Procs(tmp_path) as procs:
        drive = procs.start("drive", ["drive", "--policy", str(onnx_path), "--connect", loopback(port),
                                      "--stale-after-s", "0.5"], robot_install=True)
        wait_for(lambda: fake.moving_since(0.0), 60, "the drive node to command motion")
        # Scans stop: within the timeout (plus a period) the node commands zero and says why.
        t_stop = time.monotonic()
        fake.scanning.clear()
        drive.wait_output("stop: scan stale", 10)
        wait_for(lambda: fake.stopped_since(t_stop), 5, "a zero cmd_vel after the scans stopped")
        assert time.monotonic() - t_stop < 3.0
        # Garbage on the scan key: one log line, and the node goes on.
        fake.transport.publish(fake.keys.scan, b"\x00\x01\x00\x00garbage")
        drive.wait_output("skipped a malformed message", 10)
        fake.scanning.set()
        t_back = time.monotonic()
        drive.wait_output("driving:", 10)
        wait_for(lambda: fake.moving_since(t_back), 10, "motion once scans are back")
        assert "guard released: scan stale cleared" in drive.output()
        # An obstacle just ahead: the collision guard stops the robot, one line; gone, one line, and on.
        t_near = time.monotonic()
        fake.obstacle.set()
        drive.wait_output("stop: obstacle ahead", 10)
        wait_for(lambda: fake.stopped_since(t_near), 5, "a zero cmd_vel for the obstacle")
        t_clear = time.monotonic()
        fake.obstacle.clear()
        drive.wait_output("guard released: obstacle ahead cleared", 10)
        wait_for(lambda: fake.moving_since(t_clear), 10, "motion once the way is clear")
        assert drive.output().count("stop: obstacle ahead") == 1
        # Ctrl-C: a last zero command, the reason logged, exit status 130.
        t_int = time.monotonic()
        assert drive.interrupt() == 130
        assert fake.stopped_since(t_int) or wait_for(lambda: fake.stopped_since(t_int), 5, "the final stop")
        out = drive.output()
        assert "stop: interrupted" in out and "drive loop latency" in out and "Traceback" not in out


def test_drive_refuses_a_lidar_that_cannot_cover_the_trained_fov(onnx_path: Path, tmp_path: Path) -> None:
    port = free_port()
    with ZenohTransport.open("router", listen=[loopback(port)]) as transport, Procs(tmp_path) as procs:
        drive = procs.start("drive", ["drive", "--policy", str(onnx_path), "--connect", loopback(port)], robot_install=True)
        narrow = cdr.encode_scan(open_scan(720, 180.0))
        wait_for(lambda: transport.publish("scan", narrow) or drive.popen.poll() is not None, 60, "the drive node to refuse")
        assert drive.popen.wait(timeout=10) == 2
        lines = [ln for ln in drive.output().splitlines() if "error" in ln]
        assert lines == [lines[0]] and "does not cover the trained 270 deg field of view" in lines[0]


def test_controller_refuses_a_goal_in_another_frame_naming_it(onnx_path: Path) -> None:
    """nav2 setups publish goal_pose in "map"; the node works in the odometry frame and knows no
    transform between them. Before: the map coordinates were driven to as odometry ones."""
    ctl = Controller(OnnxPolicy.load(onnx_path), stale_after_s=0.5, reach_m=0.2)
    odom = Odom(0.0, "odom", 1.0, 1.0, 0.0, 0.0, 0.0)
    cmd = ctl.step(10.0, open_scan(), 10.0, odom, 10.0, Goal(0.0, "map", 3.0, 1.0))
    assert cmd.stop is StopReason.GOAL_FRAME and (cmd.v, cmd.w) == (0.0, 0.0)
    assert "'map'" in cmd.detail and "'odom'" in cmd.detail and "\n" not in cmd.detail
    # The odometry frame, or a goal that names no frame, is driven to.
    assert ctl.step(10.0, open_scan(), 10.0, odom, 10.0, Goal(0.0, "odom", 3.0, 1.0)).stop is None
    assert ctl.step(10.0, open_scan(), 10.0, odom, 10.0, Goal(0.0, "", 3.0, 1.0)).stop is None


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_drive_to_a_port_where_nothing_listens_says_so_and_stops_on_a_signal(
    onnx_path: Path, tmp_path: Path, sig: signal.Signals
) -> None:
    """Before: nothing after the policy line, and SIGINT/SIGTERM were ignored (blocked inside zenoh's open)."""
    endpoint = loopback(free_port())
    with Procs(tmp_path) as procs:
        drive = procs.start("drive", ["drive", "--policy", str(onnx_path), "--connect", endpoint], robot_install=True)
        out = drive.wait_output("waiting for the robot's zenoh router at", 60)
        assert f"waiting for the robot's zenoh router at {endpoint}; Ctrl-C stops" in out
        sent = time.monotonic()
        drive.popen.send_signal(sig)
        rc = drive.popen.wait(timeout=10)
        took = time.monotonic() - sent
    assert rc == 130 and took < 2.0, f"rc {rc} after {took:.1f} s"
    out = drive.output()
    assert f"stopped while waiting for the robot's zenoh router at {endpoint}: nothing was sent" in out
    assert "Traceback" not in out
