"""The drive node's collision guard and watchdog, against `scenaug sim-robot` (real processes, real zenoh).

Before: a policy heading into a wall drove the simulated robot into it (the node had
no look at the scan beyond the policy's own input), and nothing said when a stop ended.
"""

from __future__ import annotations

import math
import re
import time
from pathlib import Path

import pytest
import torch
from robot_testing import CHECKPOINT, Procs, free_port, loopback, wait_for

from scenaug.common.transport.zenoh import ZenohTransport
from scenaug.deploy.cli import main
from scenaug.deploy.robot import cdr
from scenaug.deploy.robot.cdr import RosKeys

pytestmark = pytest.mark.slow  # real drive and sim-robot processes for seconds each

FACING_WALL = (1.0, 1.2, math.pi)
"""In env3, 1.0 m from the map's west wall (x = 0), facing it."""
BEYOND_WALL = (-1.0, 1.2)


@pytest.fixture(scope="module")
def reckless_onnx(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The test policy with its head zeroed and biased: tanh(3) -> v = 0.5 m/s straight on, whatever it sees."""
    state = torch.load(CHECKPOINT, weights_only=True)
    head_w, head_b = state["policy"]["head.weight"], state["policy"]["head.bias"]
    state["policy"]["head.weight"] = torch.zeros_like(head_w)
    state["policy"]["head.bias"] = torch.tensor([3.0, 0.0, *head_b[2:].tolist()], dtype=head_b.dtype)
    folder = tmp_path_factory.mktemp("reckless")
    torch.save(state, folder / "reckless.pt")
    assert main(["export", str(folder / "reckless.pt"), "--out", str(folder / "reckless.onnx")]) == 0
    return folder / "reckless.onnx"


def stopped_at(sim_output: str) -> tuple[float, float]:
    m = re.search(r"sim robot stopped at \(([-\d.]+), ([-\d.]+)\)", sim_output)
    assert m, "no final pose in the sim robot's log"
    return float(m.group(1)), float(m.group(2))


@pytest.mark.parametrize("guard", ["on", "off"])
def test_the_guard_stops_a_policy_that_would_hit_the_wall(reckless_onnx: Path, tmp_path: Path, guard: str) -> None:
    port = free_port()
    with Procs(tmp_path) as procs:
        robot = procs.start("sim-robot", ["sim-robot", "--map", "env3", "--listen", loopback(port),
                                          "--start", *map(str, FACING_WALL), "--goal", *map(str, BEYOND_WALL)])
        flags = ["--collision-guard", "off"] if guard == "off" else []  # on by default
        drive = procs.start("drive", ["drive", "--policy", str(reckless_onnx), "--connect", loopback(port), *flags],
                            robot_install=True)
        if guard == "off":  # the control: this policy does hit the wall
            robot.wait_output("collided", 60)
            drive.interrupt()
            robot.interrupt()
            return
        drive.wait_output("stop: obstacle ahead", 60)
        # Held: a few more periods pass and the robot stays put, short of the wall.
        t = time.monotonic()
        wait_for(lambda: time.monotonic() - t > 1.5, 5, "1.5 s of standing")
        assert drive.interrupt() == 130 and robot.interrupt() == 130
    out, sim = drive.output(), robot.output()
    assert "collided" not in sim, "the robot hit the wall with the guard on"
    x, _ = stopped_at(sim)
    assert 0.2 < x < 0.6, f"stopped at x = {x:.2f}: not short of the wall at x = 0 (radius 0.2)"
    engaged = [ln for ln in out.splitlines() if "stop: obstacle ahead" in ln]
    assert len(engaged) == 1 and "within radius 0.20 + margin 0.05 m" in engaged[0], "engaged more than once"
    assert "guard released" not in out, "the guard let go while the wall was still there"
    assert "Traceback" not in out + sim


def test_the_watchdog_zeroes_cmd_vel_when_the_lidar_goes_silent(onnx_path: Path, tmp_path: Path) -> None:
    port = free_port()
    keys = RosKeys()
    with Procs(tmp_path) as procs:
        robot = procs.start("sim-robot", ["sim-robot", "--map", "env3", "--listen", loopback(port),
                                          "--start", "1.0", "1.2", "0.0", "--goal", "5.0", "1.2",
                                          "--scan-stops-after-s", "4"])
        wait_for(lambda: "sim robot at" in robot.output(), 60, "the sim robot")
        scans: list[float] = []
        cmds: list[tuple[float, float, float]] = []
        with ZenohTransport.open("client", connect=[loopback(port)]) as watcher:
            watcher.subscribe(keys.scan, lambda _k, _p: scans.append(time.monotonic()))
            watcher.subscribe(keys.cmd_vel, lambda _k, p: cmds.append((time.monotonic(), *cdr.decode_twist(p))))
            drive = procs.start("drive", ["drive", "--policy", str(onnx_path), "--connect", loopback(port),
                                          "--stale-after-s", "0.5"], robot_install=True)
            wait_for(lambda: any(v > 0.0 for _, v, _ in cmds), 60, "motion")
            robot.wait_output("LiDAR silent", 30)
            drive.wait_output("stop: scan stale", 10)
            last_scan = scans[-1]
            wait_for(lambda: cmds and cmds[-1][0] > last_scan + 2.0, 10, "2 s of cmd_vel after the last scan")
            after = [(t - last_scan, v, w) for t, v, w in cmds if t > last_scan]
            assert drive.interrupt() == 130
        robot.interrupt()
    # Within the timeout plus one control period (and the grace of a late scan) cmd_vel is zero, and stays so.
    moving = [dt for dt, v, w in after if (v, w) != (0.0, 0.0)]
    assert not moving or max(moving) <= 0.5 + 0.25 + 0.2, f"moving {max(moving):.2f} s after the last scan"
    assert any((v, w) == (0.0, 0.0) for _, v, w in after)
    assert "collided" not in robot.output() and "Traceback" not in drive.output()
