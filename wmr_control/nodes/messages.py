"""Messages to and from the core's types: stamps, yaw quaternions, poses, the carrot as
``nav_msgs/Odometry``, wheel pairs as ``sensor_msgs/JointState`` (left joint first); the QoS
profiles of the graph's data and latched topics."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Quaternion, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from wmr_control.base.wheels import LEFT_JOINT, RIGHT_JOINT, WheelPair
from wmr_control.model.plant import Pose, yaw_from_quaternion
from wmr_control.model.urdf import heading_rotation
from wmr_control.paths.reference import CarrotPoint
from wmr_control.storage.cdr import (
    ClockView,
    OdometryWriter,
    Reader,
    read_clock,
    read_joint_state,
    read_odometry,
    read_vector3_stamped,
)

WHEEL_JOINTS = (LEFT_JOINT, RIGHT_JOINT)

DATA_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)


# Messages ------------------------------------------------------------------------------------

#: The types read straight from their bytes (``storage.cdr``), by the kind of their reader:
#: rclpy's full message costs ~70 us for an Odometry (two 36-double covariances, nine nested
#: messages), the fields a node reads a few.
LIGHT_KINDS: dict[type, str] = {Odometry: "odometry", JointState: "joint_state",
                                Vector3Stamped: "vector3_stamped", Clock: "clock"}
_READ_ONCE: dict[type, Callable[[bytes], Any]] = {
    Odometry: read_odometry, JointState: read_joint_state, Vector3Stamped: read_vector3_stamped,
    Clock: read_clock}


def light_reader(msg_type: type) -> Reader | None:
    """A reader of ``msg_type``'s bytes (``cdr.Reader``: one per topic, it keeps the topic's
    layout), or None for a type read by rclpy."""
    kind = LIGHT_KINDS.get(msg_type)
    return None if kind is None else Reader(kind)


def read_message(data: bytes, msg_type: type, rclpy_stamp: bool = True,
                 read: Callable[[bytes], Any] | None = None) -> Any | None:
    """The message in ``data``: for the :data:`LIGHT_KINDS` types a view with the message's
    attribute names and (``rclpy_stamp``) its stamp an rclpy ``Time``, so that it can go into
    an outgoing rclpy message as is (else it has the ``sec`` and ``nanosec`` of one); else
    (another type, another encapsulation) rclpy's message; None for bytes that are not one.
    ``read``: the topic's :func:`light_reader` (else the type's reader reads it afresh)."""
    if read is None:
        read = _READ_ONCE.get(msg_type)
    if read is not None:
        try:
            view = read(data)
        except ValueError:  # cut short: rclpy's own reader says what it makes of it
            view = None
        if view is not None:
            if rclpy_stamp and isinstance(view, ClockView):
                view.clock = as_time(view.clock)
            elif rclpy_stamp:
                view.header.stamp = as_time(view.header.stamp)
            return view
    try:
        return deserialize_message(data, msg_type)
    except Exception:  # noqa: BLE001 - bytes that are not this type (rmw checks it, but still)
        return None


def light(msg_type: type, topic: str, callback: Callable[[Any], None],
          reject: Callable[[str, str], None], rclpy_stamp: bool = True
          ) -> Callable[[bytes], None]:
    """A raw subscription's callback (``create_subscription(..., raw=True)``) that hands
    ``callback`` the message read by :func:`read_message` (``rclpy_stamp`` as there); bytes
    that are not a ``msg_type`` are rejected with a reason (``InputGuard.reject``), never an
    exception in the executor."""
    name = f"{msg_type.__module__.split('.')[0]}/{msg_type.__name__}"
    read = light_reader(msg_type)

    def on_bytes(data: bytes) -> None:
        msg = read_message(data, msg_type, rclpy_stamp, read)
        if msg is None:
            reject(topic, f"not a {name}")
            return
        callback(msg)

    return on_bytes

def as_time(stamp: Any) -> Time:
    """A stamp (a view's, with ``sec`` and ``nanosec``, or rclpy's) as an rclpy Time, for an
    outgoing rclpy message."""
    return Time(sec=stamp.sec, nanosec=stamp.nanosec)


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
    q.x, q.y, q.z, q.w = heading_rotation(theta)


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


def carrot_bytes(writer: OdometryWriter, sec: int, nanosec: int, c: CarrotPoint) -> bytes:
    """:func:`carrot_msg`'s message stamped (``sec``, ``nanosec``), serialized by ``writer``
    (an ``OdometryWriter(frame, frame)``: no covariances)."""
    return writer.pack(sec, nanosec, (c.x, c.y, 0.0, *heading_rotation(c.heading)),
                       (c.vx, c.vy, 0.0, 0.0, 0.0, c.omega))


def carrot_of(msg: Odometry) -> CarrotPoint:
    p, v = msg.pose.pose.position, msg.twist.twist.linear
    return CarrotPoint(to_sec(msg.header.stamp), p.x, p.y, v.x, v.y, msg.twist.twist.angular.z)


def release_msg(stamp: Time) -> JointState:
    """A wheel-speed reference that lets go of the wheels: their joint names and no velocities
    (what a reference's sender publishes as it stops driving: deactivated, shut down);
    pid_controller answers it with 0 V at once, and 0 V until the next reference."""
    return wheel_msg(stamp)


def is_release(msg: JointState) -> bool:
    """:func:`release_msg`'s message (the wheels named, no velocity, no effort)."""
    return (not len(msg.velocity) and not len(msg.effort)
            and all(j in msg.name for j in WHEEL_JOINTS))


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
