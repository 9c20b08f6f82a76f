"""Checks on what arrives from outside (no ROS): each returns the reason a sample is refused,
or None, so a node can drop it with a warning that says why; and a watchdog for stale inputs.

A controller that drives motors never turns a bad message into a bad command: NaN or
infinite values, wrong array lengths, missing joints, stamps from the future or long past and
wrong frames are all refused before anything is computed from them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from wmr_control.base.spec import ParamGroup, non_negative, positive
from wmr_control.base.wheels import LEFT_JOINT, RIGHT_JOINT, WheelPair, wheel_pair
from wmr_control.model.robot import RobotParams
from wmr_control.paths.reference import MAX_EXTENT


@dataclass(frozen=True)
class InputChecks(ParamGroup):
    """How old or new an input may be, and how long it stays fresh (per node)."""

    prefix = ""

    input_timeout: float = positive(0.25, "s", "an input older than this is stale: the node "
                                    "commands zero until fresh data returns",
                                    "like diff_drive_controller's cmd_vel_timeout (0.5 s), "
                                    "shorter for a 200 Hz loop", minimum=1e-3, maximum=10.0,
                                    bounds="1 ms (the watchdog timer runs at half of it) to 10 s "
                                    "(longer holds a motor command too long)")
    stamp_tolerance: float = non_negative(1.0, "s", "refuse messages stamped more than this "
                                          "ahead of or behind the node's clock (0: no check)",
                                          "design value", maximum=3600.0,
                                          bounds="at most 1 h")




# Physical bounds of the inputs: a value beyond one is refused like a NaN (it is no reading of
# a real wheel, and the arithmetic on it could overflow into NaN or full-scale volts).
SPEED_BOUND_FACTOR = 10.0  # times the motor's no-load wheel speed at the supply
WHEEL_ANGLE_BOUND = 1e9  # rad: 16 years at 2 rad/s; beyond it a double resolves < 1e-7 rad


def wheel_speed_bound(robot: RobotParams) -> float:
    """|omega| [rad/s] no wheel of ``robot`` reaches: ``SPEED_BOUND_FACTOR`` times the no-load
    speed at the supply without friction, ``U / (K_e N)`` (eq. 5-6 in steady state; 88 rad/s
    for the default robot, ten times its top speed)."""
    m = robot.motor
    return SPEED_BOUND_FACTOR * m.supply_voltage / (m.back_emf_constant * m.gear_ratio)


def voltage_bound(robot: RobotParams) -> float:
    """|u| [V] beyond which no command is meant: the supply (the PID clamps to it, eq. 15)."""
    return robot.motor.supply_voltage * (1.0 + 1e-9)




def all_finite(*values: float) -> bool:
    """``base.numerics.finite`` without its generator (the checks of every lockstep step)."""
    return all(map(math.isfinite, values))


def wheel_values(names: Sequence[str], values: Sequence[float], field: str,
                 bound: float = math.inf, unit: str = "") -> tuple[WheelPair | None, str | None]:
    """``base.wheels.wheel_pair``, the graph's own messages first: the two wheels named, each
    once, two finite values within ``bound`` give their pair at once; anything else is
    decided (and its problem worded) by ``wheel_pair`` itself."""
    if len(names) == 2 and len(values) == 2:
        first, second = names
        if first == LEFT_JOINT and second == RIGHT_JOINT:
            left, right = values
        elif first == RIGHT_JOINT and second == LEFT_JOINT:
            right, left = values
        else:
            return wheel_pair(names, values, field, bound, unit)
        if (math.isfinite(right) and math.isfinite(left) and abs(right) <= bound
                and abs(left) <= bound):
            return WheelPair(float(right), float(left)), None
    return wheel_pair(names, values, field, bound, unit)


def position_problem(names: Sequence[str], position: Sequence[float]) -> str | None:
    """Why a wheel JointState's positions cannot be used (non-finite, or beyond
    :data:`WHEEL_ANGLE_BOUND`), or None (also when it has none)."""
    if not len(position):
        return None
    _, problem = wheel_values(names, position, "position", WHEEL_ANGLE_BOUND, "rad")
    return problem


def joint_state_problem(names: Sequence[str], position: Sequence[float],
                        velocity: Sequence[float], speed_bound: float) -> str | None:
    """Why a wheel JointState cannot be used (its velocity, and its position when it has one:
    non-finite, or beyond :data:`WHEEL_ANGLE_BOUND` / ``speed_bound``, see
    :func:`wheel_speed_bound`), or None."""
    problem = position_problem(names, position)
    if problem:
        return problem
    _, problem = wheel_values(names, velocity, "velocity", speed_bound, "rad/s")
    return problem


def stamp_problem(stamp_ns: int, now_ns: int, tolerance_s: float) -> str | None:
    """Why a stamp is refused (too far in the future or past), or None."""
    if tolerance_s <= 0:
        return None
    skew = (stamp_ns - now_ns) * 1e-9
    if skew > tolerance_s:
        return f"stamp is {skew:.3g} s in the future"
    if -skew > tolerance_s:
        return f"stamp is {-skew:.3g} s old"
    return None


def pose_problem(x: float, y: float, qx: float, qy: float, qz: float, qw: float) -> str | None:
    """Why a planar pose (position, orientation quaternion) cannot be used, or None."""
    if not all_finite(x, y, qx, qy, qz, qw):
        return "pose is not finite"
    if not (abs(x) <= MAX_EXTENT and abs(y) <= MAX_EXTENT):
        return f"position ({x:.3g}, {y:.3g}) is beyond the waypoint bound +-{MAX_EXTENT:g} m"
    if abs(qx * qx + qy * qy + qz * qz + qw * qw - 1.0) > 1e-3:
        return "orientation is not a unit quaternion"
    return None


def command_problem(values: Sequence[float], bound: float) -> str | None:
    """Why a command about to go out (volts, wheel speeds, a twist) must not: not finite or
    beyond ``bound``; the last line before a motor, whatever went wrong upstream."""
    if not all_finite(*values):
        return f"non-finite command {tuple(values)}"
    if values and max(map(abs, values)) > bound:  # finite values: any beyond the bound
        return f"command {tuple(round(v, 6) for v in values)} beyond +-{bound:.6g}"
    return None


def frame_problem(frame_id: str, expected: str) -> str | None:
    if frame_id != expected:
        return f"frame '{frame_id}' is not '{expected}'"
    return None


class Watchdog:
    """Remembers when an input last *arrived*; ``stale(now)`` once it is older than the timeout.

    Times are integers in nanoseconds of the clock arrivals are measured on (a steady clock in
    real time, simulated time otherwise), never message stamps: no stamp can keep an old input
    alive. A clock that went back before the last arrival also counts as stale.
    """

    def __init__(self, timeout_s: float) -> None:
        self.timeout_ns = round(timeout_s * 1e9)
        self.last_ns: int | None = None

    def feed(self, now_ns: int) -> None:
        self.last_ns = now_ns

    def reset(self) -> None:
        """Forget the last arrival (nothing has arrived since)."""
        self.last_ns = None

    def stale(self, now_ns: int) -> bool:
        return (self.last_ns is None or now_ns - self.last_ns > self.timeout_ns
                or now_ns < self.last_ns)


class ClockWatch:
    """Notices a clock going backwards (a restarted ``/clock``, a replayed bag, a stepped system
    clock): ``went_back(now)`` is True once for each reading earlier than the latest one by
    more than ``slack_ns``, and the clock is followed from there on."""

    def __init__(self, slack_ns: int = 0) -> None:
        self.slack_ns = slack_ns
        self.latest_ns: int | None = None

    def went_back(self, now_ns: int) -> bool:
        back = self.latest_ns is not None and now_ns < self.latest_ns - self.slack_ns
        if back or self.latest_ns is None or now_ns > self.latest_ns:
            self.latest_ns = now_ns
        return back
