"""Velocity commands -> wheel-speed references for a differential-drive base (no ROS).

The limits have ``diff_drive_controller``'s (ros2_controllers, Jazzy) meaning, per axis
(``linear.x``, ``angular.z``): a velocity range, an acceleration limit for speeding up (|v|
growing) and one for slowing down, and a jerk limit. Unlike its ``speed_limiter`` they hold on
every step, always: the acceleration is never larger than its limit, and the jerk (the change
of the acceleration between two steps, over the step) never larger than its limit, because
the limiter keeps the acceleration it sent and brakes it early enough (a discrete jerk-limited
approach: it reaches the target with zero acceleration, without overshoot). A command on the
other side of zero is approached through zero (slowing down, then speeding up).

The motors' wheel-speed limit comes on top. A command whose wheel speeds (eq. 1-2) exceed it
is scaled first, speed and turn rate together, so the curvature v / omega is kept (the same
for the velocity ranges), and the axes head for that. Only when the axes, moving
independently, would still pass the wheel limit on the way (a transient between two turns),
the output itself is scaled down to it, curvature kept, and the axes go on from there: that
step alone may then be sharper than the acceleration and jerk limits (counted in
``clamped``). A command within the wheel limit reached from rest (each axis moving one way,
without overshoot) never passes it.

A value of 0 for an acceleration or jerk limit switches it off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from wmr_control.base.spec import ParameterError, ParamGroup, non_negative, param, positive
from wmr_control.base.wheels import wheel_speeds

_SRC = "design value for the 80 kg AGV (diff_drive_controller: no limit by default)"


@dataclass(frozen=True)
class LinearLimits(ParamGroup):
    """``linear.x.*`` limits of the base (diff_drive_controller's names)."""

    prefix = "linear.x"

    max_velocity: float = positive(0.8, "m/s", "largest forward speed",
                                   "below the 0.88 m/s no-load top speed", minimum=1e-3,
                                   maximum=100.0, bounds="1 mm/s to 100 m/s")
    min_velocity: float = param(-0.8, "m/s", "largest reverse speed (negative)",
                                "as max_velocity, backwards", minimum=-100.0, maximum=0.0,
                                bounds="-100 m/s to 0: standing still is always allowed (the "
                                "timeout stops the base)")
    max_acceleration: float = non_negative(1.0, "m/s^2", "largest acceleration while speeding "
                                           "up (0: no limit)", _SRC, maximum=1e3,
                                           bounds="at most 1000 m/s^2")
    max_deceleration: float = non_negative(1.0, "m/s^2", "largest deceleration while slowing "
                                           "down (0: no limit)", _SRC, maximum=1e3,
                                           bounds="at most 1000 m/s^2")
    max_jerk: float = non_negative(5.0, "m/s^3", "largest change of the acceleration "
                                   "(0: no limit)", _SRC, maximum=1e5,
                                   bounds="at most 1e5 m/s^3")


@dataclass(frozen=True)
class AngularLimits(ParamGroup):
    """``angular.z.*`` limits of the base (diff_drive_controller's names)."""

    prefix = "angular.z"

    max_velocity: float = positive(3.0, "rad/s", "largest turn rate to the left",
                                   "below the wheel limit: 2 r 8 rad/s / b = 3.2 rad/s",
                                   minimum=1e-3, maximum=1e3, bounds="1 mrad/s to 1000 rad/s")
    min_velocity: float = param(-3.0, "rad/s", "largest turn rate to the right (negative)",
                                "as max_velocity, clockwise", minimum=-1e3, maximum=0.0,
                                bounds="-1000 rad/s to 0: standing still is always allowed")
    max_acceleration: float = non_negative(4.0, "rad/s^2", "largest angular acceleration while "
                                           "turning faster (0: no limit)", _SRC, maximum=1e4,
                                           bounds="at most 1e4 rad/s^2")
    max_deceleration: float = non_negative(4.0, "rad/s^2", "largest angular deceleration while "
                                           "turning slower (0: no limit)", _SRC, maximum=1e4,
                                           bounds="at most 1e4 rad/s^2")
    max_jerk: float = non_negative(20.0, "rad/s^3", "largest change of the angular "
                                   "acceleration (0: no limit)", _SRC, maximum=1e6,
                                   bounds="at most 1e6 rad/s^3")


@dataclass(frozen=True)
class BaseParams(ParamGroup):
    """The ``diff_drive`` node's own settings."""

    prefix = ""

    rate: float = positive(200.0, "Hz", "largest rate of wheel_speed_ref (one per joint_states "
                           "sample at most)", "as pid.period = 5 ms", minimum=1.0, maximum=1e4,
                           bounds="1 Hz to 10 kHz")
    cmd_vel_timeout: float = positive(0.5, "s", "no fresh cmd_vel for this long: slow down to "
                                      "zero within the limits; also the oldest stamp accepted",
                                      "diff_drive_controller's default", minimum=1e-3,
                                      maximum=3600.0, bounds="1 ms to 1 h")
    wheel_speed_limit: float = positive(8.0, "rad/s", "largest |wheel-speed reference| "
                                        "(both axes are scaled to keep the curvature)",
                                        "as fbl wheel_speed_limit", minimum=1e-3, maximum=1e4,
                                        bounds="1 mrad/s to 1e4 rad/s")


def _limit(value: float) -> float:
    return value if value > 0 else math.inf


class AxisLimiter:
    """One axis: velocity ``v`` and the acceleration ``a`` of the last step."""

    def __init__(self, limits: LinearLimits | AngularLimits) -> None:
        self.limits = limits
        self.v = 0.0
        self.a = 0.0

    def reset(self, v: float = 0.0) -> None:
        self.v, self.a = v, 0.0

    def accel_bounds(self, v: float) -> tuple[float, float]:
        """(lowest, highest) acceleration at speed ``v``: speeding up away from zero uses
        ``max_acceleration``, slowing down towards it ``max_deceleration``."""
        acc, dec = _limit(self.limits.max_acceleration), _limit(self.limits.max_deceleration)
        if v > 0:
            return -dec, acc
        if v < 0:
            return -acc, dec
        return -acc, acc

    def step(self, target: float, dt: float) -> float:
        """The velocity after one step of ``dt`` [s] towards ``target`` (inside the range)."""
        v, a0 = self.v, self.a
        if v * target < 0:
            target = 0.0  # through zero: slow down first
        e = target - v
        jerk = _limit(self.limits.max_jerk)
        wanted = e / dt
        if math.isfinite(jerk) and e != 0.0:
            wanted = math.copysign(_braking(abs(e) / dt, jerk * dt), e)
        lo, hi = self.accel_bounds(v)
        if math.isfinite(jerk):
            jlo, jhi = a0 - jerk * dt, a0 + jerk * dt
            # the jerk limit wins when the acceleration is outside the new bounds (their side
            # changed at v = 0): it is brought back at the jerk limit
            lo, hi = (max(lo, jlo), min(hi, jhi)) if max(lo, jlo) <= min(hi, jhi) else (
                (jlo, jlo) if jlo > hi else (jhi, jhi))
        a = min(max(wanted, lo), hi)
        if (target - v) * (target - v - a * dt) < 0 and lo <= e / dt <= hi:
            a = e / dt  # land on the target rather than overshoot it
        new = v + a * dt
        if v != 0.0 and new * v < 0:
            new = 0.0  # never through zero within one step
        self.set(new, dt)
        return new

    def set(self, v: float, dt: float) -> None:
        """Make ``v`` the velocity sent after a step of ``dt`` (its acceleration kept)."""
        self.a = (v - self.v) / dt
        self.v = v



def _braking(rest: float, step: float) -> float:
    """The largest acceleration from which steps decreasing by ``step`` (the jerk limit times
    the step) cover exactly ``rest`` (velocity to go / step) and end at zero acceleration: n
    steps ``a, a - step, ..., a - (n - 1) step`` with the last one in (0, step] cover
    ``n a - step n (n - 1) / 2``, which tiles (0, inf) as n grows."""
    n = max(1, math.ceil(0.5 * (math.sqrt(1.0 + 8.0 * rest / step) - 1.0) - 1e-12))
    return (rest + step * n * (n - 1) / 2) / n



@dataclass(frozen=True)
class Limited:
    """One step's output: the body velocity sent, its wheel speeds, and whether a limit
    (velocity range or wheel speed) changed the command's target."""

    v: float
    omega: float
    omega_r: float
    omega_l: float
    limited: bool
    clamped: bool = False  # the output itself was scaled to the wheel limit


class TwistLimiter:
    """Both axes plus the wheel-speed limit (eq. 1-2)."""

    def __init__(self, linear: LinearLimits, angular: AngularLimits, wheel_radius: float,
                 track_width: float, wheel_speed_limit: float) -> None:
        self.linear = AxisLimiter(linear)
        self.angular = AxisLimiter(angular)
        self.configure(linear, angular, wheel_radius, track_width, wheel_speed_limit)

    def configure(self, linear: LinearLimits, angular: AngularLimits, wheel_radius: float,
                  track_width: float, wheel_speed_limit: float) -> None:
        if not (wheel_radius > 0 and track_width > 0 and wheel_speed_limit > 0):
            raise ParameterError("wheel radius, track width and wheel-speed limit must be > 0")
        self.linear.limits, self.angular.limits = linear, angular
        self.r, self.b, self.wheel_limit = wheel_radius, track_width, wheel_speed_limit
        self.clamped = getattr(self, "clamped", 0)  # steps the wheel limit scaled on top

    def reset(self) -> None:
        self.linear.reset()
        self.angular.reset()

    def _wheel_max(self, v: float, omega: float) -> float:
        return (abs(v) + 0.5 * self.b * abs(omega)) / self.r

    def target(self, v: float, omega: float) -> tuple[float, float, bool]:
        """The command scaled into the velocity ranges and the wheel limit, curvature kept."""
        scale = 1.0
        for value, limits in ((v, self.linear.limits), (omega, self.angular.limits)):
            if value > limits.max_velocity:
                scale = min(scale, limits.max_velocity / value)
            elif value < limits.min_velocity:
                scale = min(scale, limits.min_velocity / value)
        peak = self._wheel_max(v, omega)
        if peak > self.wheel_limit:
            scale = min(scale, self.wheel_limit / peak)
        return v * scale, omega * scale, scale < 1.0

    def step(self, v: float, omega: float, dt: float) -> Limited:
        """One step of ``dt`` [s] towards the command (v [m/s], omega [rad/s])."""
        if not dt > 0:
            raise ValueError(f"step must be positive, got {dt}")
        tv, tw, limited = self.target(v, omega)
        v1, w1 = self.linear.step(tv, dt), self.angular.step(tw, dt)
        peak = self._wheel_max(v1, w1)
        clamped = peak > self.wheel_limit * (1 + 1e-12)  # not float rounding on the boundary
        if clamped:
            # the motors' limit on top: both axes scaled, the curvature kept; the axes go on
            # from what was sent
            scale = self.wheel_limit / peak
            v1, w1 = v1 * scale, w1 * scale
            self.linear.set(v1, dt)
            self.angular.set(w1, dt)
            limited = True
            self.clamped += 1
        omega_r, omega_l = wheel_speeds(self.r, self.b, v1, w1)
        return Limited(v1, w1, omega_r, omega_l, limited, clamped)
