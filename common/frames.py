"""Poses and the goal in the robot's frame: one convention for the simulator and the robot.

The policy sees the goal as (distance, angle) in the robot frame, with the angle in
(-pi, pi]; the simulator (``actors/world``) builds its observation with it, and the drive
node (``deploy/robot/drive.py``) must hand the exported policy the same numbers, or a goal
straight behind reads +pi in training and -pi on the robot.

    >>> goal_polar((0.0, 0.0, 0.0), (-1.0, 0.0))
    (1.0, 3.141592653589793)
"""

from __future__ import annotations

import math

Pose = tuple[float, float, float]
"""(x, y, yaw): metres, metres, radians."""


def wrap_angle(a: float) -> float:
    """Angle in (-pi, pi]."""
    w = math.fmod(a + math.pi, 2.0 * math.pi)
    if w <= 0.0:
        w += 2.0 * math.pi
    return w - math.pi


def goal_polar(pose: Pose, goal: tuple[float, float]) -> tuple[float, float]:
    """Goal distance and angle in the robot frame, angle in (-pi, pi]."""
    dx, dy = goal[0] - pose[0], goal[1] - pose[1]
    return math.hypot(dx, dy), wrap_angle(math.atan2(dy, dx) - pose[2])
