"""What the nodes share: parameters from the core's dataclasses, message conversion, main()."""

from __future__ import annotations

import math
import signal
import sys
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import rclpy
import yaml
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import Quaternion
from nav_msgs.msg import Odometry
from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState

from ..entry import EarlyStop
from ..health import ERROR, Problem, RateMeter, key_values, rate_problem, summary
from ..params import (
    ChassisParams,
    MotorParams,
    ParameterError,
    ParamGroup,
    RobotParams,
    frame_id_problem,
    load_yaml,
    spec_of,
)
from ..params import numeric_fields as _numeric_fields
from ..paths import CarrotPoint
from ..plant import Pose, yaw_from_quaternion
from ..validation import LEFT_JOINT, RIGHT_JOINT, command_problem, finite, pose_problem
from ..wheels import WheelPair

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


def _descriptor(spec: Any, source: str, with_range: bool = True) -> ParameterDescriptor:
    lo, hi = spec.minimum, spec.maximum
    bounds = []
    if math.isfinite(lo):
        bounds.append(f"{'>' if spec.min_exclusive else '>='} {lo:g}")
    if math.isfinite(hi):
        bounds.append(f"{'<' if spec.max_exclusive else '<='} {hi:g}")
    unit = f" [{spec.unit}]" if spec.unit != "1" else ""
    text = f"{spec.description}{unit}" + (f"; {', '.join(bounds)}" if bounds else "")
    desc = ParameterDescriptor(description=f"{text}. Default: {source}", dynamic_typing=True)
    # A FloatingPointRange is inclusive at both ends: advertise one only where the bounds are
    # (an exclusive bound is stated in the description and enforced by the validation).
    if with_range and _inclusive_range(spec):
        desc.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
    return desc


def _inclusive_range(spec: Any) -> bool:
    return (math.isfinite(spec.minimum) and math.isfinite(spec.maximum) and not spec.integer
            and not spec.min_exclusive and not spec.max_exclusive)


def as_double(param: Parameter) -> Parameter:
    """A number given for a double parameter, as a double: an integer (``ros2 param set ... -20``)
    or a string that reads as a float in YAML 1.2 (``ros2 param dump`` writes ``1e-06``, which
    ``ros2 param load``'s YAML 1.1 reads back as a string). Anything else is left to validation."""
    value = param.value
    if isinstance(value, int) and not isinstance(value, bool):
        return Parameter(param.name, Parameter.Type.DOUBLE, float(value))
    if isinstance(value, str):
        try:
            number = load_yaml(value)
        except yaml.YAMLError:
            return param
        if isinstance(number, float) or (isinstance(number, int)
                                         and not isinstance(number, bool)):
            return Parameter(param.name, Parameter.Type.DOUBLE, float(number))
    return param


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
        self._doubles: set[str] = set()
        for cls in self._groups.values():
            for f in _numeric_fields(cls):
                name = cls.key(f.name)
                # declared without its range, so a bad initial value gets our message below
                node.declare_parameter(name, f.default, _descriptor(spec_of(f), spec_of(f).source,
                                                                    with_range=False))
                self._names.add(name)
                if not spec_of(f).integer:
                    self._doubles.add(name)
        for name, extra in self._extras.items():
            # "read at start" is enforced below rather than by a read-only descriptor, so
            # setting the value it already has (``ros2 param load`` of a dump) is accepted
            node.declare_parameter(name, extra.default, ParameterDescriptor(
                description=extra.description))
            self._names.add(name)
        # initial values from a params file or overrides: stored as doubles too
        retyped = [as_double(node.get_parameter(n)) for n in sorted(self._doubles)]
        retyped = [p for p in retyped if p.type_ == Parameter.Type.DOUBLE
                   and not isinstance(node.get_parameter(p.name).value, float)]
        if retyped:
            node.set_parameters(retyped)
        self._values = {n: node.get_parameter(n).value for n in self._names}
        self.settings = self._build(self._values)
        for cls in self._groups.values():  # valid: now advertise the ranges
            for f in _numeric_fields(cls):
                if _inclusive_range(spec_of(f)):
                    node.set_descriptor(cls.key(f.name), _descriptor(spec_of(f),
                                                                     spec_of(f).source))
        self._pending: tuple[dict[str, Any], SimpleNamespace] | None = None
        node.add_pre_set_parameters_callback(self._coerce)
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

    def _coerce(self, params: list[Parameter]) -> list[Parameter]:
        """Before anything is stored: numbers for double parameters become doubles, so a
        parameter's type never changes."""
        return [as_double(p) if p.name in self._doubles else p for p in params]

    @property
    def specs(self) -> dict[str, Any]:
        """The numeric parameters' specs by ROS name."""
        return {k: v for cls in self._groups.values() for k, v in cls.specs().items()}

    def _validate(self, params: list[Any]) -> SetParametersResult:
        ours = {p.name: p.value for p in params if p.name in self._names}
        self._pending = None
        if not ours:
            return SetParametersResult(successful=True)
        try:
            self._pending = self._candidate(ours)
        except (ParameterError, TypeError, ValueError) as exc:
            return SetParametersResult(successful=False, reason=str(exc))
        return SetParametersResult(successful=True)

    def _candidate(self, ours: dict[str, Any]) -> tuple[dict[str, Any], SimpleNamespace]:
        """The values and settings after ``ours``; ParameterError says why they are refused."""
        fixed = [n for n, v in ours.items() if n in self._extras
                 and self._extras[n].read_only and v != self._values[n]]
        if fixed:
            raise ParameterError(f"{fixed[0]} is read at start: restart the node to change it")
        candidate = {**self._values, **ours}
        return candidate, self._build(candidate)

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


def frame_prefix(value: str) -> str:
    """A ``tf_frame_prefix`` (the rules of :func:`params.frame_id_problem`), or
    ParameterError: the same check at start, from a params file and at run time."""
    problem = frame_id_problem(value, prefix=True)
    if problem:
        raise ParameterError(problem)
    return value


TF_FRAME_PREFIX = Extra("~", "prefix of the frames this node names, as diff_drive_controller's "
                        "tf_frame_prefix: '~' is the node's namespace (robot1/odom), '' none",
                        frame_prefix)


def tf_frame(node: Node, name: str) -> str:
    """``name`` with the node's ``tf_frame_prefix`` (``~``: its namespace) before it, so two
    robots in two namespaces never share a frame."""
    prefix = node.params.settings.tf_frame_prefix
    prefix = (node.get_namespace() if prefix == "~" else prefix).strip("/")
    return f"{prefix}/{name}" if prefix else name


class FrameNames:
    """:func:`tf_frame` of a node's frame parameters, worked out again only when its settings
    change (they are a new object after every accepted parameter change)."""

    def __init__(self, node: Node) -> None:
        self._node = node
        self._settings: SimpleNamespace | None = None
        self._names: dict[str, str] = {}

    def __call__(self, name: str) -> str:
        settings = self._node.params.settings
        if settings is not self._settings:
            self._settings, self._names = settings, {}
        frame = self._names.get(name)
        if frame is None:
            frame = self._names[name] = tf_frame(self._node, name)
        return frame


def frame_name(value: str) -> str:
    """A frame id parameter (:func:`params.frame_id_problem`), or ParameterError."""
    problem = frame_id_problem(value)
    if problem:
        raise ParameterError(problem)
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


class CommandGuard:
    """The last line before an actuator: a command about to go out that is not finite or is
    beyond its bound (:func:`validation.command_problem`) is never published; the node sends
    zero instead and resets, this logs an error, and :meth:`problem` reports ERROR on
    ``/diagnostics`` at the next report (with the count and the last reason)."""

    def __init__(self, node: Node) -> None:
        self._node = node
        self.refused = 0
        self.last: str | None = None
        self._unreported = False

    def allows(self, values: Sequence[float], bound: float) -> bool:
        problem = command_problem(values, bound)
        if problem is None:
            return True
        self.refused += 1
        self.last = problem
        self._unreported = True
        self._node.get_logger().error(f"{problem}: not sent; zero sent instead and the "
                                      f"controller reset ({self.refused} so far)",
                                      throttle_duration_sec=2.0)
        return False

    def problem(self) -> Problem | None:
        """ERROR once after each refusal (until the next report)."""
        if not self._unreported:
            return None
        self._unreported = False
        return Problem(ERROR, f"refused {self.refused} commands (last: {self.last})")


def pose_msg_problem(pose: Any) -> str | None:
    """Why a geometry_msgs/Pose cannot be used as a planar pose, or None."""
    p, q = pose.position, pose.orientation
    return pose_problem(p.x, p.y, q.x, q.y, q.z, q.w)


def odometry_problem(msg: Odometry) -> str | None:
    """Why a nav_msgs/Odometry (robot or carrot) cannot be used, or None."""
    v = msg.twist.twist
    if not finite(v.linear.x, v.linear.y, v.angular.z):
        return "twist is not finite"
    return pose_msg_problem(msg.pose.pose)


def arrival_ns(node: Node) -> int:
    """When a message arrives, for watchdogs: the node's clock in simulated time, else the
    steady clock (a stepped system clock can neither make an old input fresh nor a fresh one
    stale)."""
    clock = node.get_clock()
    if getattr(clock, "ros_time_is_active", False):
        return clock.now().nanoseconds
    return time.monotonic_ns()


# Health --------------------------------------------------------------------------------------

DIAGNOSTICS_PERIOD_S = 1.0  # diagnostic_updater's default period
DIAGNOSTICS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
HealthReport = tuple[list[Problem | None], dict[str, object]]


class Diagnostics:
    """``/diagnostics`` (diagnostic_msgs/DiagnosticArray) once a second, as diagnostic_updater
    publishes it: one status named ``"<node name>: <task>"``, the node's ``hardware_id``, the
    level and message that ``health.summary`` makes of the node's problems, and key/value
    strings. ``report(now_ns)`` returns (problems, values); ``rate`` counts what the node is
    there to do (the caller adds 1 per output: the only cost on the control path), and its
    achieved rate is reported beside the configured one (``configured`` may change).

    The timer runs on the steady clock, so a node whose simulated time stands still still
    says so; rates are measured on ``now_ns`` (default ``arrival_ns``: simulated time when the
    node runs on it), the time base of the configured rates.
    """

    def __init__(self, node: Node, task: str, report: Callable[[int], HealthReport],
                 configured: float, now_ns: Callable[[], int] | None = None,
                 rate_name: str = "output") -> None:
        self._node = node
        self.task = task
        self._report = report
        self._now = now_ns or (lambda: arrival_ns(node))
        self.rate = RateMeter(configured)
        self.rate_name = rate_name
        self.achieved: float | None = None
        ns = node.get_namespace()
        self.hardware_id = "wmr_control" + ("" if ns == "/" else ns)
        self.pub = node.create_publisher(DiagnosticArray, "/diagnostics", DIAGNOSTICS_QOS)
        self.timer = node.create_timer(DIAGNOSTICS_PERIOD_S, self.publish,
                                       clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.last: DiagnosticStatus | None = None

    def rate_check(self, level_under: int = 1, check: bool = True) -> Problem | None:
        """The rate problem of the last sample (under 90 % of the configured rate)."""
        if not check:
            return None
        return rate_problem(f"{self.rate_name} rate", self.achieved, self.rate.configured,
                            level_under)

    def status(self) -> DiagnosticStatus:
        now = self._now()
        self.achieved = self.rate.sample(now)
        problems, values = self._report(now)
        level, message = summary(problems)
        rates = {f"{self.rate_name} rate achieved [Hz]": (
                     self.achieved if self.achieved is not None else "n/a"),
                 f"{self.rate_name} rate configured [Hz]": float(self.rate.configured)}
        return DiagnosticStatus(
            level=bytes([level]), name=f"{self._node.get_name()}: {self.task}",
            message=message, hardware_id=self.hardware_id,
            values=[KeyValue(key=k, value=v) for k, v in key_values({**rates, **values})])

    def publish(self) -> None:
        status = self.status()
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self._node.get_clock().now().to_msg()
        self.pub.publish(msg)
        self.last = status


def watchdog_problem(topic: str, watch: Any, now_ns: int, level: int, doing: str
                     ) -> Problem | None:
    """A problem when ``topic`` never arrived or its watchdog says it is stale."""
    if watch.last_ns is None:
        return Problem(level, f"no {topic} yet")
    if watch.stale(now_ns):
        return Problem(level, f"{topic} is stale: {doing}")
    return None


def dropped_values(guard: InputGuard) -> dict[str, object]:
    return {f"dropped {topic}": n for topic, n in sorted(guard.dropped.items())} or {
        "dropped": 0}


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


# main() --------------------------------------------------------------------------------------

SPIN_SLICE_S = 0.1


class StopRequest:
    """Catches SIGINT / SIGTERM / SIGHUP (a closed terminal) while active (a context manager;
    previous handlers come back after); the spin loop checks ``signal`` between slices.
    Raising from a signal handler would surface inside whatever callback is running. Also
    where SIGINT was inherited as ignored (a background job), so launch and shells can stop
    us."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

    def __init__(self) -> None:
        self.signal: int | None = None
        self._previous: dict[int, Any] = {}

    def __call__(self, signum: int, frame: Any) -> None:
        self.signal = signum

    def __enter__(self) -> StopRequest:
        if threading.current_thread() is threading.main_thread():
            self._previous = {s: signal.signal(s, self) for s in self.SIGNALS}
            for early in self._previous.values():  # a stop asked for while we loaded
                if isinstance(early, EarlyStop) and early.signal is not None:
                    self.signal = early.signal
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
        status = _spin(factory, stop)
    # The node is gone: a second Ctrl-C (a terminal's and launch's) must not end the process
    # with a KeyboardInterrupt on its way out.
    if threading.current_thread() is threading.main_thread():
        for s in StopRequest.SIGNALS:
            signal.signal(s, signal.SIG_IGN)
    return status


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
