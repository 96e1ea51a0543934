"""Standard ROS 2 messages as cyclonedds IDL types, so a ROS 2 node can read them with no ROS
install on our side.

Wire facts (ROS 2's rmw naming, as every rmw maps a ROS interface to DDS): a message
`pkg/msg/Type` is the DDS type `pkg::msg::dds_::Type_`, a topic `/a/b` is the DDS topic
`rt/a/b`, and the fields are the .msg file's, in its order (nested messages nest, `T[]` is a
sequence, `T[36]` an array, `string` unbounded). The domain is ROS_DOMAIN_ID (0 unless set).

Written here rather than taken from `ros2-pyterfaces[cyclone]`: its structs are built on the
separate `cyclonedds_idl` 0.2 alpha (not the `cyclonedds.idl` of the runtime we use) and carry
the type names `pkg/msg/Type`, which a ROS 2 reader (`pkg::msg::dds_::Type_`) does not match.
The dozen we need are short.

Extend this file with further types as they are needed (one list of ROS 2 types for the
project): the same naming, the .msg's field order and defaults.
"""

# no `from __future__ import annotations`: cyclonedds reads the field types at run time
from dataclasses import dataclass, field

from cyclonedds.idl import IdlStruct
from cyclonedds.idl.types import array, float64, int32, sequence, uint32

COVARIANCE_N = 36  # a 6x6 row-major covariance (x, y, z, rotation about x, y, z)


def ros_topic(name: str) -> str:
    """The DDS topic of ROS 2 topic `name` ("/rollrace/odom" -> "rt/rollrace/odom")."""
    return "rt/" + name.lstrip("/")


def _zeros(n: int):
    return field(default_factory=lambda: [0.0] * n)


# --------------------------------------------------------------------------- builtin_interfaces


@dataclass
class Time_(IdlStruct, typename="builtin_interfaces::msg::dds_::Time_"):
    sec: int32 = 0
    nanosec: uint32 = 0


def time_msg(t_s: float) -> Time_:
    """A time in seconds as ROS 2's (sec, nanosec), nanosec in [0, 1e9) also for t < 0."""
    ns = int(round(t_s * 1e9))
    sec, nanosec = divmod(ns, 1_000_000_000)
    return Time_(sec=sec, nanosec=nanosec)


def time_s(stamp: Time_) -> float:
    return stamp.sec + 1e-9 * stamp.nanosec


# --------------------------------------------------------------------------- std_msgs


@dataclass
class Header_(IdlStruct, typename="std_msgs::msg::dds_::Header_"):
    stamp: Time_ = field(default_factory=Time_)
    frame_id: str = ""


@dataclass
class Float64_(IdlStruct, typename="std_msgs::msg::dds_::Float64_"):
    data: float64 = 0.0


# --------------------------------------------------------------------------- geometry_msgs


@dataclass
class Point_(IdlStruct, typename="geometry_msgs::msg::dds_::Point_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Quaternion_(IdlStruct, typename="geometry_msgs::msg::dds_::Quaternion_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0
    w: float64 = 1.0  # the .msg's default: the identity


@dataclass
class Pose_(IdlStruct, typename="geometry_msgs::msg::dds_::Pose_"):
    position: Point_ = field(default_factory=Point_)
    orientation: Quaternion_ = field(default_factory=Quaternion_)


@dataclass
class PoseStamped_(IdlStruct, typename="geometry_msgs::msg::dds_::PoseStamped_"):
    header: Header_ = field(default_factory=Header_)
    pose: Pose_ = field(default_factory=Pose_)


@dataclass
class PoseWithCovariance_(IdlStruct, typename="geometry_msgs::msg::dds_::PoseWithCovariance_"):
    pose: Pose_ = field(default_factory=Pose_)
    covariance: array[float64, 36] = _zeros(COVARIANCE_N)


@dataclass
class Vector3_(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3_"):
    x: float64 = 0.0
    y: float64 = 0.0
    z: float64 = 0.0


@dataclass
class Vector3Stamped_(IdlStruct, typename="geometry_msgs::msg::dds_::Vector3Stamped_"):
    header: Header_ = field(default_factory=Header_)
    vector: Vector3_ = field(default_factory=Vector3_)


@dataclass
class Twist_(IdlStruct, typename="geometry_msgs::msg::dds_::Twist_"):
    linear: Vector3_ = field(default_factory=Vector3_)
    angular: Vector3_ = field(default_factory=Vector3_)


@dataclass
class TwistWithCovariance_(IdlStruct, typename="geometry_msgs::msg::dds_::TwistWithCovariance_"):
    twist: Twist_ = field(default_factory=Twist_)
    covariance: array[float64, 36] = _zeros(COVARIANCE_N)


# --------------------------------------------------------------------------- nav_msgs


@dataclass
class Odometry_(IdlStruct, typename="nav_msgs::msg::dds_::Odometry_"):
    """Pose in header.frame_id; twist in child_frame_id (the body), as nav_msgs says."""

    header: Header_ = field(default_factory=Header_)
    child_frame_id: str = ""
    pose: PoseWithCovariance_ = field(default_factory=PoseWithCovariance_)
    twist: TwistWithCovariance_ = field(default_factory=TwistWithCovariance_)


@dataclass
class Path_(IdlStruct, typename="nav_msgs::msg::dds_::Path_"):
    header: Header_ = field(default_factory=Header_)
    poses: sequence[PoseStamped_] = field(default_factory=list)
