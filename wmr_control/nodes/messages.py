"""Messages to and from the core's types: stamps, yaw quaternions, poses, the carrot as
``nav_msgs/Odometry``, wheel pairs as ``sensor_msgs/JointState`` (left joint first); the QoS
profiles of the graph's data and latched topics."""

from __future__ import annotations

import math

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Quaternion
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from wmr_control.base.wheels import LEFT_JOINT, RIGHT_JOINT, WheelPair
from wmr_control.model.plant import Pose, yaw_from_quaternion
from wmr_control.paths.reference import CarrotPoint

WHEEL_JOINTS = (LEFT_JOINT, RIGHT_JOINT)

DATA_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)


# Messages ------------------------------------------------------------------------------------

def to_ns(stamp: Time) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def to_sec(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def stamp_of(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def yaw_quaternion(theta: float) -> Quaternion:
    q = Quaternion()
    set_yaw(q, theta)
    return q


def set_yaw(q: Quaternion, theta: float) -> None:
    """Write the planar heading ``theta`` into the quaternion ``q`` (about z)."""
    q.x, q.y, q.z, q.w = 0.0, 0.0, math.sin(theta / 2), math.cos(theta / 2)


def yaw_of(q: Quaternion) -> float:
    return yaw_from_quaternion(q.x, q.y, q.z, q.w)


def pose_of(msg: Odometry) -> Pose:
    p = msg.pose.pose
    return Pose(p.position.x, p.position.y, yaw_of(p.orientation))


def carrot_msg(stamp: Time, frame: str, c: CarrotPoint, msg: Odometry | None = None
               ) -> Odometry:
    """The carrot as nav_msgs/Odometry: position, heading of travel, its velocity and heading
    rate (angular.z) in ``frame`` (child_frame_id = ``frame`` too, so the twist is in ``odom``).
    ``msg``: an earlier carrot message to refill (publishing serializes it at once, so a
    publisher can reuse one message instead of building ten nested ones per sample)."""
    if msg is None:
        msg = Odometry()
    msg.header.stamp = stamp
    msg.header.frame_id = frame
    msg.child_frame_id = frame
    msg.pose.pose.position.x, msg.pose.pose.position.y = c.x, c.y
    set_yaw(msg.pose.pose.orientation, c.heading)
    msg.twist.twist.linear.x, msg.twist.twist.linear.y = c.vx, c.vy
    msg.twist.twist.angular.z = c.omega
    return msg


def carrot_of(msg: Odometry) -> CarrotPoint:
    p, v = msg.pose.pose.position, msg.twist.twist.linear
    return CarrotPoint(to_sec(msg.header.stamp), p.x, p.y, v.x, v.y, msg.twist.twist.angular.z)


def wheel_msg(stamp: Time, position: tuple[float, float] | None = None,
              velocity: tuple[float, float] | None = None,
              effort: tuple[float, float] | None = None, msg: JointState | None = None
              ) -> JointState:
    """A JointState for the two wheels (left joint first); each field a WheelPair (or a plain
    (right, left) pair). ``msg``: one made here before with the same fields, to refill (see
    :func:`carrot_msg`)."""
    if msg is None:
        msg = JointState()
        msg.name = list(WHEEL_JOINTS)
    msg.header.stamp = stamp
    for name, pair in (("position", position), ("velocity", velocity), ("effort", effort)):
        if pair is not None:
            setattr(msg, name, WheelPair(*pair).joint_order())
    return msg
