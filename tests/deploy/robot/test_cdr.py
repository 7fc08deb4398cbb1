"""CDR round trips, field layouts against the ROS 2 .msg definitions, and the key formats."""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from rosbags.typesys import get_types_from_msg

from scenaug.deploy.robot import cdr
from scenaug.deploy.robot.cdr import CdrError, Goal, Odom, RosKeys, Scan

# The definitions as in ros2/common_interfaces and rcl_interfaces (Jazzy), comments dropped.
ROS2_MSGS = {
    "sensor_msgs/msg/LaserScan": "std_msgs/Header header\nfloat32 angle_min\nfloat32 angle_max\n"
    "float32 angle_increment\nfloat32 time_increment\nfloat32 scan_time\nfloat32 range_min\n"
    "float32 range_max\nfloat32[] ranges\nfloat32[] intensities\n",
    "nav_msgs/msg/Odometry": "std_msgs/Header header\nstring child_frame_id\n"
    "geometry_msgs/PoseWithCovariance pose\ngeometry_msgs/TwistWithCovariance twist\n",
    "geometry_msgs/msg/PoseStamped": "std_msgs/Header header\ngeometry_msgs/Pose pose\n",
    "geometry_msgs/msg/Twist": "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular\n",
    "geometry_msgs/msg/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/msg/Pose": "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation\n",
    "geometry_msgs/msg/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/msg/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n",
    "geometry_msgs/msg/PoseWithCovariance": "geometry_msgs/Pose pose\nfloat64[36] covariance\n",
    "geometry_msgs/msg/TwistWithCovariance": "geometry_msgs/Twist twist\nfloat64[36] covariance\n",
    "std_msgs/msg/Header": "builtin_interfaces/Time stamp\nstring frame_id\n",
    "builtin_interfaces/msg/Time": "int32 sec\nuint32 nanosec\n",
}


def _fields(defs: tuple[list[object], list[tuple[str, object]]]) -> list[tuple[str, object]]:
    return list(defs[1])


@pytest.mark.parametrize("msgtype", sorted(ROS2_MSGS))
def test_field_layouts_match_the_ros2_message_definitions(msgtype: str) -> None:
    expected = get_types_from_msg(ROS2_MSGS[msgtype], msgtype)[msgtype]
    assert _fields(cdr.typestore().fielddefs[msgtype]) == _fields(expected)


def test_twist_bytes_are_the_cdr_layout() -> None:
    # Little-endian CDR encapsulation header, then six float64 (aligned from the header's end).
    assert cdr.encode_twist(0.3, -0.7) == b"\x00\x01\x00\x00" + struct.pack("<6d", 0.3, 0, 0, 0, 0, -0.7)
    assert cdr.decode_twist(cdr.encode_twist(0.3, -0.7)) == (0.3, -0.7)


def test_laser_scan_bytes_are_the_cdr_layout() -> None:
    ranges = np.array([1.0, np.inf, np.nan], dtype=np.float32)
    scan = Scan(12.5, "laser", -2.0, 0.25, 0.05, 5.0, ranges)
    frame = b"laser\x00"
    body = struct.pack("<iI", 12, 500_000_000) + struct.pack("<I", len(frame)) + frame + b"\x00\x00"  # pad to 4
    body += struct.pack("<7f", -2.0, -1.5, 0.25, 0.0, 0.0, 0.05, 5.0)
    body += struct.pack("<I3f", 3, *ranges) + struct.pack("<I", 0)
    assert cdr.encode_scan(scan) == b"\x00\x01\x00\x00" + body


def test_round_trips() -> None:
    scan = Scan(3.25, "laser", -2.35, 0.0043633, 0.0, 5.0, np.linspace(0.1, 5.0, 1080, dtype=np.float32))
    back = cdr.decode_scan(cdr.encode_scan(scan))
    assert (back.stamp_s, back.frame_id, back.range_max) == (3.25, "laser", 5.0)
    assert back.angle_min == pytest.approx(-2.35, abs=1e-6) and back.angle_increment == pytest.approx(0.0043633, rel=1e-6)
    np.testing.assert_array_equal(back.ranges, scan.ranges)
    odom = Odom(7.0, "odom", 1.5, -2.0, 2.5, 0.4, -0.3)
    got = cdr.decode_odom(cdr.encode_odom(odom))
    assert (got.x, got.y, got.v, got.w, got.frame_id) == (1.5, -2.0, 0.4, -0.3, "odom")
    assert got.yaw == pytest.approx(2.5, abs=1e-12)
    assert cdr.decode_goal(cdr.encode_goal(Goal(1.0, "odom", 2.0, 3.0))) == Goal(1.0, "odom", 2.0, 3.0)


def test_yaw_of_quaternion() -> None:
    for yaw in (-3.0, -1.0, 0.0, 0.5, 3.1):
        assert cdr.yaw_of(0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)) == pytest.approx(yaw)


@pytest.mark.parametrize("payload", [b"", b"\x00\x01\x00\x00abc", b"\x00\x01\x00\x00" + b"\xff" * 40])
def test_malformed_payloads_raise_one_line_cdr_errors(payload: bytes) -> None:
    with pytest.raises(CdrError) as info:
        cdr.decode_scan(payload)
    assert "\n" not in str(info.value) and "LaserScan" in str(info.value)


def test_bridge_keys_and_prefix() -> None:
    keys = RosKeys("bridge", prefix="/robot1/", scan_topic="/front/scan")
    assert (keys.scan, keys.odom, keys.goal, keys.cmd_vel) == ("robot1/front/scan", "robot1/odom", "robot1/goal_pose", "robot1/cmd_vel")
    assert RosKeys().scan == "scan"


def test_rmw_zenoh_keys_carry_computed_type_hashes() -> None:
    # The published RIHS01 hash of std_msgs/msg/String (REP 2016), computed from its definition.
    assert cdr.typestore().hash_rihs01("std_msgs/msg/String") == (
        "RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18"
    )
    keys = RosKeys("rmw_zenoh", domain_id=3)
    assert keys.cmd_vel == "3/cmd_vel/geometry_msgs::msg::dds_::Twist_/" + cdr.typestore().hash_rihs01(cdr.TWIST)
    assert keys.scan.startswith("3/scan/sensor_msgs::msg::dds_::LaserScan_/RIHS01_")


def test_bad_topic_names_are_refused() -> None:
    with pytest.raises(ValueError, match="topic"):
        RosKeys(scan_topic="scan/*")
