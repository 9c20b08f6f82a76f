"""What the nodes share: parameters from the core's dataclasses, message conversion, main()."""

from __future__ import annotations

import math
import signal
import sys
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import rclpy
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Quaternion
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState

from ..params import ChassisParams, MotorParams, ParameterError, ParamGroup, RobotParams, spec_of
from ..params import numeric_fields as _numeric_fields
from ..paths import CarrotPoint
from ..plant import Pose, yaw_from_quaternion
from ..validation import LEFT_JOINT, RIGHT_JOINT, finite

WHEEL_JOINTS = (LEFT_JOINT, RIGHT_JOINT)

DATA_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
LATCHED_QOS = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)

ROBOT_GROUPS: dict[str, type[ParamGroup]] = {"chassis": ChassisParams, "motor": MotorParams}


# Parameters ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Extra:
    """A non-numeric parameter (bool, string): default, meaning, and an optional check that
    returns the accepted value or raises ParameterError."""

    default: Any
    description: str
    check: Callable[[Any], Any] | None = None
    read_only: bool = False


def _descriptor(spec: Any, source: str) -> ParameterDescriptor:
    lo, hi = spec.minimum, spec.maximum
    bounds = []
    if math.isfinite(lo):
        bounds.append(f"{'>' if spec.min_exclusive else '>='} {lo:g}")
    if math.isfinite(hi):
        bounds.append(f"{'<' if spec.max_exclusive else '<='} {hi:g}")
    text = f"{spec.description} [{spec.unit}]" + (f"; {', '.join(bounds)}" if bounds else "")
    desc = ParameterDescriptor(description=f"{text}. Default: {source}", dynamic_typing=True)
    if math.isfinite(lo) and math.isfinite(hi) and not spec.integer:
        desc.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
    return desc


class ParamBinding:
    """Declares parameter groups (and extras) on a node; validate, then apply.

    Initial values are validated at construction (a bad params file raises ParameterError and
    the node stops). A set-parameters request is checked as a whole against the current values:
    one invalid value rejects the request with its reason and nothing changes; a valid one is
    applied after it is accepted (``on_apply``), so it takes effect from the next cycle on.
    """

    def __init__(self, node: Node, groups: Mapping[str, type[ParamGroup]],
                 extras: Mapping[str, Extra] | None = None,
                 check: Callable[[SimpleNamespace], None] | None = None,
                 on_apply: Callable[[SimpleNamespace], None] | None = None) -> None:
        self._node = node
        self._groups = dict(groups)
        self._extras = dict(extras or {})
        self._check = check
        self._on_apply = on_apply
        self._names: set[str] = set()
        for cls in self._groups.values():
            for f in _numeric_fields(cls):
                name = cls.key(f.name)
                node.declare_parameter(name, f.default, _descriptor(spec_of(f), spec_of(f).source))
                self._names.add(name)
        for name, extra in self._extras.items():
            node.declare_parameter(name, extra.default, ParameterDescriptor(
                description=extra.description, read_only=extra.read_only))
            self._names.add(name)
        self._values = {n: node.get_parameter(n).value for n in self._names}
        self.settings = self._build(self._values)
        self._pending: tuple[dict[str, Any], SimpleNamespace] | None = None
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._apply)

    def _build(self, values: Mapping[str, Any]) -> SimpleNamespace:
        out = SimpleNamespace()
        for attr, cls in self._groups.items():
            kwargs = {f.name: values[cls.key(f.name)] for f in _numeric_fields(cls)}
            setattr(out, attr, cls(**kwargs))
        for name, extra in self._extras.items():
            value = values[name]
            if not isinstance(value, type(extra.default)):
                raise ParameterError(f"{name}: expected a {type(extra.default).__name__}, "
                                     f"got {value!r}")
            try:
                setattr(out, name, extra.check(value) if extra.check else value)
            except ParameterError as exc:
                raise ParameterError(f"{name}: {exc}") from None
        if self._check:
            self._check(out)
        return out

    def _validate(self, params: list[Any]) -> SetParametersResult:
        ours = {p.name: p.value for p in params if p.name in self._names}
        if not ours:
            return SetParametersResult(successful=True)
        candidate = {**self._values, **ours}
        try:
            settings = self._build(candidate)
        except (ParameterError, TypeError, ValueError) as exc:
            self._pending = None
            return SetParametersResult(successful=False, reason=str(exc))
        self._pending = (candidate, settings)
        return SetParametersResult(successful=True)

    def _apply(self, params: list[Any]) -> None:
        if self._pending is None or not any(p.name in self._names for p in params):
            return
        self._values, self.settings = self._pending
        self._pending = None
        if self._on_apply:
            self._on_apply(self.settings)


def robot_of(settings: SimpleNamespace) -> RobotParams:
    return RobotParams(settings.chassis, settings.motor)


def one_of(*choices: str) -> Callable[[str], str]:
    def check(value: str) -> str:
        if value not in choices:
            raise ParameterError(f"expected one of {', '.join(choices)}, got {value!r}")
        return value
    return check


def frame_name(value: str) -> str:
    if not value or value.startswith("/") or " " in value:
        raise ParameterError(f"invalid frame id {value!r}")
    return value


# Inputs --------------------------------------------------------------------------------------

class InputGuard:
    """Drops refused samples with a throttled warning that names the topic and the reason, and
    counts them (``dropped``)."""

    def __init__(self, node: Node) -> None:
        self._node = node
        self.dropped: dict[str, int] = {}

    def reject(self, topic: str, reason: str) -> None:
        self.dropped[topic] = self.dropped.get(topic, 0) + 1
        self._node.get_logger().warn(f"{topic}: dropped ({reason}); "
                                     f"{self.dropped[topic]} so far", throttle_duration_sec=2.0)

    def accept(self, topic: str, *problems: str | None) -> bool:
        """True when no check found a problem; else the first problem is reported."""
        for problem in problems:
            if problem is not None:
                self.reject(topic, problem)
                return False
        return True


def odometry_problem(msg: Odometry) -> str | None:
    """Why a nav_msgs/Odometry (robot or carrot) cannot be used, or None."""
    p, q, v = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
    if not finite(p.x, p.y, q.x, q.y, q.z, q.w, v.linear.x, v.linear.y, v.angular.z):
        return "pose or twist is not finite"
    if abs(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w - 1.0) > 1e-3:
        return "orientation is not a unit quaternion"
    return None


# Messages ------------------------------------------------------------------------------------

def to_ns(stamp: Time) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def to_sec(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def stamp_of(ns: int) -> Time:
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def yaw_quaternion(theta: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(theta / 2), w=math.cos(theta / 2))


def yaw_of(q: Quaternion) -> float:
    return yaw_from_quaternion(q.x, q.y, q.z, q.w)


def pose_of(msg: Odometry) -> Pose:
    p = msg.pose.pose
    return Pose(p.position.x, p.position.y, yaw_of(p.orientation))


def carrot_msg(stamp: Time, frame: str, c: CarrotPoint) -> Odometry:
    """The carrot as nav_msgs/Odometry: position, heading of travel, its velocity and heading
    rate (angular.z) in ``frame`` (child_frame_id = ``frame`` too, so the twist is in ``odom``)."""
    msg = Odometry()
    msg.header.stamp = stamp
    msg.header.frame_id = frame
    msg.child_frame_id = frame
    msg.pose.pose.position.x, msg.pose.pose.position.y = c.x, c.y
    msg.pose.pose.orientation = yaw_quaternion(c.heading)
    msg.twist.twist.linear.x, msg.twist.twist.linear.y = c.vx, c.vy
    msg.twist.twist.angular.z = c.omega
    return msg


def carrot_of(msg: Odometry) -> CarrotPoint:
    p, v = msg.pose.pose.position, msg.twist.twist.linear
    return CarrotPoint(to_sec(msg.header.stamp), p.x, p.y, v.x, v.y, msg.twist.twist.angular.z)


def wheel_msg(stamp: Time, position: tuple[float, float] | None = None,
              velocity: tuple[float, float] | None = None,
              effort: tuple[float, float] | None = None) -> JointState:
    """A JointState for the two wheels (left joint first); each field given as (right, left)."""
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = list(WHEEL_JOINTS)
    for name, pair in (("position", position), ("velocity", velocity), ("effort", effort)):
        if pair is not None:
            setattr(msg, name, [float(pair[1]), float(pair[0])])
    return msg


# main() --------------------------------------------------------------------------------------

SPIN_SLICE_S = 0.1


class StopRequest:
    """Catches SIGINT / SIGTERM while active (a context manager; previous handlers come back
    after); the spin loop checks ``signal`` between slices. Raising from a signal handler would
    surface inside whatever callback is running. Also where SIGINT was inherited as ignored (a
    background job), so launch and shells can stop us."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self) -> None:
        self.signal: int | None = None
        self._previous: dict[int, Any] = {}

    def __call__(self, signum: int, frame: Any) -> None:
        self.signal = signum

    def __enter__(self) -> StopRequest:
        if threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.signal(s, self) for s in self.SIGNALS}
        return self

    def __exit__(self, *exc: Any) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)


DRAIN_S = 0.3  # wall seconds a node with ``drain_on_stop`` keeps taking messages after a stop


def run_node(factory: Callable[[], Node], args: list[str] | None = None) -> int:
    """Spin one node (events executor) until Ctrl-C / SIGTERM; the node's ``shutdown()`` runs
    while the context is still valid (so, e.g., a last zero voltage can go out)."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    with StopRequest() as stop:
        return _spin(factory, stop)


def _spin(factory: Callable[[], Node], stop: StopRequest) -> int:
    node = None
    status = 0
    try:
        node = factory()
        executor = EventsExecutor()
        executor.add_node(node)
        while rclpy.ok() and stop.signal is None:
            executor.spin_once(timeout_sec=SPIN_SLICE_S)
        if getattr(node, "drain_on_stop", False):
            end = time.monotonic() + DRAIN_S
            while rclpy.ok() and time.monotonic() < end:
                executor.spin_once(timeout_sec=0.02)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except ParameterError as exc:
        name = getattr(factory, "__name__", "node")
        print(f"[{name}] invalid parameters: {exc}", file=sys.stderr)
        status = 1
    finally:
        if node is not None:
            shutdown = getattr(node, "shutdown", None)
            if shutdown is not None and rclpy.ok():
                shutdown()
            node.destroy_node()
        rclpy.try_shutdown()
    return status
