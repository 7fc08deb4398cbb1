"""End to end over real zenoh: `scenaug sim-robot` and `scenaug drive` as two processes.

The commands are the README's "On a ROS 2 robot" ones, with the simulator standing
in for the robot and its bridge, and the drive node run without torch.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
from scenaug.common.monitor.sinks import read_recording
from robot_testing import GOAL, START, Procs, free_port, loopback



def sim_robot_argv(port: int, *extra: str) -> list[str]:
    return ["sim-robot", "--map", "env3", "--listen", loopback(port), "--start", *map(str, START),
            "--goal", *map(str, GOAL), *extra]


@pytest.mark.slow
@pytest.mark.parametrize(
    "lidar,keys,rerun",
    [
        ([], [], True),
        (["--lidar-beams", "720"], ["--key-format", "rmw_zenoh", "--domain-id", "7"], False),
        (["--lidar-beams", "360", "--lidar-fov-deg", "360"], ["--key-prefix", "robot1"], False),
    ],
    ids=["1080-270-rerun", "720-270-rmw_zenoh", "360-360-prefix"],
)
def test_the_exported_policy_drives_the_sim_robot_to_its_goal(
    onnx_path: Path, tmp_path: Path, lidar: list[str], keys: list[str], rerun: bool
) -> None:
    port = free_port()
    view = ["--rerun", "save", str(tmp_path / "view")] if rerun else []
    with Procs(tmp_path) as procs:
        robot = procs.start("sim-robot", sim_robot_argv(port, *lidar, *keys))
        # Without rerun the drive node runs as on a robot: torch, pymunk, gymnasium, rerun unimportable.
        drive = procs.start("drive", ["drive", "--policy", str(onnx_path), "--connect", loopback(port), *keys, *view],
                            robot_install=not rerun)
        robot.wait_output("reached goal (2.50, 1.20)", 60)
        drive.wait_output("stop: goal reached", 10)
        assert "collided" not in robot.output()
        assert drive.interrupt() == 130 and robot.interrupt() == 130
    steps = int(re.search(r"reached goal .* after (\d+) steps", robot.output()).group(1))  # type: ignore[union-attr]
    out = drive.output()
    latency = re.search(r"drive loop latency .*", out)
    print(f"e2e ({' '.join(lidar) or '1080 beams, 270 deg'}): goal reached after {steps} control steps; "
          f"{latency.group(0) if latency else 'no latency line'}")
    assert "Traceback" not in out + robot.output() and "stop: interrupted" in out
    if rerun:
        (rrd,) = (tmp_path / "view" / "rerun").glob("*.rrd")
        rows = read_recording(rrd).rows
        for entity in ("/drive/scan", "/drive/sectors", "/drive/goal", "/drive/cmd", "/drive/cmd/v", "/drive/log"):
            assert entity in rows, entity
