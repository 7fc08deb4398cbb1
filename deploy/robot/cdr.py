"""ROS 2 messages as CDR bytes, and the zenoh key expressions ROS 2 topics travel on.

The drive node speaks ROS 2 without a ROS installation: ``zenoh-bridge-ros2dds``
(and ``rmw_zenoh``) carry each DDS sample on zenoh as its CDR payload, the
4-byte encapsulation header included. The message definitions come from
rosbags' typestore (the ROS 2 Jazzy ``.msg`` files, compiled in), so field
layouts are those of ROS itself and nothing here hand-packs bytes::

    payload = encode_twist(0.3, -0.2)                        # geometry_msgs/msg/Twist
    scan = decode_scan(sample_bytes)                         # LaserScan -> Scan, or CdrError
    keys = RosKeys("bridge", prefix="robot1")                # robot1/scan, robot1/cmd_vel, ...

Key formats:

- ``bridge``: ``zenoh-bridge-ros2dds`` maps ROS topic ``/ns/scan`` to key
  ``ns/scan`` (its ``namespace`` option adds a prefix): ``<prefix>/<topic>``.
- ``rmw_zenoh``: ``<domain_id>/<topic>/<dds type>/<type hash>``, e.g.
  ``0/scan/sensor_msgs::msg::dds_::LaserScan_/RIHS01_...``. The RIHS01 hashes
  are computed from the type definitions (REP 2016) by rosbags, the same
  algorithm ``rosidl`` runs; ``std_msgs/msg/String`` gives the published
  ``RIHS01_df668c74...`` (checked in the tests). This is rmw_zenoh's ``TopicInfo``
  key (``liveliness_utils.cpp``): the domain id, the fully qualified topic name without
  its leading '/', the DDS type name (``type_support_common.cpp``), the stringified type
  hash. rmw_zenoh's per-sample attachment and graph tokens are in ``rmw_zenoh.py``.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Literal

import numpy as np
import numpy.typing as npt
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, get_typestore

from scenaug.common.errors import ScenaugError

KeyFormat = Literal["bridge", "rmw_zenoh"]

LASER_SCAN = "sensor_msgs/msg/LaserScan"
ODOMETRY = "nav_msgs/msg/Odometry"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"
TWIST = "geometry_msgs/msg/Twist"


class CdrError(ScenaugError):
    """A payload that does not decode as the expected ROS 2 message."""


@lru_cache(maxsize=1)
def typestore() -> Any:
    """The ROS 2 Jazzy message definitions (layouts equal Humble's for these four types)."""
    return get_typestore(Stores.ROS2_JAZZY)


@dataclass(frozen=True)
class Scan:
    """A ``sensor_msgs/LaserScan``: what the sector pooling needs, in the message's units."""

    stamp_s: float
    frame_id: str
    angle_min: float
    angle_increment: float
    range_min: float
    range_max: float
    ranges: npt.NDArray[np.float32]


@dataclass(frozen=True)
class Odom:
    """A ``nav_msgs/Odometry``: planar pose in the odometry frame and body-frame twist."""

    stamp_s: float
    frame_id: str
    x: float
    y: float
    yaw: float
    v: float
    """twist.linear.x, m/s (body frame, as REP 105 puts it)."""
    w: float
    """twist.angular.z, rad/s."""


@dataclass(frozen=True)
class Goal:
    """A ``geometry_msgs/PoseStamped`` goal; only its position is used."""

    stamp_s: float
    frame_id: str
    x: float
    y: float


def _stamp(header: Any) -> float:
    return float(header.stamp.sec) + 1e-9 * float(header.stamp.nanosec)


def _header(stamp_s: float, frame_id: str) -> Any:
    ts = typestore().types
    sec = int(math.floor(stamp_s))
    nanosec = min(int(round((stamp_s - sec) * 1e9)), 999_999_999)
    return ts["std_msgs/msg/Header"](stamp=ts["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame_id=frame_id)


def yaw_of(qx: float, qy: float, qz: float, qw: float) -> float:
    """Rotation about z of a unit quaternion (the planar heading)."""
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def _decode(payload: bytes, msgtype: str) -> Any:
    try:
        return typestore().deserialize_cdr(payload, msgtype)
    except (SerdeError, struct.error, ValueError, IndexError, UnicodeDecodeError, KeyError) as exc:
        raise CdrError(f"{msgtype}: malformed CDR payload of {len(payload)} bytes ({exc})") from exc


def decode_scan(payload: bytes) -> Scan:
    msg = _decode(payload, LASER_SCAN)
    return Scan(
        _stamp(msg.header), msg.header.frame_id, float(msg.angle_min), float(msg.angle_increment),
        float(msg.range_min), float(msg.range_max), np.asarray(msg.ranges, dtype=np.float32),
    )


def decode_odom(payload: bytes) -> Odom:
    msg = _decode(payload, ODOMETRY)
    p, q, t = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
    return Odom(
        _stamp(msg.header), msg.header.frame_id, float(p.x), float(p.y),
        yaw_of(q.x, q.y, q.z, q.w), float(t.linear.x), float(t.angular.z),
    )


def decode_goal(payload: bytes) -> Goal:
    msg = _decode(payload, POSE_STAMPED)
    return Goal(_stamp(msg.header), msg.header.frame_id, float(msg.pose.position.x), float(msg.pose.position.y))


def decode_twist(payload: bytes) -> tuple[float, float]:
    """(linear.x, angular.z) of a ``geometry_msgs/Twist``."""
    msg = _decode(payload, TWIST)
    return float(msg.linear.x), float(msg.angular.z)


def _vec3(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> Any:
    return typestore().types["geometry_msgs/msg/Vector3"](x=float(x), y=float(y), z=float(z))


def encode_twist(v: float, w: float) -> bytes:
    msg = typestore().types[TWIST](linear=_vec3(x=v), angular=_vec3(z=w))
    return bytes(typestore().serialize_cdr(msg, TWIST))


def encode_scan(scan: Scan) -> bytes:
    ranges = np.asarray(scan.ranges, dtype=np.float32)
    n = ranges.size
    msg = typestore().types[LASER_SCAN](
        header=_header(scan.stamp_s, scan.frame_id),
        angle_min=scan.angle_min,
        angle_max=scan.angle_min + (n - 1) * scan.angle_increment,
        angle_increment=scan.angle_increment,
        time_increment=0.0,
        scan_time=0.0,
        range_min=scan.range_min,
        range_max=scan.range_max,
        ranges=ranges,
        intensities=np.zeros(0, dtype=np.float32),
    )
    return bytes(typestore().serialize_cdr(msg, LASER_SCAN))


def _pose(x: float, y: float, yaw: float) -> Any:
    ts = typestore().types
    return ts["geometry_msgs/msg/Pose"](
        position=ts["geometry_msgs/msg/Point"](x=float(x), y=float(y), z=0.0),
        orientation=ts["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=math.sin(0.5 * yaw), w=math.cos(0.5 * yaw)),
    )


def encode_odom(odom: Odom, child_frame_id: str = "base_link") -> bytes:
    ts = typestore().types
    msg = ts[ODOMETRY](
        header=_header(odom.stamp_s, odom.frame_id),
        child_frame_id=child_frame_id,
        pose=ts["geometry_msgs/msg/PoseWithCovariance"](pose=_pose(odom.x, odom.y, odom.yaw), covariance=np.zeros(36)),
        twist=ts["geometry_msgs/msg/TwistWithCovariance"](
            twist=ts[TWIST](linear=_vec3(x=odom.v), angular=_vec3(z=odom.w)), covariance=np.zeros(36)
        ),
    )
    return bytes(typestore().serialize_cdr(msg, ODOMETRY))


def encode_goal(goal: Goal) -> bytes:
    msg = typestore().types[POSE_STAMPED](header=_header(goal.stamp_s, goal.frame_id), pose=_pose(goal.x, goal.y, 0.0))
    return bytes(typestore().serialize_cdr(msg, POSE_STAMPED))


def dds_type_name(msgtype: str) -> str:
    """``sensor_msgs/msg/LaserScan`` -> ``sensor_msgs::msg::dds_::LaserScan_`` (the DDS mangling)."""
    package, kind, name = msgtype.split("/")
    return f"{package}::{kind}::dds_::{name}_"


@dataclass(frozen=True)
class RosKeys:
    """The zenoh key expression of each ROS 2 topic the drive node and the sim robot use."""

    key_format: KeyFormat = "bridge"
    prefix: str = ""
    """Prepended to every topic (the bridge's namespace, e.g. ``robot1``)."""
    domain_id: int = 0
    """ROS_DOMAIN_ID, the first chunk of an rmw_zenoh key."""
    scan_topic: str = "scan"
    odom_topic: str = "odom"
    goal_topic: str = "goal_pose"
    cmd_topic: str = "cmd_vel"

    def __post_init__(self) -> None:
        if self.key_format not in ("bridge", "rmw_zenoh"):
            raise ScenaugError(f"key format {self.key_format!r}: must be bridge or rmw_zenoh")
        for topic in (self.scan_topic, self.odom_topic, self.goal_topic, self.cmd_topic):
            if not topic.strip("/") or any(c in topic for c in "*$#?"):
                raise ScenaugError(f"topic {topic!r}: must be a plain ROS topic name")

    def topic_name(self, topic: str) -> str:
        """The fully qualified ROS name, ``/robot1/scan``: the prefix is the topic's namespace."""
        return "/" + "/".join(p for p in (self.prefix.strip("/"), topic.strip("/")) if p)

    def key(self, topic: str, msgtype: str) -> str:
        name = self.topic_name(topic)[1:]
        if self.key_format == "bridge":
            return name
        return f"{self.domain_id}/{name}/{dds_type_name(msgtype)}/{typestore().hash_rihs01(msgtype)}"

    @property
    def scan(self) -> str:
        return self.key(self.scan_topic, LASER_SCAN)

    @property
    def odom(self) -> str:
        return self.key(self.odom_topic, ODOMETRY)

    @property
    def goal(self) -> str:
        return self.key(self.goal_topic, POSE_STAMPED)

    @property
    def cmd_vel(self) -> str:
        return self.key(self.cmd_topic, TWIST)
