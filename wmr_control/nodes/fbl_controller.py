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

from geometry_msgs.msg import TwistStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from sensor_msgs.msg import JointState

from ..controllers import CONTROLLERS
from ..fbl import FblOutput, FblParams
from ..params import with_prefix
from ..paths import CarrotPoint
from ..plant import Pose, body_velocity
from ..sync import LockstepGate, due, due_realtime
from .common import (
    DATA_QOS,
    ROBOT_GROUPS,
    Extra,
    ParamBinding,
    carrot_of,
    frame_name,
    one_of,
    pose_of,
    robot_of,
    run_node,
    stamp_of,
    to_ns,
    to_sec,
    wheel_msg,
)

GROUPS = {**ROBOT_GROUPS, "fbl": with_prefix(FblParams, ""),
          **{name: group for name, (group, _) in CONTROLLERS.items() if name != "fbl"}}
EXTRAS = {
    "controller": Extra("fbl", f"outer loop: {', '.join(CONTROLLERS)} (fbl: the paper's eq. 13)",
                        one_of(*CONTROLLERS)),
    "publish_cmd_vel": Extra(False, "also publish cmd_vel (TwistStamped); read at start",
                             read_only=True),
    "base_frame": Extra("base_link", "frame of cmd_vel", frame_name),
    "lockstep": Extra(False, "answer only pairs of odom and carrot with equal stamps (simulated "
                      "time); read at start", read_only=True),
}


class FblController(Node):
    """Wheel-speed references from the robot pose and the carrot.

    Sample-driven: each ``odom`` sample (at most ``rate`` of them per second) is answered at
    once with references stamped with that sample's time, so the latency from feedback to
    command is only the computation, and ``odom`` stamps trace every command to its cause.
    """

    def __init__(self, **kwargs) -> None:
        super().__init__("fbl_controller", **kwargs)
        self.params = ParamBinding(self, GROUPS, EXTRAS)
        s = self.params.settings
        self.carrot: CarrotPoint | None = None
        self.output: FblOutput | None = None
        self._computed_ns: int | None = None
        self.gate: LockstepGate[tuple] = LockstepGate()
        self.ref_pub = self.create_publisher(JointState, "wheel_speed_ref", DATA_QOS)
        self.error_pub = self.create_publisher(Vector3Stamped, "tracking_error", DATA_QOS)
        self.cmd_pub = (self.create_publisher(TwistStamped, "cmd_vel", DATA_QOS)
                        if s.publish_cmd_vel else None)
        self.create_subscription(Odometry, "odom", self._on_odom, DATA_QOS)
        self.create_subscription(Odometry, "carrot", self._on_carrot, DATA_QOS)

    def compute(self, pose: Pose, carrot: CarrotPoint) -> FblOutput:
        """The selected outer loop (eq. 13 by default) with the current parameters."""
        s = self.params.settings
        c = robot_of(s).chassis
        _, law = CONTROLLERS[s.controller]
        own = s.fbl if s.controller == "fbl" else getattr(s, s.controller)
        self.output = law(own, s.fbl, c.wheel_radius, c.track_width, pose, carrot)
        return self.output

    @property
    def period_ns(self) -> int:
        return round(1e9 / self.params.settings.fbl.rate)

    # Data flow --------------------------------------------------------------------------------

    def _on_odom(self, msg: Odometry) -> None:
        stamp = to_ns(msg.header.stamp)
        pose = pose_of(msg)
        if self.params.settings.lockstep:
            self._lockstep(0, stamp, pose)
        elif self.carrot is not None and due_realtime(stamp, self._computed_ns, self.period_ns):
            self._computed_ns = stamp
            carrot = self.carrot.at(to_sec(msg.header.stamp))
            self._publish(msg.header.stamp, self.compute(pose, carrot))

    def _on_carrot(self, msg: Odometry) -> None:
        self.carrot = carrot_of(msg)
        if self.params.settings.lockstep:
            self._lockstep(1, to_ns(msg.header.stamp), self.carrot)

    def _lockstep(self, slot: int, stamp: int, value: Pose | CarrotPoint) -> None:
        verdict, pose, carrot = self.gate.offer(slot, stamp, value)
        if verdict == "repeat":
            for pub, sent in zip(self._output_publishers(), self.gate.answer, strict=True):
                pub.publish(sent)
        elif verdict == "compute":
            if self.output is None or due(stamp, self._computed_ns, self.period_ns):
                self.compute(pose, carrot)
                self._computed_ns = stamp
            self.gate.answered(stamp, self._publish(stamp_of(stamp), self.output))

    def _output_publishers(self) -> list:
        return [p for p in (self.ref_pub, self.error_pub, self.cmd_pub) if p is not None]

    def _publish(self, stamp, out: FblOutput) -> tuple:
        s = self.params.settings
        ref = wheel_msg(stamp, velocity=(out.omega_r_ref, out.omega_l_ref))
        err = Vector3Stamped()
        err.header.stamp = stamp
        err.header.frame_id = s.base_frame
        err.vector.x, err.vector.y = out.e_l, out.e_theta
        err.vector.z = float(out.singular) + 2.0 * float(out.limited)
        sent = [ref, err]
        if self.cmd_pub is not None:
            v, omega = body_velocity(robot_of(s), out.omega_r_ref, out.omega_l_ref)
            cmd = TwistStamped()
            cmd.header.stamp = stamp
            cmd.header.frame_id = s.base_frame
            cmd.twist.linear.x, cmd.twist.angular.z = v, omega
            sent.append(cmd)
        for pub, m in zip(self._output_publishers(), sent, strict=True):
            pub.publish(m)
        return tuple(sent)


def main(args: list[str] | None = None) -> int:
    return run_node(FblController, args)


if __name__ == "__main__":
    raise SystemExit(main())
