"""``pid_controller``: the inner loop, velocity-form PID per wheel (eq. 15).

From ``wheel_speed_ref`` (JointState velocity) and ``joint_states`` (measured wheel velocity) it
runs eq. 15 (at most once per ``period``, on each new reference) and publishes ``motor_voltage``
(JointState, effort = volts per wheel joint), clamped to ``voltage_limit`` / the supply. In
lockstep it answers each pair of references and joint states with equal stamps. On shutdown it
sends 0 V.
"""

from __future__ import annotations

from types import SimpleNamespace

from rclpy.node import Node
from sensor_msgs.msg import JointState

from ..params import with_prefix
from ..pid import PidParams, WheelSpeedPid
from ..sync import LockstepGate, due_realtime
from .common import (
    DATA_QOS,
    ROBOT_GROUPS,
    Extra,
    ParamBinding,
    robot_of,
    run_node,
    stamp_of,
    to_ns,
    wheel_msg,
    wheel_values,
)

GROUPS = {**ROBOT_GROUPS, "pid": with_prefix(PidParams, "")}
EXTRAS = {
    "lockstep": Extra(False, "answer only pairs of wheel_speed_ref and joint_states with equal "
                      "stamps (simulated time); read at start", read_only=True),
}


class PidController(Node):
    """Motor voltages from wheel-speed references and measured wheel speeds.

    Sample-driven like ``fbl_controller``: each reference (at most one per ``period``) is
    answered at once from the latest ``joint_states``, stamped with the reference's stamp (the
    time of the feedback that caused it).
    """

    def __init__(self, **kwargs) -> None:
        super().__init__("pid_controller", **kwargs)
        self.params = ParamBinding(self, GROUPS, EXTRAS, on_apply=self._reconfigure)
        s = self.params.settings
        self.pid = WheelSpeedPid(s.pid, s.pid.output_limit(s.motor.supply_voltage))
        self.measured: tuple[float, float] | None = None  # (right, left) [rad/s]
        self._computed_ns: int | None = None
        self.gate: LockstepGate[JointState] = LockstepGate()
        self.voltage_pub = self.create_publisher(JointState, "motor_voltage", DATA_QOS)
        self.create_subscription(JointState, "wheel_speed_ref", self._on_reference, DATA_QOS)
        self.create_subscription(JointState, "joint_states", self._on_joints, DATA_QOS)

    def _reconfigure(self, s: SimpleNamespace) -> None:
        self.pid.configure(s.pid, s.pid.output_limit(robot_of(s).motor.supply_voltage))

    # Data flow --------------------------------------------------------------------------------

    def _on_reference(self, msg: JointState) -> None:
        reference = wheel_values(msg, "velocity")
        if reference is None:
            self.get_logger().warn("wheel_speed_ref without both wheel joints: ignored",
                                   throttle_duration_sec=2.0)
            return
        stamp = to_ns(msg.header.stamp)
        if self.params.settings.lockstep:
            self._lockstep(0, stamp, reference)
            return
        period_ns = round(self.params.settings.pid.period * 1e9)
        if self.measured is not None and due_realtime(stamp, self._computed_ns, period_ns):
            self._computed_ns = stamp
            self._send(msg.header.stamp, reference, self.measured)

    def _on_joints(self, msg: JointState) -> None:
        measured = wheel_values(msg, "velocity")
        if measured is None:
            return  # joint_states may carry other joints; ours are not in this one
        self.measured = measured
        if self.params.settings.lockstep:
            self._lockstep(1, to_ns(msg.header.stamp), measured)

    def _lockstep(self, slot: int, stamp: int, values: tuple[float, float]) -> None:
        verdict, reference, measured = self.gate.offer(slot, stamp, values)
        if verdict == "repeat":
            self.voltage_pub.publish(self.gate.answer)
        elif verdict == "compute":
            self.gate.answered(stamp, self._send(stamp_of(stamp), reference, measured))

    def _send(self, stamp, reference: tuple[float, float],
              measured: tuple[float, float]) -> JointState:
        u_r, u_l = self.pid.update(*reference, *measured)  # eq. 15 per wheel
        msg = wheel_msg(stamp, effort=(u_r, u_l))
        self.voltage_pub.publish(msg)
        return msg

    def shutdown(self) -> None:
        """Leave the motors at 0 V."""
        self.pid.reset()
        self.voltage_pub.publish(wheel_msg(self.get_clock().now().to_msg(), effort=(0.0, 0.0)))


def main(args: list[str] | None = None) -> int:
    return run_node(PidController, args)


if __name__ == "__main__":
    raise SystemExit(main())
