"""``pid_controller``: the inner loop, velocity-form PID per wheel (eq. 15).

From ``wheel_speed_ref`` (JointState velocity) and ``joint_states`` (measured wheel velocity) it
runs eq. 15 (at most once per ``period``, on each new reference) and publishes ``motor_voltage``
(JointState, effort = volts per wheel joint), clamped to ``voltage_limit`` / the supply. In
lockstep it answers each pair of references and joint states with equal stamps. On shutdown it
sends 0 V.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

from rclpy.node import Node
from sensor_msgs.msg import JointState

from wmr_control.base.jit import load_blocks
from wmr_control.base.spec import with_prefix
from wmr_control.base.stop import as_process
from wmr_control.base.wheels import LEFT_JOINT, RIGHT_JOINT
from wmr_control.control.pid import PidParams, WheelSpeedPid, check_inner_loop
from wmr_control.graph.health import ERROR, Problem
from wmr_control.graph.sync import LockstepGate, due_realtime
from wmr_control.graph.validation import (
    ClockWatch,
    InputChecks,
    Watchdog,
    position_problem,
    stamp_problem,
    voltage_bound,
    wheel_speed_bound,
    wheel_values,
)
from wmr_control.nodes.diagnostics import Diagnostics, dropped_values, watchdog_problem
from wmr_control.nodes.inputs import CommandGuard, InputGuard, arrival_ns, node_time_ns
from wmr_control.nodes.lifecycle import is_managed, managed, start
from wmr_control.nodes.messages import (
    DATA_QOS,
    WHEEL_JOINTS,
    as_time,
    is_release,
    light,
    to_ns,
    wheel_msg,
)
from wmr_control.nodes.parameters import ROBOT_GROUPS, Extra, ParamBinding, robot_of
from wmr_control.nodes.spin import run_node
from wmr_control.storage.cdr import JointStateWriter

GROUPS = {**ROBOT_GROUPS, "pid": with_prefix(PidParams, ""), "checks": InputChecks}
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
        load_blocks()  # the compiled blocks loaded now, not at the first sample
        super().__init__("pid_controller", **kwargs)
        self.params = ParamBinding(self, GROUPS, EXTRAS, check=check_inner_loop,
                                   on_apply=self._reconfigure, deferred=is_managed(self))
        start(self)

    def setup(self) -> None:
        """Publishers, subscriptions, timers and state from the parameters (a managed node's
        configure; ``nodes.lifecycle``)."""
        s = self.params.settings
        self.pid = WheelSpeedPid(s.pid, s.pid.output_limit(s.motor.supply_voltage),
                                 wheel_speed_bound(robot_of(s)))
        self.commands = CommandGuard(self)
        self.voltage_bound = min(self.pid.right.limit, voltage_bound(robot_of(s)))
        self.measured: tuple[float, float] | None = None  # (right, left) [rad/s]
        self._computed_ns: int | None = None
        self.guard = InputGuard(self)
        self.reference_watch = Watchdog(s.checks.input_timeout)  # arrival times (arrival_ns)
        self.measured_watch = Watchdog(s.checks.input_timeout)
        self.clock_watch = ClockWatch()
        self._checked_ns: int | None = None  # the clock as _valid read it (for arrival_ns)
        self.resets = 0  # times the clock went back and the state was dropped
        self.period_mismatch_ns: int | None = None  # lockstep step, when it is not ``period``
        self.saturated_count = 0  # samples with a voltage at the limit
        self.stale_count = 0  # samples answered with 0 V because an input was stale
        self.released = 0  # references that let go of the wheels (answered with 0 V)
        self.gate: LockstepGate[bytes] = LockstepGate()
        self.voltage_pub = self.create_publisher(JointState, "motor_voltage", DATA_QOS)
        # every computed answer written serialized (a lockstep repeat re-sends it as it is)
        self._voltage_writer = JointStateWriter(WHEEL_JOINTS, (False, False, True))
        reject = self.guard.reject
        self.create_subscription(JointState, "wheel_speed_ref",
                                 light(JointState, "wheel_speed_ref", self._on_reference, reject,
                                       rclpy_stamp=False), DATA_QOS, raw=True)
        self.create_subscription(JointState, "joint_states",
                                 light(JointState, "joint_states", self._on_joints, reject,
                                       rclpy_stamp=False), DATA_QOS, raw=True)
        self.watchdog_timer = None
        if not s.lockstep:  # in lockstep time waits for us: nothing can go stale
            self.watchdog_timer = self.create_timer(0.5 * s.checks.input_timeout,
                                                    self._watchdog)
        self.health = Diagnostics(self, "wheel speed control", self._health, 1.0 / s.pid.period,
                                  rate_name="motor_voltage")

    def _reconfigure(self, s: SimpleNamespace) -> None:
        self.pid.configure(s.pid, s.pid.output_limit(robot_of(s).motor.supply_voltage))
        self.pid.speed_bound = wheel_speed_bound(robot_of(s))
        self.voltage_bound = min(self.pid.right.limit, voltage_bound(robot_of(s)))
        for watch in (self.reference_watch, self.measured_watch):
            watch.timeout_ns = round(s.checks.input_timeout * 1e9)
        if self.watchdog_timer is not None:  # checks at half the (new) timeout
            self.destroy_timer(self.watchdog_timer)
            self.watchdog_timer = self.create_timer(0.5 * s.checks.input_timeout, self._watchdog)
        self.health.rate.configured = 1.0 / s.pid.period

    def _health(self, now_ns: int) -> tuple[list[Problem | None], dict[str, object]]:
        problems: list[Problem | None] = [self.commands.problem()]
        if self.params.settings.lockstep:
            if not self.health.achieved:
                problems.append(Problem(ERROR, "lockstep: no step answered"))
            if self.period_mismatch_ns is not None:
                problems.append(Problem(ERROR, f"period is not the lockstep step "
                                               f"({self.period_mismatch_ns * 1e-6:g} ms)"))
        else:
            problems += [watchdog_problem("wheel_speed_ref", self.reference_watch, now_ns, ERROR,
                                          "0 V"),
                         watchdog_problem("joint_states", self.measured_watch, now_ns, ERROR,
                                          "0 V")]
            if not any(problems):
                problems.append(self.health.rate_check())
        stale = not self.params.settings.lockstep and (
            self.reference_watch.stale(now_ns) or self.measured_watch.stale(now_ns))
        values = {"watchdog active (0 V)": stale, "saturated samples": self.saturated_count,
                  "stale samples": self.stale_count, "released": self.released,
                  "resets": self.resets, "refused commands": self.commands.refused,
                  **dropped_values(self.guard)}
        return problems, values

    def reset(self, why: str) -> None:
        """Time went back (a restarted simulation or clock, a replayed bag): 0 V, and nothing
        kept from the old time (PID memory, measurement, lockstep answer) is used again."""
        self.resets += 1
        self.measured = None
        self._computed_ns = None
        self.gate.reset()
        self.reference_watch.reset()
        self.measured_watch.reset()
        if self.params.settings.lockstep:  # the plant waits for the answer to its new step
            self.pid.reset()
            self.get_logger().warn(f"{why}: PID reset")
        else:
            self._stop(self.get_clock().now().to_msg(), why)

    def _check_clock(self, now: int | None = None) -> None:
        """Reset when the node's clock (``now``, read here if not given) went back."""
        if now is None:
            now = node_time_ns(self)
        if self.clock_watch.went_back(now):
            self.reset(f"the clock went back to {now * 1e-9:.3f} s")

    # Data flow --------------------------------------------------------------------------------

    def _valid(self, topic: str, msg: JointState) -> tuple[float, float] | None:
        now = self._checked_ns = node_time_ns(self)  # the clock while this input is handled
        self._check_clock(now)
        bound = self.pid.speed_bound  # wheel_speed_bound of the current robot parameters
        values, problem = wheel_values(msg.name, msg.velocity, "velocity", bound, "rad/s")
        if topic == "joint_states" and problem is None:  # diff_drive's odometry uses positions
            problem = position_problem(msg.name, msg.position)  # joint_state_problem's other half
        stamp = stamp_problem(to_ns(msg.header.stamp), now,
                              self.params.settings.checks.stamp_tolerance)
        return values if self.guard.accept(topic, problem, stamp) else None

    def _on_reference(self, msg: JointState) -> None:
        if is_release(msg):  # its sender let go of the wheels: 0 V now
            self.released += 1
            self.get_logger().info("wheel_speed_ref let go of the wheels: 0 V until the next "
                                   "reference", throttle_duration_sec=2.0)
            self.pid.reset()
            # lockstep: the answer to its step; real time: stamped now (whatever its stamp says,
            # the 0 V is to be trusted)
            stamp = (as_time(msg.header.stamp) if self.params.settings.lockstep
                     else self.get_clock().now().to_msg())
            self.voltage_pub.publish(wheel_msg(stamp, effort=(0.0, 0.0)))
            return
        reference = self._valid("wheel_speed_ref", msg)
        if reference is None:
            return
        stamp = to_ns(msg.header.stamp)
        s = self.params.settings
        if s.lockstep:
            self._lockstep(0, stamp, reference)
            return
        now = arrival_ns(self, self._checked_ns)
        self.reference_watch.feed(now)
        if self.measured is None or not due_realtime(stamp, self._computed_ns,
                                                     round(s.pid.period * 1e9)):
            return
        self._computed_ns = stamp
        if self.measured_watch.stale(now):
            self._stop(as_time(msg.header.stamp), "joint_states is stale")
            return
        self._send(msg.header.stamp.sec, msg.header.stamp.nanosec, reference, self.measured)

    def _on_joints(self, msg: JointState) -> None:
        names = msg.name
        if LEFT_JOINT not in names and RIGHT_JOINT not in names:
            return  # joint_states may carry other joints; ours are not in this one
        measured = self._valid("joint_states", msg)
        if measured is None:
            return
        self.measured = measured
        self.measured_watch.feed(arrival_ns(self, self._checked_ns))
        if self.params.settings.lockstep:
            self._lockstep(1, to_ns(msg.header.stamp), measured)

    def _watchdog(self) -> None:
        """No reference for ``input_timeout``: 0 V and a reset PID until one returns."""
        self._check_clock()
        now = self.get_clock().now()
        if self.reference_watch.last_ns is None or not self.reference_watch.stale(
                arrival_ns(self)):
            return
        self._stop(now.to_msg(), "wheel_speed_ref is stale")

    def _stop(self, stamp, why: str) -> None:
        self.stale_count += 1
        self.get_logger().warn(f"{why}: 0 V and PID reset until it returns",
                               throttle_duration_sec=2.0)
        self.pid.reset()
        self.voltage_pub.publish(wheel_msg(stamp, effort=(0.0, 0.0)))

    def _lockstep(self, slot: int, stamp: int, values: tuple[float, float]) -> None:
        if self.gate.went_back(stamp):
            self.reset(f"lockstep time went back to {stamp * 1e-9:.3f} s")
        verdict, reference, measured = self.gate.offer(slot, stamp, values)
        if verdict == "repeat":
            self.voltage_pub.publish(self.gate.answer)
        elif verdict == "compute":
            previous = self.gate.answered_stamp
            if previous is not None and stamp > previous:
                self._check_step(stamp - previous)
            self.gate.answered(stamp, self._send(*divmod(stamp, 1_000_000_000), reference,
                                                 measured))

    def _check_step(self, step_ns: int) -> None:
        """Lockstep runs eq. 15 once per step: ``period`` must be that step, or Ki T and Kd / T
        use the wrong T (bringup checks it up front; a hand-started graph is checked here)."""
        period_ns = round(self.params.settings.pid.period * 1e9)
        if step_ns == period_ns:
            self.period_mismatch_ns = None
            return
        self.period_mismatch_ns = step_ns
        self.get_logger().error(
            f"lockstep steps are {step_ns * 1e-6:g} ms apart but period is "
            f"{period_ns * 1e-6:g} ms: set period to 1 / sim_plant's publish_rate",
            throttle_duration_sec=5.0)

    def _send(self, sec: int, nanosec: int, reference: tuple[float, float],
              measured: tuple[float, float]) -> bytes:
        """eq. 15's voltages out on motor_voltage (serialized), stamped (``sec``,
        ``nanosec``); what was sent, for re-sends."""
        try:
            u_r, u_l = self.pid.update(*reference, *measured)  # eq. 15 per wheel
        except ValueError as exc:  # inputs are checked on arrival: this is the second line
            u_r = u_l = math.nan
            self.get_logger().error(f"PID: {exc}")
        if not self.commands.allows((u_r, u_l), self.voltage_bound):
            self.pid.reset()
            u_r = u_l = 0.0
        self.health.rate.count += 1
        if self.pid.right.saturated or self.pid.left.saturated:
            self.saturated_count += 1
        data = self._voltage_writer.pack(sec, nanosec, (u_l, u_r))  # left joint first
        self.voltage_pub.publish(data)
        return data

    def halt(self) -> None:
        """Leave the motors at 0 V (deactivate, shutdown)."""
        self.pid.reset()
        self.voltage_pub.publish(wheel_msg(self.get_clock().now().to_msg(), effort=(0.0, 0.0)))

    shutdown = halt


ManagedPidController = managed(PidController)


def main(args: list[str] | None = None) -> int:
    return run_node(PidController, args)


def main_managed(args: list[str] | None = None) -> int:
    return run_node(ManagedPidController, args)


if __name__ == "__main__":
    raise SystemExit(as_process(main))
