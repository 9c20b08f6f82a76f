"""``fbl_controller``: the outer loop, feedback-linearised Follow-the-Carrot (eq. 8-14).

From ``odom`` and ``carrot`` (nav_msgs/Odometry) it computes eq. 13 at ``rate`` and publishes
``wheel_speed_ref`` (sensor_msgs/JointState, velocity per wheel joint [rad/s]) and
``tracking_error`` (geometry_msgs/Vector3Stamped: x = e_l [m], y = e_theta [rad],
z = flags: 1 if a singularity regularisation was active + 2 if the references were limited).
With ``publish_cmd_vel`` it also publishes ``cmd_vel`` (geometry_msgs/TwistStamped, v and
omega of the same references, eq. 1-2) for any diff-drive base. In lockstep it answers each
pair of ``odom`` and ``carrot`` with equal stamps, holding its output between its own samples.
"""

from __future__ import annotations

from types import SimpleNamespace

from geometry_msgs.msg import TwistStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import JointState

from ..fbl import FblOutput, FblParams, fbl_law
from ..params import with_prefix
from ..plant import Pose, body_velocity
from ..sync import LockstepGate, due
from .common import (
    DATA_QOS,
    ROBOT_GROUPS,
    Extra,
    ParamBinding,
    carrot_of,
    frame_name,
    pose_of,
    robot_of,
    run_node,
    stamp_of,
    to_ns,
    wheel_msg,
)

GROUPS = {**ROBOT_GROUPS, "fbl": with_prefix(FblParams, "")}
EXTRAS = {
    "publish_cmd_vel": Extra(False, "also publish cmd_vel (TwistStamped); read at start",
                             read_only=True),
    "base_frame": Extra("base_link", "frame of cmd_vel", frame_name),
    "lockstep": Extra(False, "answer stamped inputs instead of running on a timer; read at "
                      "start", read_only=True),
}


class FblController(Node):
    """Wheel-speed references from the robot pose and the carrot."""

    def __init__(self, **kwargs) -> None:
        super().__init__("fbl_controller", **kwargs)
        self.params = ParamBinding(self, GROUPS, EXTRAS, on_apply=self._reconfigure)
        s = self.params.settings
        self.pose: Pose | None = None
        self.carrot = None
        self.output: FblOutput | None = None
        self._computed_ns: int | None = None
        self.gate: LockstepGate[tuple] = LockstepGate()
        self.ref_pub = self.create_publisher(JointState, "wheel_speed_ref", DATA_QOS)
        self.error_pub = self.create_publisher(Vector3Stamped, "tracking_error", DATA_QOS)
        self.cmd_pub = (self.create_publisher(TwistStamped, "cmd_vel", DATA_QOS)
                        if s.publish_cmd_vel else None)
        self.create_subscription(Odometry, "odom", self._on_odom, DATA_QOS)
        self.create_subscription(Odometry, "carrot", self._on_carrot, DATA_QOS)
        self.timer = None
        if not s.lockstep:
            self._start_timer()

    def _start_timer(self) -> None:
        if self.timer is not None:
            self.destroy_timer(self.timer)
        self.timer = self.create_timer(1.0 / self.params.settings.fbl.rate, self._on_timer)

    def _reconfigure(self, s: SimpleNamespace) -> None:
        if not s.lockstep:
            self._start_timer()

    def compute(self, pose: Pose, carrot) -> FblOutput:
        s = self.params.settings
        c = robot_of(s).chassis
        self.output = fbl_law(s.fbl, c.wheel_radius, c.track_width, pose, carrot)
        return self.output

    # Data flow --------------------------------------------------------------------------------

    def _on_odom(self, msg: Odometry) -> None:
        self.pose = pose_of(msg)
        if self.params.settings.lockstep:
            self._lockstep(0, msg, self.pose)

    def _on_carrot(self, msg: Odometry) -> None:
        self.carrot = carrot_of(msg)
        if self.params.settings.lockstep:
            self._lockstep(1, msg, self.carrot)

    def _on_timer(self) -> None:
        if self.pose is None or self.carrot is None:
            return
        self._publish(self.get_clock().now().to_msg(), self.compute(self.pose, self.carrot))

    def _lockstep(self, slot: int, msg: Odometry, value) -> None:
        stamp = to_ns(msg.header.stamp)
        verdict, pose, carrot = self.gate.offer(slot, stamp, value)
        if verdict == "repeat":
            for pub, out in zip(self._publishers_for_replay(), self.gate.answer, strict=True):
                pub.publish(out)
        elif verdict == "compute":
            period_ns = round(1e9 / self.params.settings.fbl.rate)
            if self.output is None or due(stamp, self._computed_ns, period_ns):
                self.compute(pose, carrot)
                self._computed_ns = stamp
            self.gate.answered(stamp, self._publish(stamp_of(stamp), self.output))

    def _publishers_for_replay(self) -> list:
        return [p for p in (self.ref_pub, self.error_pub, self.cmd_pub) if p is not None]

    def _publish(self, stamp, out: FblOutput) -> tuple:
        ref = wheel_msg(stamp, velocity=(out.omega_r_ref, out.omega_l_ref))
        err = Vector3Stamped()
        err.header.stamp = stamp
        err.header.frame_id = self.params.settings.base_frame
        err.vector.x, err.vector.y = out.e_l, out.e_theta
        err.vector.z = float(out.singular) + 2.0 * float(out.limited)
        sent = [ref, err]
        self.ref_pub.publish(ref)
        self.error_pub.publish(err)
        if self.cmd_pub is not None:
            v, omega = body_velocity(robot_of(self.params.settings), out.omega_r_ref,
                                     out.omega_l_ref)
            cmd = TwistStamped()
            cmd.header.stamp = stamp
            cmd.header.frame_id = self.params.settings.base_frame
            cmd.twist.linear.x, cmd.twist.angular.z = v, omega
            self.cmd_pub.publish(cmd)
            sent.append(cmd)
        return tuple(sent)


def main(args: list[str] | None = None) -> int:
    return run_node(FblController, args)


if __name__ == "__main__":
    raise SystemExit(main())
