"""``pid_controller``: the inner loop, velocity-form PID per wheel (eq. 15).

From ``wheel_speed_ref`` (JointState velocity) and ``joint_states`` (measured wheel velocity) it
runs eq. 15 every ``period`` and publishes ``motor_voltage`` (JointState, effort = volts per
wheel joint), clamped to ``voltage_limit`` / the supply. In lockstep it answers each pair of
references and joint states with equal stamps. On shutdown it sends 0 V.
"""

from __future__ import annotations

from types import SimpleNamespace

from rclpy.node import Node
from sensor_msgs.msg import JointState

from ..params import with_prefix
from ..pid import PidParams, WheelSpeedPid
from ..sync import LockstepGate
from .common import (
    DATA_QOS,
    ROBOT_GROUPS,
    Extra,
    ParamBinding,
    robot_of,
    run_node,
    to_ns,
    wheel_msg,
    wheel_values,
)

GROUPS = {**ROBOT_GROUPS, "pid": with_prefix(PidParams, "")}
EXTRAS = {
    "lockstep": Extra(False, "answer stamped inputs instead of running on a timer; read at "
                      "start", read_only=True),
}


class PidController(Node):
    """Motor voltages from wheel-speed references and measured wheel speeds."""

    def __init__(self, **kwargs) -> None:
        super().__init__("pid_controller", **kwargs)
        self.params = ParamBinding(self, GROUPS, EXTRAS, on_apply=self._reconfigure)
        s = self.params.settings
        self.pid = WheelSpeedPid(s.pid, s.pid.output_limit(s.motor.supply_voltage))
        self.reference: tuple[float, float] | None = None  # (right, left) [rad/s]
        self.measured: tuple[float, float] | None = None
        self.gate: LockstepGate[JointState] = LockstepGate()
        self.voltage_pub = self.create_publisher(JointState, "motor_voltage", DATA_QOS)
        self.create_subscription(JointState, "wheel_speed_ref", self._on_reference, DATA_QOS)
        self.create_subscription(JointState, "joint_states", self._on_joints, DATA_QOS)
        self.timer = None
        if not s.lockstep:
            self._start_timer()

    def _start_timer(self) -> None:
        if self.timer is not None:
            self.destroy_timer(self.timer)
        self.timer = self.create_timer(self.params.settings.pid.period, self._on_timer)

    def _reconfigure(self, s: SimpleNamespace) -> None:
        self.pid.configure(s.pid, s.pid.output_limit(robot_of(s).motor.supply_voltage))
        if not s.lockstep:
            self._start_timer()

    # Data flow --------------------------------------------------------------------------------

    def _on_reference(self, msg: JointState) -> None:
        values = wheel_values(msg, "velocity")
        if values is None:
            self.get_logger().warn("wheel_speed_ref without both wheel joints: ignored",
                                   throttle_duration_sec=2.0)
            return
        self.reference = values
        if self.params.settings.lockstep:
            self._lockstep(0, msg, values)

    def _on_joints(self, msg: JointState) -> None:
        values = wheel_values(msg, "velocity")
        if values is None:
            return  # joint_states may carry other joints; ours are not in this one
        self.measured = values
        if self.params.settings.lockstep:
            self._lockstep(1, msg, values)

    def _on_timer(self) -> None:
        if self.reference is None or self.measured is None:
            return
        self._send(self.get_clock().now().to_msg(), self.reference, self.measured)

    def _lockstep(self, slot: int, msg: JointState, values: tuple[float, float]) -> None:
        stamp = to_ns(msg.header.stamp)
        verdict, reference, measured = self.gate.offer(slot, stamp, values)
        if verdict == "repeat":
            self.voltage_pub.publish(self.gate.answer)
        elif verdict == "compute":
            self.gate.answered(stamp, self._send(msg.header.stamp, reference, measured))

    def _send(self, stamp, reference: tuple[float, float],
              measured: tuple[float, float]) -> JointState:
        u_r, u_l = self.pid.update(*reference, *measured)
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
