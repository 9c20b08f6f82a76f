"""``fbl_controller``: the outer loop, feedback-linearised Follow-the-Carrot (eq. 8-14).

For each ``odom`` sample (up to ``rate`` per second) and the latest ``carrot`` (moved on to the
sample's time at its velocity) it computes eq. 13 and publishes
``wheel_speed_ref`` (sensor_msgs/JointState, velocity per wheel joint [rad/s]) and
``tracking_error`` (geometry_msgs/Vector3Stamped: x = e_l [m], y = e_theta [rad],
z = flags: 1 if a singularity regularisation was active + 2 if the references were limited).
With ``publish_cmd_vel`` it also publishes ``cmd_vel`` (geometry_msgs/TwistStamped, v and
omega of the same references, eq. 1-2) for any diff-drive base. In lockstep it answers each
pair of ``odom`` and ``carrot`` with equal stamps, holding its output between its own samples.
"""

from __future__ import annotations

from builtin_interfaces.msg import Time
from geometry_msgs.msg import TwistStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import JointState

from wmr_control.analysis.series import error_flags
from wmr_control.base.jit import load_blocks
from wmr_control.base.spec import with_prefix
from wmr_control.base.stop import as_process
from wmr_control.control.fbl import FblOutput, FblParams
from wmr_control.control.outer_laws import CONTROLLERS, outer_law
from wmr_control.graph.health import ERROR, Problem
from wmr_control.graph.sync import LockstepGate, due, due_realtime
from wmr_control.graph.validation import (
    ClockWatch,
    InputChecks,
    Watchdog,
    all_finite,
    frame_problem,
    stamp_problem,
    wheel_speed_bound,
)
from wmr_control.model.plant import Pose, body_velocity
from wmr_control.nodes.diagnostics import Diagnostics, dropped_values, watchdog_problem
from wmr_control.nodes.inputs import (
    CommandGuard,
    InputGuard,
    arrival_ns,
    node_time_ns,
    odometry_problem,
)
from wmr_control.nodes.lifecycle import is_managed, managed, start
from wmr_control.nodes.messages import (
    DATA_QOS,
    WHEEL_JOINTS,
    carrot_of,
    light,
    pose_of,
    release_msg,
    to_ns,
    to_sec,
)
from wmr_control.nodes.parameters import (
    ROBOT_GROUPS,
    TF_FRAME_PREFIX,
    Extra,
    FrameNames,
    ParamBinding,
    frame_name,
    one_of,
    robot_of,
)
from wmr_control.nodes.spin import run_node
from wmr_control.paths.reference import CarrotPoint
from wmr_control.storage.cdr import JointStateWriter, Vector3StampedWriter

GROUPS = {**ROBOT_GROUPS, "fbl": with_prefix(FblParams, ""), "checks": InputChecks,
          **{name: group for name, (group, _) in CONTROLLERS.items() if name != "fbl"}}
EXTRAS = {
    "controller": Extra("fbl", f"outer loop: {', '.join(CONTROLLERS)} (fbl: the paper's eq. 13)",
                        one_of(*CONTROLLERS)),
    "publish_cmd_vel": Extra(False, "also publish cmd_vel (TwistStamped); read at start",
                             read_only=True),
    "base_frame": Extra("base_link", "frame of cmd_vel", frame_name),
    "odom_frame": Extra("odom", "frame odom and carrot must be in (REP-105)", frame_name),
    "tf_frame_prefix": TF_FRAME_PREFIX,
    "lockstep": Extra(False, "answer only pairs of odom and carrot with equal stamps (simulated "
                      "time); read at start", read_only=True),
}


ZERO = FblOutput(0.0, 0.0, 0.0, 0.0, False, False)  # what a stale or broken input gets


class FblController(Node):
    """Wheel-speed references from the robot pose and the carrot.

    Sample-driven: each ``odom`` sample (at most ``rate`` of them per second) is answered at
    once with references stamped with that sample's time, so the latency from feedback to
    command is only the computation, and ``odom`` stamps trace every command to its cause.
    """

    def __init__(self, **kwargs) -> None:
        load_blocks()  # the compiled blocks loaded now, not at the first sample
        super().__init__("fbl_controller", **kwargs)
        self.params = ParamBinding(self, GROUPS, EXTRAS, on_apply=self._reconfigure,
                                   deferred=is_managed(self))
        self.frames = FrameNames(self)
        start(self)

    def setup(self) -> None:
        """Publishers, subscriptions, timers and state from the parameters (a managed node's
        configure; ``nodes.lifecycle``)."""
        s = self.params.settings
        self.carrot: CarrotPoint | None = None
        self.output: FblOutput | None = None
        self._computed_ns: int | None = None
        self.gate: LockstepGate[tuple] = LockstepGate()
        self.guard = InputGuard(self)
        self.commands = CommandGuard(self)
        self.speed_bound = wheel_speed_bound(robot_of(s))  # |wheel_speed_ref| no wheel reaches
        self.odom_watch = Watchdog(s.checks.input_timeout)  # arrival times (arrival_ns)
        self.carrot_watch = Watchdog(s.checks.input_timeout)
        self.clock_watch = ClockWatch()
        self._checked_ns: int | None = None  # the clock as _valid read it (for arrival_ns)
        self.singular_count = 0  # samples where eq. 13 was regularised
        self.limited_count = 0  # samples where the references were scaled to the limit
        self.stale_count = 0  # samples answered with zero because an input was stale
        self.resets = 0  # times the clock went back and the state was dropped
        self.ref_pub = self.create_publisher(JointState, "wheel_speed_ref", DATA_QOS)
        self.error_pub = self.create_publisher(Vector3Stamped, "tracking_error", DATA_QOS)
        # written serialized at every answer (a lockstep repeat re-sends them as they are)
        self._ref_writer = JointStateWriter(WHEEL_JOINTS, (False, True, False))
        self._error_writer: tuple[str, Vector3StampedWriter] | None = None  # (frame, writer)
        self.cmd_pub = (self.create_publisher(TwistStamped, "cmd_vel", DATA_QOS)
                        if s.publish_cmd_vel else None)
        reject = self.guard.reject
        self.create_subscription(Odometry, "odom",
                                 light(Odometry, "odom", self._on_odom, reject, rclpy_stamp=False),
                                 DATA_QOS, raw=True)
        self.create_subscription(Odometry, "carrot",
                                 light(Odometry, "carrot", self._on_carrot, reject,
                                       rclpy_stamp=False), DATA_QOS, raw=True)
        self.watchdog_timer = None
        if not s.lockstep:  # in lockstep time waits for us: nothing can go stale
            self.watchdog_timer = self.create_timer(0.5 * s.checks.input_timeout,
                                                    self._watchdog)
        self.health = Diagnostics(self, "tracking", self._health, s.fbl.rate,
                                  rate_name="wheel_speed_ref")

    def _reconfigure(self, s) -> None:
        self.speed_bound = wheel_speed_bound(robot_of(s))
        for watch in (self.odom_watch, self.carrot_watch):
            watch.timeout_ns = round(s.checks.input_timeout * 1e9)
        if self.watchdog_timer is not None:  # checks at half the (new) timeout
            self.destroy_timer(self.watchdog_timer)
            self.watchdog_timer = self.create_timer(0.5 * s.checks.input_timeout, self._watchdog)
        self.health.rate.configured = s.fbl.rate

    def _health(self, now_ns: int) -> tuple[list[Problem | None], dict[str, object]]:
        s = self.params.settings
        problems: list[Problem | None] = [self.commands.problem()]
        if s.lockstep:
            if not self.health.achieved:
                problems.append(Problem(ERROR, "lockstep: no step answered"))
        else:
            problems += [watchdog_problem(topic, watch, now_ns, ERROR, "commanding zero")
                         for topic, watch in (("odom", self.odom_watch),
                                              ("carrot", self.carrot_watch))]
            if not any(problems):
                problems.append(self.health.rate_check())
        stale = not s.lockstep and (self.odom_watch.stale(now_ns)
                                    or self.carrot_watch.stale(now_ns))
        out = self.output
        values = {"controller": s.controller, "watchdog active (zero command)": stale,
                  "e_l [m]": out.e_l if out else "n/a",
                  "e_theta [rad]": out.e_theta if out else "n/a",
                  "singular samples": self.singular_count, "limited samples": self.limited_count,
                  "stale samples": self.stale_count, "resets": self.resets,
                  "refused commands": self.commands.refused,
                  **dropped_values(self.guard)}
        return problems, values

    def reset(self, why: str) -> None:
        """Time went back (a restarted simulation or clock, a replayed bag): drop every input
        and output kept from the old time, so nothing computed then is sent for the new one."""
        self.resets += 1
        self.carrot = None
        self.output = None
        self._computed_ns = None
        self.gate.reset()
        self.odom_watch.reset()
        self.carrot_watch.reset()
        self.get_logger().warn(f"{why}: controller state reset")

    def _check_clock(self, now: int | None = None) -> None:
        """Reset when the node's clock (``now``, read here if not given) went back."""
        if now is None:
            now = node_time_ns(self)
        if self.clock_watch.went_back(now):
            self.reset(f"the clock went back to {now * 1e-9:.3f} s")

    def compute(self, pose: Pose, carrot: CarrotPoint) -> FblOutput:
        """The selected outer loop (eq. 13 by default) with the current parameters."""
        s = self.params.settings
        c = robot_of(s).chassis
        out = outer_law(s.controller, s, c.wheel_radius, c.track_width, pose, carrot)
        if not all_finite(out.omega_r_ref, out.omega_l_ref, out.e_l, out.e_theta):
            self.get_logger().error(f"{s.controller} law gave a non-finite output for "
                                    f"{pose}, {carrot}: commanding zero")
            out = ZERO
        self.singular_count += out.singular
        self.limited_count += out.limited
        if out.singular:
            self.get_logger().info(
                f"eq. 13 regularised (carrot abeam or on the robot): {self.singular_count} "
                "samples so far", throttle_duration_sec=5.0)
        self.output = out
        return out

    @property
    def period_ns(self) -> int:
        return round(1e9 / self.params.settings.fbl.rate)

    # Data flow --------------------------------------------------------------------------------

    def _valid(self, topic: str, msg: Odometry) -> bool:
        now = self._checked_ns = node_time_ns(self)  # the clock while this input is handled
        self._check_clock(now)
        s = self.params.settings
        return self.guard.accept(
            topic, odometry_problem(msg), frame_problem(msg.header.frame_id,
                                                          self.frames(s.odom_frame)),
            stamp_problem(to_ns(msg.header.stamp), now, s.checks.stamp_tolerance))

    def _on_odom(self, msg: Odometry) -> None:
        if not self._valid("odom", msg):
            return
        stamp = to_ns(msg.header.stamp)
        pose = pose_of(msg)
        s = self.params.settings
        if s.lockstep:
            self._lockstep(0, stamp, pose)
            return
        now = arrival_ns(self, self._checked_ns)
        self.odom_watch.feed(now)
        if self.carrot is None or not due_realtime(stamp, self._computed_ns, self.period_ns):
            return
        self._computed_ns = stamp
        if self.carrot_watch.stale(now):
            self.stale_count += 1
            self.get_logger().warn("carrot is stale: commanding zero wheel speed until it "
                                   "returns", throttle_duration_sec=2.0)
            self._publish(msg.header.stamp.sec, msg.header.stamp.nanosec, ZERO)
            return
        carrot = self.carrot.at(to_sec(msg.header.stamp))
        self._publish(msg.header.stamp.sec, msg.header.stamp.nanosec, self.compute(pose, carrot))

    def _on_carrot(self, msg: Odometry) -> None:
        if not self._valid("carrot", msg):
            return
        self.carrot = carrot_of(msg)
        self.carrot_watch.feed(arrival_ns(self, self._checked_ns))
        if self.params.settings.lockstep:
            self._lockstep(1, to_ns(msg.header.stamp), self.carrot)

    def _watchdog(self) -> None:
        """No odom for ``input_timeout``: keep commanding zero wheel speed until it returns."""
        self._check_clock()
        now = self.get_clock().now()
        if self.odom_watch.last_ns is None or not self.odom_watch.stale(arrival_ns(self)):
            return
        self.stale_count += 1
        self.get_logger().warn("odom is stale: commanding zero wheel speed until it returns",
                               throttle_duration_sec=2.0)
        self._publish(*now.seconds_nanoseconds(), ZERO)

    def _lockstep(self, slot: int, stamp: int, value: Pose | CarrotPoint) -> None:
        if self.gate.went_back(stamp):
            self.reset(f"lockstep time went back to {stamp * 1e-9:.3f} s")
        verdict, pose, carrot = self.gate.offer(slot, stamp, value)
        if verdict == "repeat":
            for pub, sent in zip(self._output_publishers(), self.gate.answer, strict=True):
                pub.publish(sent)
        elif verdict == "compute":
            if self.output is None or due(stamp, self._computed_ns, self.period_ns):
                self.compute(pose, carrot)
                self._computed_ns = stamp
            self.gate.answered(stamp, self._publish(*divmod(stamp, 1_000_000_000), self.output))

    def halt(self) -> None:
        """Deactivate: the wheels let go (``messages.release_msg``): pid_controller puts 0 V
        on them at once."""
        self.output = None
        self.ref_pub.publish(release_msg(self.get_clock().now().to_msg()))

    def _output_publishers(self) -> list:
        return [p for p in (self.ref_pub, self.error_pub, self.cmd_pub) if p is not None]

    def _publish(self, sec: int, nanosec: int, out: FblOutput) -> tuple:
        """Publish ``out`` stamped (``sec``, ``nanosec``): wheel_speed_ref and tracking_error
        (written serialized), cmd_vel where switched on; what was sent, for re-sends."""
        s = self.params.settings
        if not self.commands.allows((out.omega_r_ref, out.omega_l_ref), self.speed_bound):
            out = ZERO
            self.reset("a command was refused")
        self.health.rate.count += 1
        ref = self._ref_writer.pack(sec, nanosec, (out.omega_l_ref, out.omega_r_ref))  # left 1st
        frame = self.frames(s.base_frame)
        if self._error_writer is None or self._error_writer[0] != frame:
            self._error_writer = (frame, Vector3StampedWriter(frame))
        err = self._error_writer[1].pack(sec, nanosec, out.e_l, out.e_theta,
                                         error_flags(out.singular, out.limited))
        sent = [ref, err]
        if self.cmd_pub is not None:
            v, omega = body_velocity(robot_of(s), out.omega_r_ref, out.omega_l_ref)
            cmd = TwistStamped()
            cmd.header.stamp = Time(sec=sec, nanosec=nanosec)
            cmd.header.frame_id = frame
            cmd.twist.linear.x, cmd.twist.angular.z = v, omega
            sent.append(cmd)
        for pub, m in zip(self._output_publishers(), sent, strict=True):
            pub.publish(m)
        return tuple(sent)


ManagedFblController = managed(FblController)


def main(args: list[str] | None = None) -> int:
    return run_node(FblController, args)


def main_managed(args: list[str] | None = None) -> int:
    return run_node(ManagedFblController, args)


if __name__ == "__main__":
    raise SystemExit(as_process(main))
