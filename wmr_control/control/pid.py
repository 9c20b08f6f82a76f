"""Inner loop: velocity-form discrete PID per wheel (eq. 15).

Gains are given in continuous form (``kp`` [V s/rad], ``ki`` [V/rad], ``kd`` [V s^2/rad]) so
they do not change meaning with the sample time ``T``; eq. 15's discrete gains are
``Kp_u = kp``, ``Ki_u = ki T`` (= Kp T / T_i) and ``Kd_u = kd / T`` (= Kp T_d / T), as
docs/errata.md asks to state. The output ``u(k) = u(k-1) + du(k)`` is clamped to the supply
voltage and the clamped value is kept as ``u(k-1)``, which makes the velocity form free of
wind-up.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from wmr_control.base.jit import kernel
from wmr_control.base.spec import ParameterError, ParamGroup, non_negative, positive
from wmr_control.base.wheels import WheelPair
from wmr_control.model.robot import RobotParams


@dataclass(frozen=True)
class PidParams(ParamGroup):
    """Wheel-speed PID gains (the same for both wheels)."""

    prefix = "pid"

    kp: float = non_negative(12.0, "V*s/rad", "proportional gain on the wheel-speed error",
                             "design value: about 100 rad/s wheel-speed crossover",
                             maximum=1e4, bounds="at most 1e4 V s/rad, and a stable wheel-speed "
                             "loop for the robot (checked: below 43.3 for the default one)")
    ki: float = non_negative(500.0, "V/rad", "integral gain (eq. 15: Ki_u = ki * period)",
                             "design value: PI zero ki/kp = 42 rad/s, at the mechanical pole",
                             maximum=1e6, bounds="at most 1e6 V/rad, and a stable wheel-speed loop "
                             "(checked)")
    kd: float = non_negative(0.0, "V*s^2/rad", "derivative gain (eq. 15: Kd_u = kd / period)",
                             "not needed for a first-order wheel-speed plant", maximum=100.0,
                             bounds="at most 100 V s^2/rad, and a stable wheel-speed loop "
                             "(checked)")
    period: float = positive(0.005, "s", "inner-loop sample time T", "design value: 200 Hz",
                             minimum=1e-4, maximum=1.0,
                             bounds="10 kHz (as fbl.rate and sim_plant's publish_rate) to 1 Hz")
    voltage_limit: float = non_negative(0.0, "V", "output clamp; 0 = motor.supply_voltage",
                                        "ERRATA eq. 15: clamp to the supply", maximum=1e4,
                                        bounds="at most motor.supply_voltage (checked by "
                                        "check_inner_loop)")

    def check_against(self, robot: RobotParams) -> None:
        """Cross-check with the robot: ``voltage_limit`` may not exceed the supply (the drive
        cannot give more; a larger clamp would promise what never happens), and the gains must
        keep the wheel-speed loop stable at ``period`` (:meth:`pole_radius` below 1 for both of
        the robot's wheel modes; the default's is 0.85): an unstable inner loop chatters
        between the voltage limits, whatever the outer loop asks."""
        motor = robot.motor
        if self.voltage_limit > motor.supply_voltage:
            raise ParameterError(
                f"{self.key('voltage_limit')} ({self.voltage_limit:g} V) must not exceed "
                f"{motor.key('supply_voltage')} ({motor.supply_voltage:g} V); 0 means the supply")
        for mode, a, b in robot.wheel_modes():
            radius = self.pole_radius(a, b)
            if radius < 1.0:
                continue
            gains = (f"{self.key('kp')} = {self.kp:g}, {self.key('ki')} = {self.ki:g} and "
                     f"{self.key('kd')} = {self.kd:g} at {self.key('period')} = {self.period:g} s")
            kp = self.largest_stable_kp(a, b)
            hint = (f"with these ki and kd, kp must stay below {kp:.3g} V s/rad" if kp
                    else "no kp makes it stable with these ki and kd: lower them")
            raise ParameterError(
                f"{gains} make the wheel-speed loop unstable for this robot ({mode}: a "
                f"discrete pole at |z| = {radius:.3g} >= 1); {hint}")

    def pole_radius(self, a: float, b: float) -> float:
        """The largest |pole| of eq. 15 closed around the mode ``d omega / dt = -a omega + b u``
        sampled at ``period`` (zero-order hold): the roots of ``(z - phi)(z^2 - z) +
        gamma (q0 z^2 - q1 z + q2)``, ``phi = exp(-a T)``, ``gamma = b (1 - phi) / a``."""
        return _pole_radius(self.kp, self.ki, self.kd, self.period, a, b)

    def largest_stable_kp(self, a: float, b: float) -> float:
        """The largest kp up to this one (to 0.1 %) that keeps this ki and kd stable around
        the mode ``(a, b)``; 0 if none does."""
        lo, hi = 0.0, self.kp
        if _pole_radius(lo, self.ki, self.kd, self.period, a, b) >= 1.0:
            return 0.0
        while hi - lo > 1e-3 * hi:
            mid = (lo + hi) / 2
            lo, hi = ((mid, hi) if _pole_radius(mid, self.ki, self.kd, self.period, a, b) < 1.0
                      else (lo, mid))
        return lo

    def output_limit(self, supply_voltage: float) -> float:
        """The clamp actually used: ``voltage_limit``, never above the supply."""
        return min(self.voltage_limit, supply_voltage) if self.voltage_limit else supply_voltage


@functools.lru_cache(maxsize=4096)  # a sweep's runs ask again and again for the same gains
def _pole_radius(kp: float, ki: float, kd: float, period: float, a: float, b: float) -> float:
    phi = math.exp(-a * period)
    gamma = b * (1.0 - phi) / a
    q0, q1, q2 = kp + ki * period + kd / period, kp + 2 * kd / period, kd / period  # eq. 15
    polynomial = [1.0, -1.0 - phi + gamma * q0, phi - gamma * q1, gamma * q2]
    if ki == 0.0:  # q0 - q1 + q2 = 0: the pole at z = 1 of the velocity form cancels (a P or PD)
        polynomial = np.polydiv(polynomial, [1.0, -1.0])[0]
    return float(np.max(np.abs(np.roots(polynomial))))


def check_inner_loop(settings: Any) -> None:
    """``ParamBinding`` check for a node holding ``settings.pid`` (PidParams),
    ``settings.chassis`` and ``settings.motor``: ParameterError if the clamp exceeds the supply
    or the gains make the wheel-speed loop unstable (:meth:`PidParams.check_against`)."""
    settings.pid.check_against(RobotParams(settings.chassis, settings.motor))


def check_lockstep_period(period: float, publish_rate: float) -> None:
    """In lockstep the PID runs once per ``joint_states`` sample, i.e. every
    ``1 / publish_rate`` of ``sim_plant``, whatever its ``period``; eq. 15's ``Ki_u = ki T``
    and ``Kd_u = kd / T`` use ``period``, so the two must agree (``period * publish_rate =
    1``): ParameterError naming both otherwise."""
    if abs(period * publish_rate - 1.0) > 1e-9:
        raise ParameterError(
            f"in lockstep pid_controller runs once per joint_states sample: its period "
            f"({period:g} s) must be 1 / sim_plant's publish_rate ({publish_rate:g} Hz -> "
            f"{1.0 / publish_rate:g} s), or eq. 15's Ki*T and Kd/T use the wrong T (set "
            "pid.period, which sets both, or both parameters alike)")


@kernel("(f8, f8, f8, f8, f8, f8, f8, f8)")
def pid_step(q0: float, q1: float, q2: float, limit: float, e1: float, e2: float, u: float,
             error: float) -> tuple[float, float, float]:
    """Eq. 15 in velocity form, one sample: ``(u(k), e(k), e(k-1))`` from the held output
    ``u = u(k-1)``, the past errors ``e1 = e(k-1)``, ``e2 = e(k-2)`` and ``error = e(k)``; the
    output clamped to ``[-limit, limit]`` (the clamped value is what is held: no wind-up)."""
    du = q0 * error - q1 * e1 + q2 * e2  # eq. 15
    return min(max(u + du, -limit), limit), error, e1


class VelocityPid:
    """One channel of eq. 15 with output clamping to ``[-limit, limit]``."""

    def __init__(self, kp: float, ki: float, kd: float, period: float, limit: float) -> None:
        self.configure(kp, ki, kd, period, limit)
        self.reset()

    def configure(self, kp: float, ki: float, kd: float, period: float, limit: float) -> None:
        """Set gains (continuous form) and the output limit; the state is kept, with the held
        output ``u(k-1)`` clamped to a lowered limit at once (the next ``u(k)`` builds on it)."""
        self.q0 = kp + ki * period + kd / period  # Kp_u + Ki_u + Kd_u
        self.q1 = kp + 2 * kd / period  # Kp_u + 2 Kd_u
        self.q2 = kd / period  # Kd_u
        self.limit = float(limit)
        if hasattr(self, "u"):
            self.u = min(max(self.u, -limit), limit)

    def reset(self, output: float = 0.0) -> None:
        self.e1 = 0.0  # e(k-1)
        self.e2 = 0.0  # e(k-2)
        self.u = float(output)  # u(k-1), already clamped

    MAX_ERROR = 1e100  # |e| beyond which q e could overflow (q <= 1e7 within PidParams' bounds)

    def update(self, error: float) -> float:
        """One sample: the error ``e(k)`` in, the clamped ``u(k)`` out. ValueError for an error
        that is not finite or beyond ``MAX_ERROR`` (eq. 15's sums then stay finite: no
        overflow into an infinite du, clamped to full scale, or inf - inf = NaN)."""
        if not abs(error) <= self.MAX_ERROR:
            raise ValueError(f"PID error must be finite and at most {self.MAX_ERROR:g}, "
                             f"got {error}")
        self.u, self.e1, self.e2 = pid_step(self.q0, self.q1, self.q2, self.limit, self.e1,
                                            self.e2, self.u, float(error))
        return self.u

    @property
    def saturated(self) -> bool:
        return abs(self.u) >= self.limit


class WheelSpeedPid:
    """The pair of eq. 15 channels: wheel-speed references and speeds in, voltages out."""

    def __init__(self, params: PidParams, voltage_limit: float,
                 speed_bound: float = math.inf) -> None:
        self.params = params
        self.speed_bound = speed_bound  # |omega| no wheel reaches (validation.wheel_speed_bound)
        self.right = VelocityPid(params.kp, params.ki, params.kd, params.period, voltage_limit)
        self.left = VelocityPid(params.kp, params.ki, params.kd, params.period, voltage_limit)

    def configure(self, params: PidParams, voltage_limit: float) -> None:
        self.params = params
        for ch in (self.right, self.left):
            ch.configure(params.kp, params.ki, params.kd, params.period, voltage_limit)

    def reset(self) -> None:
        self.right.reset()
        self.left.reset()

    def update(self, omega_r_ref: float, omega_l_ref: float, omega_r: float,
               omega_l: float) -> WheelPair:
        """``e_w = omega_ref - omega`` per wheel (Section III-C) -> ``(u_r, u_l)`` [V].
        ValueError (nothing updated) for a speed beyond ``speed_bound`` or not finite."""
        for value in (omega_r_ref, omega_l_ref, omega_r, omega_l):
            if not abs(value) <= self.speed_bound:
                raise ValueError(f"wheel speed {value} beyond the bound +-{self.speed_bound:g} "
                                 "rad/s (or not finite)")
        e_r, e_l = omega_r_ref - omega_r, omega_l_ref - omega_l
        if not (abs(e_r) <= VelocityPid.MAX_ERROR and abs(e_l) <= VelocityPid.MAX_ERROR):
            raise ValueError(f"wheel-speed errors ({e_r}, {e_l}) beyond "
                             f"{VelocityPid.MAX_ERROR:g} rad/s")  # checked before either moves
        return WheelPair(self.right.update(e_r), self.left.update(e_l))
