"""``diff_drive``: a velocity-command base in front of ``pid_controller`` (as
ros2_controllers' ``diff_drive_controller``, Jazzy), and the robot's wheel odometry.

``cmd_vel`` (geometry_msgs/TwistStamped; plain geometry_msgs/Twist with
``use_stamped_cmd_vel: false``) is limited per axis (``linear.x.*``, ``angular.z.*``:
velocity, acceleration, deceleration, jerk; ``speed_limiter.py``) and by the wheel-speed limit
(curvature kept), turned into wheel speeds by inverse kinematics (eq. 1-2) and published as
``wheel_speed_ref`` (sensor_msgs/JointState velocity) for ``pid_controller``. Sample-driven:
each ``joint_states`` sample (at most ``rate`` per second) is answered at once, stamped with
its stamp; in lockstep every step is answered. No fresh command for ``cmd_vel_timeout``: the
base slows down to zero within the limits (and if this node dies, the PID's own watchdog puts
0 V on the motors). A command in another frame than ``base_frame`` (an empty frame is taken
as it), non-finite, or stamped longer than ``cmd_vel_timeout`` ago is refused with a warning;
a zero stamp means "now" (as diff_drive_controller takes it).

``wheel_odom`` (nav_msgs/Odometry, ``odom_frame`` -> ``base_frame``): the pose dead-reckoned
from the wheel angles of ``joint_states`` (eq. 1-3, ``odometry.py``), its pose covariance
growing with the distance travelled (or ``pose_covariance_diagonal`` where given), its twist
covariance ``twist_covariance_diagonal``, beside ``sim_plant``'s truth on ``odom``; with
``enable_odom_tf`` also that pose on ``/tf`` (off by default: sim_plant broadcasts the same
transform from the truth). ``~/cmd_vel_out`` (TwistStamped) with ``publish_limited_velocity``.

diff_drive_controller's own names are taken too where they mean the same (``wheel_separation``,
``wheel_radius``, ``odom_frame_id``, ``base_frame_id``; its ``.NAN`` and negative
``max_deceleration``): ``graph/conventions.py``.
"""

from __future__ import annotations

from types import SimpleNamespace

from geometry_msgs.msg import Twist, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage

from wmr_control.base.jit import load_blocks
from wmr_control.base.numerics import finite
from wmr_control.base.stop import as_process
from wmr_control.base.wheels import wheel_pair
from wmr_control.control.speed_limiter import AngularLimits, BaseParams, LinearLimits, TwistLimiter
from wmr_control.graph.conventions import DIFF_DRIVE_CONTROLLER, covariance_diagonal
from wmr_control.graph.health import ERROR, WARN, Problem
from wmr_control.graph.sync import due, due_realtime
from wmr_control.graph.validation import WHEEL_ANGLE_BOUND, ClockWatch, InputChecks, Watchdog
from wmr_control.model.odometry import OdometryParams, WheelOdometry
from wmr_control.nodes.diagnostics import Diagnostics, dropped_values, watchdog_problem
from wmr_control.nodes.inputs import InputGuard, arrival_ns
from wmr_control.nodes.lifecycle import is_managed, managed, start
from wmr_control.nodes.messages import (
    DATA_QOS,
    WHEEL_JOINTS,
    release_msg,
    to_ns,
    wheel_msg,
    yaw_quaternion,
)
from wmr_control.nodes.parameters import (
    ROBOT_GROUPS,
    TF_FRAME_PREFIX,
    Extra,
    ParamBinding,
    frame_name,
    tf_frame,
)
from wmr_control.nodes.sim_plant import TF_QOS, odom_transform
from wmr_control.nodes.spin import run_node

GROUPS = {"chassis": ROBOT_GROUPS["chassis"], "base": BaseParams, "linear": LinearLimits,
          "angular": AngularLimits, "odom": OdometryParams, "checks": InputChecks}
EXTRAS = {
    "use_stamped_cmd_vel": Extra(True, "cmd_vel is geometry_msgs/TwistStamped (false: "
                                 "geometry_msgs/Twist, as Nav2 and teleop_twist_keyboard send "
                                 "by default); read at start", read_only=True),
    "publish_limited_velocity": Extra(False, "publish the limited command on ~/cmd_vel_out "
                                      "(TwistStamped); read at start", read_only=True),
    "base_frame": Extra("base_link", "frame of cmd_vel and child frame of wheel_odom",
                        frame_name),
    "odom_frame": Extra("odom", "frame of the wheel_odom pose (REP-105)", frame_name),
    "tf_frame_prefix": TF_FRAME_PREFIX,
    "enable_odom_tf": Extra(False, "broadcast odom_frame -> base_frame on /tf at every "
                            "wheel_odom (diff_drive_controller's name; its default is true, "
                            "false here: sim_plant's publish_tf broadcasts the same transform "
                            "from the truth, and two broadcasters of one transform make it "
                            "jump between them)"),
    "pose_covariance_diagonal": Extra(
        (), "wheel_odom's pose variances (x, y, z, roll, pitch, yaw), fixed, as "
        "diff_drive_controller's; [] (the default): odom.*_variance_rate times the distance "
        "travelled for x, y and yaw, 1e6 (unknown) for z, roll and pitch",
        covariance_diagonal(empty_allowed=True)),
    "twist_covariance_diagonal": Extra(
        (0.0,) * 6, "wheel_odom's twist variances (vx, vy, vz, wx, wy, wz), fixed, as "
        "diff_drive_controller's (its default: all 0; a differential drive knows vy = 0)",
        covariance_diagonal(empty_allowed=False)),
    "lockstep": Extra(False, "answer every joint_states step (simulated time); read at start",
                      read_only=True),
}
CONVENTION = DIFF_DRIVE_CONTROLLER  # its names (aliases) and spellings, beside ours
MAX_STEP_PERIODS = 2.0  # a longer gap between samples counts as this many periods


class DiffDrive(Node):
    """cmd_vel -> limits -> wheel_speed_ref; joint_states -> wheel_odom."""

    def __init__(self, **kwargs) -> None:
        load_blocks()  # the compiled blocks loaded now, not at the first sample
        super().__init__("diff_drive", **kwargs)
        self.params = ParamBinding(self, GROUPS, EXTRAS, on_apply=self._reconfigure,
                                   deferred=is_managed(self), convention=CONVENTION)
        start(self)

    def setup(self) -> None:
        """Publishers, subscriptions, timers and state from the parameters (a managed node's
        configure; ``nodes.lifecycle``)."""
        s = self.params.settings
        c = s.chassis
        self.limiter = TwistLimiter(s.linear, s.angular, c.wheel_radius, c.track_width,
                                    s.base.wheel_speed_limit)
        self.odometry = WheelOdometry(c.wheel_radius, c.track_width)
        self.command: tuple[float, float] = (0.0, 0.0)  # the latest accepted (v, omega)
        self.guard = InputGuard(self)
        self.cmd_watch = Watchdog(s.base.cmd_vel_timeout)  # arrival times (arrival_ns)
        self.joint_watch = Watchdog(s.checks.input_timeout)
        self.clock_watch = ClockWatch()
        self.limited_count = 0  # samples whose command a limit changed
        self.timeout_count = 0  # samples that slowed down because cmd_vel was stale
        self.resets = 0  # times the clock went back and the state was dropped
        self._computed_ns: int | None = None
        self._answer: JointState | None = None
        self._warned_zero_stamp = False
        self.ref_pub = self.create_publisher(JointState, "wheel_speed_ref", DATA_QOS)
        self.odom_pub = self.create_publisher(Odometry, "wheel_odom", DATA_QOS)
        self.tf_pub = None  # /tf with enable_odom_tf (made here or when it is turned on)
        self._odom_tf_publisher(s)
        self.out_pub = (self.create_publisher(TwistStamped, "~/cmd_vel_out", DATA_QOS)
                        if s.publish_limited_velocity else None)
        if s.use_stamped_cmd_vel:
            self.create_subscription(TwistStamped, "cmd_vel", self._on_stamped, DATA_QOS)
        else:
            self.create_subscription(Twist, "cmd_vel", self._on_twist, DATA_QOS)
        self.create_subscription(JointState, "joint_states", self._on_joints, DATA_QOS)
        self.health = Diagnostics(self, "base", self._health, s.base.rate,
                                  rate_name="wheel_speed_ref")

    def _reconfigure(self, s: SimpleNamespace) -> None:
        c = s.chassis
        self.limiter.configure(s.linear, s.angular, c.wheel_radius, c.track_width,
                               s.base.wheel_speed_limit)
        self.odometry.r, self.odometry.b = c.wheel_radius, c.track_width
        self.cmd_watch.timeout_ns = round(s.base.cmd_vel_timeout * 1e9)
        self.joint_watch.timeout_ns = round(s.checks.input_timeout * 1e9)
        self.health.rate.configured = s.base.rate
        self._odom_tf_publisher(s)

    def _odom_tf_publisher(self, s: SimpleNamespace) -> None:
        """The /tf publisher, once ``enable_odom_tf`` is on: made by setup() or by the
        parameter change that turns it on (a managed node's cleanup destroys either), not at
        a wheel_odom."""
        if s.enable_odom_tf and self.tf_pub is None:
            self.tf_pub = self.create_publisher(TFMessage, "/tf", TF_QOS)

    def reset(self, why: str) -> None:
        """Time went back: the base is taken as at rest, nothing old is sent again."""
        self.resets += 1
        self.limiter.reset()
        self.odometry.reset(self.odometry.pose)
        self._computed_ns = None
        self._answer = None
        self.cmd_watch.reset()
        self.joint_watch.reset()
        self.get_logger().warn(f"{why}: limiter reset, base at rest")

    # Commands ---------------------------------------------------------------------------------

    def _on_stamped(self, msg: TwistStamped) -> None:
        s = self.params.settings
        stamp = to_ns(msg.header.stamp)
        now = self.get_clock().now().nanoseconds
        if stamp == 0:
            if not self._warned_zero_stamp:
                self.get_logger().warn("cmd_vel stamped 0: taken as now (shown once)")
                self._warned_zero_stamp = True
            stamp = now
        frame = msg.header.frame_id
        expected = tf_frame(self, s.base_frame)
        age = (now - stamp) * 1e-9
        tolerance = s.checks.stamp_tolerance
        problems = (
            None if frame in ("", expected) else f"frame '{frame}' is not '{expected}'",
            f"stamp is {age:.3g} s old (cmd_vel_timeout {s.base.cmd_vel_timeout:g} s)"
            if age > s.base.cmd_vel_timeout else None,
            f"stamp is {-age:.3g} s in the future" if tolerance > 0 and -age > tolerance
            else None)
        self._command("cmd_vel", msg.twist, *problems)

    def _on_twist(self, msg: Twist) -> None:
        self._command("cmd_vel", msg)

    def _command(self, topic: str, twist: Twist, *problems: str | None) -> None:
        v, omega = twist.linear.x, twist.angular.z
        if not self.guard.accept(topic, None if finite(v, omega) else (
                f"linear.x or angular.z is not finite ({v}, {omega})"), *problems):
            return
        self.command = (float(v), float(omega))
        self.cmd_watch.feed(arrival_ns(self))

    # Samples ----------------------------------------------------------------------------------

    def _on_joints(self, msg: JointState) -> None:
        if not any(j in msg.name for j in WHEEL_JOINTS):
            return  # joint_states may carry other joints
        now_ns = self.get_clock().now().nanoseconds
        if self.clock_watch.went_back(now_ns):
            self.reset(f"the clock went back to {now_ns * 1e-9:.3f} s")
        s = self.params.settings
        angles, problem = wheel_pair(msg.name, msg.position, "position", WHEEL_ANGLE_BOUND,
                                     "rad")
        stamp = to_ns(msg.header.stamp)
        tolerance = s.checks.stamp_tolerance
        skew = (stamp - now_ns) * 1e-9
        stamp_bad = (f"stamp is {abs(skew):.3g} s {'in the future' if skew > 0 else 'old'}"
                     if tolerance > 0 and abs(skew) > tolerance else None)
        if not self.guard.accept("joint_states", problem, stamp_bad):
            return
        self.joint_watch.feed(arrival_ns(self))
        moved = self.odometry.update(stamp, *angles)
        period_ns = round(1e9 / s.base.rate)
        if s.lockstep:
            if self._answer is not None and stamp == to_ns(self._answer.header.stamp):
                self.ref_pub.publish(self._answer)  # a repeated step
                return
            if self._answer is not None and not due(stamp, self._computed_ns, period_ns):
                held = self._answer
                held.header.stamp = msg.header.stamp  # the held output answers this step
                self.ref_pub.publish(held)
                return
        elif not due_realtime(stamp, self._computed_ns, period_ns):
            return
        last, self._computed_ns = self._computed_ns, stamp
        dt = period_ns * 1e-9 if last is None or stamp <= last else min(
            (stamp - last) * 1e-9, MAX_STEP_PERIODS * period_ns * 1e-9)
        self._step(msg, dt)
        if moved or last is None:
            self._publish_odom(msg.header.stamp)

    def _step(self, msg: JointState, dt: float) -> None:
        target = self.command
        if self.cmd_watch.stale(arrival_ns(self)):
            target = (0.0, 0.0)
            if self.limiter.linear.v or self.limiter.angular.v:
                self.timeout_count += 1
                self.get_logger().warn("cmd_vel is stale: slowing down to zero",
                                       throttle_duration_sec=2.0)
        out = self.limiter.step(*target, dt)
        self.limited_count += out.limited
        ref = wheel_msg(msg.header.stamp, velocity=(out.omega_r, out.omega_l))
        self.ref_pub.publish(ref)
        self.health.rate.count += 1
        self._answer = ref
        if self.out_pub is not None:
            cmd = TwistStamped()
            cmd.header.stamp = msg.header.stamp
            cmd.header.frame_id = tf_frame(self, self.params.settings.base_frame)
            cmd.twist.linear.x, cmd.twist.angular.z = out.v, out.omega
            self.out_pub.publish(cmd)

    def _publish_odom(self, stamp) -> None:
        s = self.params.settings
        o = self.odometry
        msg = Odometry()
        msg.header.stamp = stamp
        msg.header.frame_id = tf_frame(self, s.odom_frame)
        msg.child_frame_id = tf_frame(self, s.base_frame)
        msg.pose.pose.position.x, msg.pose.pose.position.y = o.pose.x, o.pose.y
        msg.pose.pose.orientation = yaw_quaternion(o.pose.theta)
        msg.twist.twist.linear.x, msg.twist.twist.angular.z = o.v, o.omega
        msg.pose.covariance = _diagonal(o.pose_diagonal(s.odom, s.pose_covariance_diagonal))
        msg.twist.covariance = _diagonal(s.twist_covariance_diagonal)
        self.odom_pub.publish(msg)
        if s.enable_odom_tf and self.tf_pub is not None:
            self.tf_pub.publish(odom_transform(msg))

    # Health -----------------------------------------------------------------------------------

    def _health(self, now_ns: int) -> tuple[list[Problem | None], dict[str, object]]:
        lockstep = self.params.settings.lockstep
        joints = watchdog_problem("joint_states", self.joint_watch, now_ns, ERROR,
                                  "no wheel_speed_ref") if not lockstep else None
        cmd = None
        if self.cmd_watch.last_ns is None or self.cmd_watch.stale(now_ns):
            cmd = Problem(WARN, "no fresh cmd_vel: slowing down to zero / at rest")
        problems = [joints, cmd, self.health.rate_check(check=joints is None and not lockstep)]
        values = {"cmd_vel timeout active": cmd is not None,
                  "linear.x [m/s]": self.limiter.linear.v,
                  "angular.z [rad/s]": self.limiter.angular.v,
                  "limited samples": self.limited_count, "timeout samples": self.timeout_count,
                  "resets": self.resets, "wheel odometry distance [m]": self.odometry.distance,
                  "wheel odometry resets": self.odometry.resets, **dropped_values(self.guard)}
        return problems, values

    def halt(self) -> None:
        """The base at rest and the wheels let go (deactivate, shutdown: diff_drive_controller's
        halt): ``messages.release_msg``, on which pid_controller puts 0 V at once."""
        self.limiter.reset()
        self.command = (0.0, 0.0)
        self.ref_pub.publish(release_msg(self.get_clock().now().to_msg()))

    shutdown = halt


def _diagonal(values: tuple[float, ...]) -> list[float]:
    cov = [0.0] * 36
    for i, value in enumerate(values):
        cov[7 * i] = float(value)
    return cov


ManagedDiffDrive = managed(DiffDrive)


def main(args: list[str] | None = None) -> int:
    return run_node(DiffDrive, args)


def main_managed(args: list[str] | None = None) -> int:
    return run_node(ManagedDiffDrive, args)


if __name__ == "__main__":
    raise SystemExit(as_process(main))
