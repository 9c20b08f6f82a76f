"""The robot: the dynamic plant (eq. 1-6 with the errata's corrections) and an ideal kinematic one.

Dynamic plant, per motor j in {r, l} (docs/errata.md, Fig. 2 and eq. 5-6)::

    L_a di_j/dt = u_j - R_a i_j - K_e w_j                     back-EMF subtracts
    D [dw_r/dt, dw_l/dt] = K_t i - b_m w + q(w) - f           the 2x2 coupling solved together
    D = J_r I + (r/N)^2 [[A, B], [B, A]],  A, B = M/4 +- (I + M h^2)/b^2           (eq. 4-5)
    q_r = +c (w_l^2 - w_r w_l),  q_l = +c (w_r^2 - w_r w_l),  c = M h r^3 / (b^2 N^3)

``w`` are motor-shaft speeds (``w = N omega``), ``f`` is Coulomb friction ``tau_c sign(w)`` while
a shaft turns and the holding torque (up to the breakaway torque ``T_s``) while it sticks
(Karnopp). Sign convention: ``h > 0`` puts the centre of mass ahead of the axle, which gives the
``-(M h r^2/b^2)(...)`` force terms of docs/errata.md and therefore ``+c`` above.

``as_printed`` (``base.as_printed.AsPrinted``, only ``wmr paper``'s demonstrations set it)
puts back three of the paper's printed forms instead: the back-EMF's ``+`` sign of eq. 5-6,
``T_s`` subtracted as a constant torque, eq. 6's copied quadratic factor.

Nonlinearities: supply clamp ``|u| <= V``, voltage dead zone, current saturation ``|i| <= i_max``
(the drive then holds the current at its limit), stick-slip friction. Each is off at 0.

Integration: the linear electromechanical part is discretised exactly (zero-order hold,
matrix exponential) for each combination of saturated / stuck motors, so the 0.28 ms electrical
time constant is stable at any step; ``q`` and Coulomb friction are held over a step. The pose
follows eq. 1-3 with the exact arc for the step's mean wheel speeds.

Wheels that slip (``contact.model: 1``, :mod:`wmr_control.model.contact`): the chassis has its
own velocities ``(v_x, v_y, omega)`` at the axle midpoint R, driven by the wheels' contact forces
(Dugoff's curve) as a planar rigid body with its centre of mass ``h`` ahead of R::

    M (dv_x/dt - omega (v_y + h omega)) = F_xr + F_xl
    M (dv_y/dt + h domega/dt + omega v_x) = F_yr + F_yl
    I domega/dt = (b/2) (F_xr - F_xl) - h (F_yr + F_yl)

(with ``v_y = 0`` and no slip these are eq. 4 as corrected: the rigid plant is their limit), and
each motor turns its own wheel only (``D = J_r I``, ``q = 0``), loaded by ``-(r/N) F_x``. The
forces are held over sub-steps of at most 1 ms (shorter for a motor faster than that:
:func:`motor_substep`) at their values at the sub-step's end (backward Euler in the contact: a
stiff contact is stable at any step, :func:`_slip_substep`); a sub-step in which a motor changes
mode is refined as the rigid plant's steps are.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from wmr_control.base.as_printed import AsPrinted
from wmr_control.base.jit import kernel, remainder
from wmr_control.base.spec import ParameterError
from wmr_control.base.wheels import WheelPair, wheel_speeds
from wmr_control.model.contact import (
    Patch,
    dugoff_force,
    dugoff_slopes,
    friction_at,
    surface_floats,
)
from wmr_control.model.robot import RobotParams
from wmr_control.model.zoh import exponentials

MAX_ADVANCE_S = 3600.0  # s: the longest DynamicPlant.advance (a bound on one call's work)

@dataclass(slots=True)
class Pose:
    """Planar pose in ``odom``: x, y [m], theta [rad]."""

    x: float = 0.0
    y: float = 0.0
    theta: float = 0.0


@dataclass(slots=True)
class PlantState:
    """Everything the dynamic plant integrates, in SI units."""

    pose: Pose = field(default_factory=Pose)
    wheel_angle_r: float = 0.0  # rad, at the wheel
    wheel_angle_l: float = 0.0
    motor_speed_r: float = 0.0  # rad/s, at the motor shaft (w = N omega)
    motor_speed_l: float = 0.0
    current_r: float = 0.0  # A
    current_l: float = 0.0
    stuck_r: bool = False  # shaft held by static friction
    stuck_l: bool = False
    sat_r: bool = False  # drive at its current limit
    sat_l: bool = False
    energy: float = 0.0  # J, net electrical energy into both armatures
    energy_drawn: float = 0.0  # J, the same without regeneration
    time: float = 0.0  # s since the start of the integration
    # wheels that slip (contact.model 1) only: the chassis' own velocities at the axle
    # midpoint, in base_link (with a rigid contact they follow the wheels: eq. 1-2)
    body_vx: float = 0.0  # m/s
    body_vy: float = 0.0  # m/s
    body_omega: float = 0.0  # rad/s
    slip_energy: float = 0.0  # J dissipated by the wheels sliding on the floor


@kernel("(f8,)")
def wrap_angle(angle: float) -> float:
    """Wrap to (-pi, pi]."""
    wrapped = remainder(angle, 2.0 * math.pi)
    return math.pi if wrapped == -math.pi else wrapped


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Heading [rad] of a unit quaternion (rotation about z for a planar robot)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


@kernel("(f8, f8, f8, f8, f8, f8)")
def _arc(x: float, y: float, theta: float, v: float, omega: float,
         dt: float) -> tuple[float, float, float]:
    """:func:`arc_step` on plain numbers: the pose after ``dt`` on the arc (eq. 3)."""
    dtheta = omega * dt
    if abs(dtheta) < 1e-9:
        mid = theta + 0.5 * dtheta
        dx, dy = v * dt * math.cos(mid), v * dt * math.sin(mid)
    else:
        radius = v / omega
        dx = radius * (math.sin(theta + dtheta) - math.sin(theta))
        dy = -radius * (math.cos(theta + dtheta) - math.cos(theta))
    return x + dx, y + dy, wrap_angle(theta + dtheta)


def arc_step(pose: Pose, v: float, omega: float, dt: float) -> Pose:
    """Exact integration of eq. 3 over ``dt`` at constant ``v`` [m/s] and ``omega`` [rad/s]."""
    return Pose(*_arc(pose.x, pose.y, pose.theta, v, omega, dt))


@kernel("(f8, f8, f8, f8)")
def _body_velocity(r: float, b: float, omega_r: float, omega_l: float) -> tuple[float, float]:
    """Eq. 1-2 for wheel radius ``r`` and track ``b``."""
    return 0.5 * r * (omega_r + omega_l), r / b * (omega_r - omega_l)


def body_velocity(robot: RobotParams, omega_r: float, omega_l: float) -> tuple[float, float]:
    """Eq. 1-2: wheel speeds [rad/s] -> (v [m/s], theta_dot [rad/s])."""
    return _body_velocity(robot.chassis.wheel_radius, robot.chassis.track_width, omega_r,
                          omega_l)



@kernel("(f8, f8, f8)")
def apply_dead_zone(u: float, supply: float, dead_zone: float) -> float:
    """Clamp a command to the supply and remove the drive's start dead zone."""
    u = min(max(u, -supply), supply)
    if abs(u) <= dead_zone:
        return 0.0
    return u - math.copysign(dead_zone, u)


def _finite(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value}")
    return value


class _PlantOutputs:
    """What both plants report: wheel speeds at the wheels [rad/s], from the motor speeds."""

    robot: RobotParams
    state: PlantState

    @property
    def wheel_speeds(self) -> WheelPair:
        """(omega_r, omega_l) at the wheels [rad/s]."""
        n = self.robot.motor.gear_ratio
        return WheelPair(self.state.motor_speed_r / n, self.state.motor_speed_l / n)


# The compiled plant's state: one float64 vector (flags as 0.0 / 1.0), PlantState's fields.
(S_X, S_Y, S_THETA, S_ANGLE_R, S_ANGLE_L, S_W_R, S_W_L, S_I_R, S_I_L, S_STUCK_R, S_STUCK_L,
 S_SAT_R, S_SAT_L, S_ENERGY, S_DRAWN, S_TIME, S_VX, S_VY, S_OMEGA, S_SLIP) = range(20)
STATE_SIZE = 20
# Its parameters: one float64 vector (DynamicPlant.reconfigure fills it).
# P_KE is the signed back-EMF constant (negative: eq. 5 as printed); P_CONSTANT_STICTION the
# printed eq. 5's constant T_s (0: Karnopp stick-slip); P_QUAD_COPIED 1 for eq. 6's printed factor.
(P_GEAR, P_RADIUS, P_TRACK, P_QUAD, P_BREAKAWAY, P_STICKS, P_TAU_C, P_KT, P_BM, P_D00, P_D01,
 P_D10, P_D11, P_LIMIT, P_RA, P_KE, P_SUPPLY, P_DEAD_ZONE, P_CONSTANT_STICTION,
 P_QUAD_COPIED) = range(20)
# Wheels that slip: P_SLIPS 1 (0: rigid, the rest unused); mu, F_z, C_x = k_x F_z, C_a, v_0;
# mass, yaw inertia about the centre of mass, h; sub-steps per step; then P_PATCHES patches of
# the friction map from P_PATCH0.
(P_SLIPS, P_MU, P_LOAD, P_CX, P_CA, P_FLOOR, P_MASS, P_INERTIA, P_COM, P_SUBSTEPS,
 P_PATCHES) = range(20, 31)
P_PATCH0 = 31
PARAM_SIZE = 31  # without the patches
REFINEMENT = 10  # sub-steps of a step in which a motor changes mode
REFINEMENT_DEPTH = 2  # nesting of that refinement (events placed to dt / 100)


def pack_state(s: PlantState) -> np.ndarray:
    """PlantState -> the compiled plant's state vector."""
    p = s.pose
    return np.array([p.x, p.y, p.theta, s.wheel_angle_r, s.wheel_angle_l, s.motor_speed_r,
                     s.motor_speed_l, s.current_r, s.current_l, s.stuck_r, s.stuck_l, s.sat_r,
                     s.sat_l, s.energy, s.energy_drawn, s.time, s.body_vx, s.body_vy,
                     s.body_omega, s.slip_energy], dtype=np.float64)


def unpack_state(v: np.ndarray) -> PlantState:
    """The compiled plant's state vector -> PlantState."""
    x = v.tolist()
    return PlantState(Pose(x[S_X], x[S_Y], x[S_THETA]), x[S_ANGLE_R], x[S_ANGLE_L], x[S_W_R],
                      x[S_W_L], x[S_I_R], x[S_I_L], x[S_STUCK_R] != 0.0, x[S_STUCK_L] != 0.0,
                      x[S_SAT_R] != 0.0, x[S_SAT_L] != 0.0, x[S_ENERGY], x[S_DRAWN],
                      x[S_TIME], x[S_VX], x[S_VY], x[S_OMEGA], x[S_SLIP])


@kernel("(f8, f8, f8)")
def _quadratic(c: float, w_r: float, w_l: float) -> tuple[float, float]:
    """Eq. 5-6's quadratic shaft torques (ERRATA) for the coefficient ``c``."""
    return c * (w_l * w_l - w_r * w_l), c * (w_r * w_r - w_r * w_l)


@kernel("(f8[::1], f8, f8)")
def _shaft_quadratic(p: np.ndarray, w_r: float, w_l: float) -> tuple[float, float]:
    """:func:`_quadratic` for the plant's parameters; eq. 6's printed factor (the left motor's
    copied from eq. 5) where ``P_QUAD_COPIED`` is set."""
    if p[P_QUAD_COPIED] != 0.0:
        copied = p[P_QUAD] * (w_l * w_l - w_r * w_l)
        return copied, copied
    return _quadratic(p[P_QUAD], w_r, w_l)


@kernel("(f8,)")
def _sign(x: float) -> float:
    return 1.0 if x > 0.0 else -1.0 if x < 0.0 else 0.0


@kernel("(f8[::1], b1, b1, f8, f8, f8, f8, f8, f8)")
def _friction(p: np.ndarray, stuck_r: bool, stuck_l: bool, w_r: float, w_l: float, i_r: float,
              i_l: float, q_r: float, q_l: float) -> tuple[bool, bool, float, float]:
    """Karnopp stick-slip for the coupled pair: (stuck_r, stuck_l, friction_r, friction_l).

    A stuck shaft is held by whatever torque keeps it at rest, up to the breakaway torque
    ``max(T_s, tau_c)``; beyond it, it slips with Coulomb friction ``tau_c sign``.
    """
    if p[P_STICKS] == 0.0:
        held = p[P_CONSTANT_STICTION]  # eq. 5 as printed: - tau_c sign(w) - T_s, always
        if held == 0.0:
            return False, False, 0.0, 0.0
        return (False, False, p[P_TAU_C] * _sign(w_r) + held,
                p[P_TAU_C] * _sign(w_l) + held)
    tau_c = p[P_TAU_C]
    if not (stuck_r or stuck_l):
        return False, False, tau_c * _sign(w_r), tau_c * _sign(w_l)
    breakaway = p[P_BREAKAWAY]
    # Net torque on each shaft without friction, at its current speed.
    drive_r = p[P_KT] * i_r - p[P_BM] * w_r + q_r
    drive_l = p[P_KT] * i_l - p[P_BM] * w_l + q_l
    f_r, f_l = tau_c * _sign(w_r), tau_c * _sign(w_l)
    for _ in range(2):  # releasing one shaft changes the other's holding torque
        if stuck_r:
            stuck_r, f_r = _hold_or_break_away(
                drive_r if stuck_l else drive_r - p[P_D01] * (drive_l - f_l) / p[P_D11],
                breakaway, tau_c)
        if stuck_l:
            stuck_l, f_l = _hold_or_break_away(
                drive_l if stuck_r else drive_l - p[P_D10] * (drive_r - f_r) / p[P_D00],
                breakaway, tau_c)
    return stuck_r, stuck_l, f_r, f_l


@kernel("(f8, f8, f8)")
def _hold_or_break_away(hold: float, breakaway: float, tau_c: float) -> tuple[bool, float]:
    """A stuck shaft that needs ``hold`` to stay put: still stuck with friction ``hold``, or
    broken away (above the stiction torque) with Coulomb friction against ``hold``."""
    if abs(hold) > breakaway:
        return False, tau_c * _sign(hold)
    return True, hold


@kernel("(b1, b1, b1, b1)")
def _mode(sat_r: bool, sat_l: bool, stuck_r: bool, stuck_l: bool) -> int:
    """Index of a mode's discrete system in DynamicPlant's table."""
    return 8 * sat_r + 4 * sat_l + 2 * stuck_r + stuck_l


@kernel("(f8[:, ::1], i8, f8, f8, f8, f8, f8, f8, f8, f8)")
def _row(m: np.ndarray, k: int, z0: float, z1: float, z2: float, z3: float, u0: float,
         u1: float, u2: float, u3: float) -> float:
    """Row ``k`` of ``[Phi | Gamma] [z; u]`` (eight terms, in order)."""
    return (m[k, 0] * z0 + m[k, 1] * z1 + m[k, 2] * z2 + m[k, 3] * z3 + m[k, 4] * u0
            + m[k, 5] * u1 + m[k, 6] * u2 + m[k, 7] * u3)


@kernel("(f8[:, ::1], f8, f8, f8, f8, f8, f8, f8, f8)")
def _discrete_step(m: np.ndarray, z0: float, z1: float, z2: float, z3: float, u0: float,
                   u1: float, u2: float, u3: float) -> tuple[float, float, float, float]:
    """``Phi z + Gamma u`` for ``z = [i_r, i_l, w_r, w_l]``, ``u = [u_r, u_l, g_r, g_l]``."""
    return (_row(m, 0, z0, z1, z2, z3, u0, u1, u2, u3), _row(m, 1, z0, z1, z2, z3, u0, u1, u2, u3),
            _row(m, 2, z0, z1, z2, z3, u0, u1, u2, u3), _row(m, 3, z0, z1, z2, z3, u0, u1, u2, u3))


@kernel("(f8[::1], f8[::1], f8, f8, f8, f8[::1], f8[:, :, ::1], f8, f8)")
def _integrate(s: np.ndarray, out: np.ndarray, ua_r: float, ua_l: float, span: float,
               p: np.ndarray, systems: np.ndarray, load_r: float, load_l: float) -> bool:
    """One zero-order-hold step of ``span`` [s] from ``s`` into ``out`` (``systems``: the 16
    modes' ``[Phi | Gamma]`` for this span); True if a motor changed mode (stuck, saturated)
    or is about to break away within it. ``load_r``, ``load_l``: shaft torques [N m] held
    over the step besides eq. 5-6's (a slipping wheel's contact force; 0 when rigid).

    Current saturation: a motor whose free response would exceed ``i_max`` is held at
    ``+-i_max`` (the drive's current loop) for the whole step. Holding it from the start of the
    step is exact enough because that step is a mode change, so it is redone in sub-steps until
    the entry is placed to within ``dt / refinement**2``. Flags only ever turn on, and
    saturating one motor changes the other's response through the inertia coupling, so this
    is redone until nothing changes: at most one pass per motor, three in all, and the result
    always has both motors consistent (an unsaturated motor within the limit).
    Stick-slip: a shaft whose speed crosses zero in the step stops there and is held (Karnopp)
    until breakaway.
    """
    w_r0, w_l0 = s[S_W_R], s[S_W_L]
    i_r0, i_l0 = s[S_I_R], s[S_I_L]
    was_stuck_r, was_stuck_l = s[S_STUCK_R] != 0.0, s[S_STUCK_L] != 0.0
    q_r, q_l = _shaft_quadratic(p, w_r0, w_l0)  # eq. 5-6 quadratic terms (ERRATA)
    if load_r != 0.0 or load_l != 0.0:
        q_r, q_l = q_r + load_r, q_l + load_l
    stuck_r, stuck_l, f_r, f_l = _friction(p, was_stuck_r, was_stuck_l, w_r0, w_l0, i_r0,
                                           i_l0, q_r, q_l)
    g_r, g_l = q_r - f_r, q_l - f_l
    # Current saturation pass.
    limit = p[P_LIMIT]
    start_r, start_l = i_r0, i_l0
    sat_r = sat_l = False
    i_r1, i_l1, w_r1, w_l1 = _discrete_step(systems[_mode(False, False, stuck_r, stuck_l)],
                                            start_r, start_l, w_r0, w_l0, ua_r, ua_l, g_r, g_l)
    while limit > 0.0:
        new_r = sat_r or abs(i_r1) > limit
        new_l = sat_l or abs(i_l1) > limit
        if new_r == sat_r and new_l == sat_l:
            break
        sat_r, sat_l = new_r, new_l
        start_r = math.copysign(limit, i_r1) if sat_r else i_r0
        start_l = math.copysign(limit, i_l1) if sat_l else i_l0
        i_r1, i_l1, w_r1, w_l1 = _discrete_step(systems[_mode(sat_r, sat_l, stuck_r, stuck_l)],
                                                start_r, start_l, w_r0, w_l0, ua_r, ua_l, g_r,
                                                g_l)
    if p[P_STICKS] != 0.0:  # stick pass
        if stuck_r or (w_r0 != 0.0 and w_r1 * w_r0 < 0.0):
            w_r1, stuck_r = 0.0, True
        if stuck_l or (w_l0 != 0.0 and w_l1 * w_l0 < 0.0):
            w_l1, stuck_l = 0.0, True
    event = (stuck_r != was_stuck_r or stuck_l != was_stuck_l or sat_r != (s[S_SAT_R] != 0.0)
             or sat_l != (s[S_SAT_L] != 0.0))
    if not event and (stuck_r or stuck_l):  # a stuck shaft breaking away is an event too
        q1_r, q1_l = _shaft_quadratic(p, w_r1, w_l1)
        q1_r, q1_l = q1_r + load_r, q1_l + load_l
        after_r, after_l, _, _ = _friction(p, stuck_r, stuck_l, w_r1, w_l1, i_r1, i_l1, q1_r,
                                           q1_l)
        event = after_r != stuck_r or after_l != stuck_l
    # (net, drawn) electrical energy; at the current limit the drive lowers the armature
    # voltage to R i + K_e w.
    net = drawn = 0.0
    i_mean = 0.5 * (start_r + i_r1)
    u = p[P_RA] * i_mean + p[P_KE] * 0.5 * (w_r0 + w_r1) if sat_r else ua_r
    e = u * i_mean * span
    net += e
    drawn += max(e, 0.0)
    i_mean = 0.5 * (start_l + i_l1)
    u = p[P_RA] * i_mean + p[P_KE] * 0.5 * (w_l0 + w_l1) if sat_l else ua_l
    e = u * i_mean * span
    net += e
    drawn += max(e, 0.0)
    n = p[P_GEAR]
    omega_r = 0.5 * (w_r0 + w_r1) / n
    omega_l = 0.5 * (w_l0 + w_l1) / n
    v, theta_dot = _body_velocity(p[P_RADIUS], p[P_TRACK], omega_r, omega_l)
    out[S_X], out[S_Y], out[S_THETA] = _arc(s[S_X], s[S_Y], s[S_THETA], v, theta_dot, span)
    out[S_ANGLE_R] = s[S_ANGLE_R] + omega_r * span
    out[S_ANGLE_L] = s[S_ANGLE_L] + omega_l * span
    out[S_W_R], out[S_W_L], out[S_I_R], out[S_I_L] = w_r1, w_l1, i_r1, i_l1
    out[S_STUCK_R] = 1.0 if stuck_r else 0.0
    out[S_STUCK_L] = 1.0 if stuck_l else 0.0
    out[S_SAT_R] = 1.0 if sat_r else 0.0
    out[S_SAT_L] = 1.0 if sat_l else 0.0
    out[S_ENERGY] = s[S_ENERGY] + net
    out[S_DRAWN] = s[S_DRAWN] + drawn
    out[S_TIME] = s[S_TIME] + span
    # the slipping plant's own (it overwrites them after this step; a rigid one keeps them)
    out[S_VX], out[S_VY], out[S_OMEGA], out[S_SLIP] = s[S_VX], s[S_VY], s[S_OMEGA], s[S_SLIP]
    return event


@kernel("(f8[::1], f8, f8, f8[::1], f8[:, :, :, ::1], f8[::1], f8[:, ::1], i8)")
def plant_step(s: np.ndarray, ua_r: float, ua_l: float, p: np.ndarray, systems: np.ndarray,
               spans: np.ndarray, work: np.ndarray, depth: int) -> None:
    """One plant step ``spans[0]`` from ``s`` (in place) under armature voltages ``ua``; a step
    in which a motor changes mode is redone as ``REFINEMENT`` sub-steps, nested ``depth`` (at
    most ``REFINEMENT_DEPTH``) times (``systems[level]``, ``spans[level]``; ``work``: a scratch
    state vector per level)."""
    if not _integrate(s, work[0], ua_r, ua_l, spans[0], p, systems[0], 0.0, 0.0) or depth == 0:
        s[:] = work[0]
        return
    for _ in range(REFINEMENT):
        if (not _integrate(s, work[1], ua_r, ua_l, spans[1], p, systems[1], 0.0, 0.0)
                or depth == 1):
            s[:] = work[1]
            continue
        for _ in range(REFINEMENT):
            _integrate(s, work[2], ua_r, ua_l, spans[2], p, systems[2], 0.0, 0.0)
            s[:] = work[2]


@kernel("(f8, f8, f8, f8, f8, f8, f8)")
def _twist_arc(x: float, y: float, theta: float, v_x: float, v_y: float, omega: float,
               dt: float) -> tuple[float, float, float]:
    """The pose after ``dt`` at a constant body twist (``v_x``, ``v_y`` [m/s] in the body
    frame, ``omega`` [rad/s]): the exact SE(2) motion (eq. 3 with a lateral velocity)."""
    phi = omega * dt
    if abs(phi) < 1e-9:
        dx, dy = v_x * dt, v_y * dt
        c, s = math.cos(theta + 0.5 * phi), math.sin(theta + 0.5 * phi)
    else:
        dx = (v_x * math.sin(phi) - v_y * (1.0 - math.cos(phi))) / omega
        dy = (v_x * (1.0 - math.cos(phi)) + v_y * math.sin(phi)) / omega
        c, s = math.cos(theta), math.sin(theta)
    return x + c * dx - s * dy, y + s * dx + c * dy, wrap_angle(theta + phi)


@kernel("(f8[::1], f8[::1])")
def _wheel_friction(p: np.ndarray, s: np.ndarray) -> tuple[float, float]:
    """(mu_r, mu_l): the floor's friction under each wheel (right at (0, -b/2) in base_link,
    left at (0, +b/2)) now."""
    count = int(p[P_PATCHES])
    if count == 0:
        return p[P_MU], p[P_MU]
    half = 0.5 * p[P_TRACK]
    c, si = math.cos(s[S_THETA]), math.sin(s[S_THETA])
    return (friction_at(p, P_PATCH0, count, p[P_MU], s[S_X] + half * si, s[S_Y] - half * c,
                        s[S_TIME]),
            friction_at(p, P_PATCH0, count, p[P_MU], s[S_X] - half * si, s[S_Y] + half * c,
                        s[S_TIME]))


@kernel("(f8[::1], f8[::1])")
def contact_forces(p: np.ndarray, s: np.ndarray) -> tuple[float, float, float, float]:
    """(F_xr, F_yr, F_xl, F_yl) [N]: the floor's forces on the wheels in state ``s`` (body
    frame; Dugoff, ``model.contact``)."""
    n, r, half = p[P_GEAR], p[P_RADIUS], 0.5 * p[P_TRACK]
    v_x, v_y, omega = s[S_VX], s[S_VY], s[S_OMEGA]
    mu_r, mu_l = _wheel_friction(p, s)
    fx_r, fy_r = dugoff_force(r * s[S_W_R] / n, v_x + omega * half, v_y, mu_r * p[P_LOAD],
                              p[P_CX], p[P_CA], p[P_FLOOR])
    fx_l, fy_l = dugoff_force(r * s[S_W_L] / n, v_x - omega * half, v_y, mu_l * p[P_LOAD],
                              p[P_CX], p[P_CA], p[P_FLOOR])
    return fx_r, fy_r, fx_l, fy_l


@kernel("(f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8)")
def _solve3(a00: float, a01: float, a02: float, a10: float, a11: float, a12: float, a20: float,
            a21: float, a22: float, b0: float, b1: float, b2: float
            ) -> tuple[float, float, float]:
    """``A x = b`` for a 3 x 3 ``A`` (Cramer's rule; ``A`` here is I plus a positive
    semi-definite-like coupling, never singular)."""
    c00 = a11 * a22 - a12 * a21
    c01 = a12 * a20 - a10 * a22
    c02 = a10 * a21 - a11 * a20
    det = a00 * c00 + a01 * c01 + a02 * c02
    x0 = (b0 * c00 + a01 * (b2 * a12 - b1 * a22) + a02 * (b1 * a21 - b2 * a11)) / det
    x1 = (a00 * (b1 * a22 - b2 * a12) + b0 * c01 + a02 * (b2 * a10 - b1 * a20)) / det
    x2 = (a00 * (b2 * a11 - b1 * a21) + a01 * (b1 * a20 - b2 * a10) + b0 * c02) / det
    return x0, x1, x2


@kernel("(f8, f8, f8)")
def _turned(x: float, y: float, angle: float) -> tuple[float, float]:
    """The vector (x, y) turned by ``angle`` [rad]."""
    c, s = math.cos(angle), math.sin(angle)
    return c * x - s * y, s * x + c * y


@kernel("(f8, f8, f8)")
def _within_friction(f_x: float, f_y: float, limit: float) -> tuple[float, float]:
    """(f_x, f_y) scaled down to a resultant of at most ``limit`` (mu F_z)."""
    size = math.hypot(f_x, f_y)
    if size <= limit:
        return f_x, f_y
    scale = limit / size
    return f_x * scale, f_y * scale


@kernel("(f8[::1], f8[::1], f8, f8, f8, f8[::1], f8[:, :, ::1])")
def _slip_substep(s: np.ndarray, out: np.ndarray, ua_r: float, ua_l: float, span: float,
                  p: np.ndarray, system: np.ndarray) -> bool:
    """One sub-step of ``span`` of the slipping plant, from ``s`` into ``out``.

    The contact forces are held over the sub-step at their values at its end (backward Euler in
    the contact, so a stiff contact is stable at any step): the curve's secants at the start
    (:func:`dugoff_slopes`) times the slip velocities at the end, which depend linearly on the
    forces through the masses they move (the wheel through its motor's unloaded ZOH response,
    the chassis through M and I) — a 3 x 3 system in (F_xr, F_xl, F_yr + F_yl) — and no wheel's
    resultant beyond its ``mu F_z``: a force that shrinks with the slip it causes cannot drive
    the slip past zero (a sliding wheel stops sliding, no Coulomb overshoot), and one that
    would grow beyond the curve is held at its ceiling. Then each motor and its wheel
    (:func:`_integrate`, decoupled shafts loaded by ``-(r/N) F_x``) and the chassis advance (the
    forces held; its centre of mass' velocity turned exactly by the body's rotation), and the
    slip energy counts the forces against the mean slip velocities."""
    n, r, half = p[P_GEAR], p[P_RADIUS], 0.5 * p[P_TRACK]
    k = r / n
    m, inertia, h = p[P_MASS], p[P_INERTIA], p[P_COM]
    v_x, v_y, omega = s[S_VX], s[S_VY], s[S_OMEGA]
    mu_r, mu_l = _wheel_friction(p, s)
    load, c_x, c_a, floor = p[P_LOAD], p[P_CX], p[P_CA], p[P_FLOOR]
    i_r, i_l, w_r, w_l = s[S_I_R], s[S_I_L], s[S_W_R], s[S_W_L]
    tx_r, ty_r = dugoff_slopes(k * w_r, v_x + omega * half, v_y, mu_r * load, c_x, c_a, floor)
    tx_l, ty_l = dugoff_slopes(k * w_l, v_x - omega * half, v_y, mu_l * load, c_x, c_a, floor)
    # Free response (no contact force): each motor by its unloaded ZOH at its current limit or
    # not, as it is now, and turning (a shaft held by stiction breaks away under any force
    # beyond the few newtons its breakaway torque holds at the floor, so the contact is solved
    # with the wheel free to move); the chassis turned by its own rotation.
    free = system[_mode(s[S_SAT_R] != 0.0, s[S_SAT_L] != 0.0, False, False)]
    tau_c = p[P_TAU_C]
    coulomb_r, coulomb_l = -tau_c * _sign(w_r), -tau_c * _sign(w_l)
    spin_r = k * _row(free, 2, i_r, i_l, w_r, w_l, ua_r, ua_l, coulomb_r, coulomb_l)
    spin_l = k * _row(free, 3, i_r, i_l, w_r, w_l, ua_r, ua_l, coulomb_r, coulomb_l)
    a_r, a_l = k * k * free[2, 6], k * k * free[3, 7]
    # the centre of mass' velocity in base_link, turned by the body's own rotation (exact)
    vx_free, vc_free = _turned(v_x, v_y + h * omega, -omega * span)
    vy_free = vc_free - h * omega
    slip_r = spin_r - (vx_free + half * omega)
    slip_l = spin_l - (vx_free - half * omega)
    pm, qi = span / m, span / inertia
    q2, qh = qi * half * half, qi * half * h
    # the forces push the centre of mass half-way through the body's turn (as below)
    pc, ps = pm * math.cos(-0.5 * omega * span), pm * math.sin(-0.5 * omega * span)
    ty = ty_r + ty_l
    f_r, f_l, f_y = _solve3(1.0 + tx_r * (a_r + pc + q2), tx_r * (pc - q2), -tx_r * (ps + qh),
                            tx_l * (pc - q2), 1.0 + tx_l * (a_l + pc + q2), -tx_l * (ps - qh),
                            ty * (ps - qh), ty * (ps + qh), 1.0 + ty * (pc + h * h * qi),
                            tx_r * slip_r, tx_l * slip_l, -ty * vy_free)
    share_r = ty_r / ty if ty > 0.0 else 0.5
    f_r, fy_r = _within_friction(f_r, share_r * f_y, mu_r * load)
    f_l, fy_l = _within_friction(f_l, (1.0 - share_r) * f_y, mu_l * load)
    f_y = fy_r + fy_l
    event = _integrate(s, out, ua_r, ua_l, span, p, system, -k * f_r, -k * f_l)
    omega1 = omega + span * (half * (f_r - f_l) - h * f_y) / inertia
    turn = -0.5 * (omega + omega1) * span  # the body frame turns; the forces act half-way
    v_x1, v_c1 = _turned(v_x, v_y + h * omega, turn)
    push_x, push_y = _turned(f_r + f_l, f_y, 0.5 * turn)
    v_x1 += pm * push_x
    v_y1 = v_c1 + pm * push_y - h * omega1
    vx_m, vy_m, omega_m = 0.5 * (v_x + v_x1), 0.5 * (v_y + v_y1), 0.5 * (omega + omega1)
    out[S_X], out[S_Y], out[S_THETA] = _twist_arc(s[S_X], s[S_Y], s[S_THETA], vx_m, vy_m,
                                                  omega_m, span)
    out[S_VX], out[S_VY], out[S_OMEGA] = v_x1, v_y1, omega1
    # the held forces against the mean slip velocities: the power the floor takes
    spin_r = 0.5 * k * (w_r + out[S_W_R])
    spin_l = 0.5 * k * (w_l + out[S_W_L])
    power = (f_r * (spin_r - vx_m - omega_m * half) + f_l * (spin_l - vx_m + omega_m * half)
             - f_y * vy_m)
    out[S_SLIP] = s[S_SLIP] + power * span
    return event


@kernel("(f8[::1], f8, f8, f8[::1], f8[:, :, :, ::1], f8[::1], f8[:, ::1])")
def slip_step(s: np.ndarray, ua_r: float, ua_l: float, p: np.ndarray, systems: np.ndarray,
              spans: np.ndarray, work: np.ndarray) -> None:
    """One plant step of the slipping plant from ``s`` (in place): ``P_SUBSTEPS`` sub-steps of
    :func:`_slip_substep` (``systems[1]``, ``spans[1]``); one in which a motor changes mode
    is redone as ``REFINEMENT`` shorter ones, twice nested (``systems[2:]``), as the rigid
    plant's steps are."""
    for _ in range(int(p[P_SUBSTEPS])):
        if not _slip_substep(s, work[0], ua_r, ua_l, spans[1], p, systems[1]):
            s[:] = work[0]
            continue
        for _ in range(REFINEMENT):
            if not _slip_substep(s, work[1], ua_r, ua_l, spans[2], p, systems[2]):
                s[:] = work[1]
                continue
            for _ in range(REFINEMENT):
                _slip_substep(s, work[2], ua_r, ua_l, spans[3], p, systems[3])
                s[:] = work[2]


@kernel("(f8[::1], f8, f8, i8, f8[::1], f8[:, :, :, ::1], f8[::1], f8[:, ::1], i8)")
def plant_advance(s: np.ndarray, u_r: float, u_l: float, steps: int, p: np.ndarray,
                  systems: np.ndarray, spans: np.ndarray, work: np.ndarray, depth: int) -> None:
    """``steps`` plant steps from ``s`` (in place) under motor voltage commands ``u`` [V]: the
    supply clamp and dead zone, then :func:`plant_step` (refined ``depth`` levels deep)."""
    ua_r = apply_dead_zone(u_r, p[P_SUPPLY], p[P_DEAD_ZONE])
    ua_l = apply_dead_zone(u_l, p[P_SUPPLY], p[P_DEAD_ZONE])
    if p[P_SLIPS] != 0.0:
        for _ in range(steps):
            slip_step(s, ua_r, ua_l, p, systems, spans, work)
        return
    for _ in range(steps):
        plant_step(s, ua_r, ua_l, p, systems, spans, work, depth)


@kernel("(f8[::1],)")
def state_finite(s: np.ndarray) -> bool:
    """Whether every integrated quantity is finite (the flags always are)."""
    return math.isfinite(s[S_X] + s[S_Y] + s[S_THETA] + s[S_W_R] + s[S_W_L] + s[S_I_R]
                         + s[S_I_L] + s[S_ENERGY] + s[S_ANGLE_R] + s[S_ANGLE_L] + s[S_VX]
                         + s[S_VY] + s[S_OMEGA] + s[S_SLIP])


class DynamicPlant(_PlantOutputs):
    """The full robot model of Section II, integrated with a fixed step ``dt`` [s].

    A step in which a motor changes mode (sticks, breaks away, enters or leaves current
    saturation) is redone as ``refinement`` sub-steps, twice nested, so such events are placed
    to within ``dt / refinement**2`` while smooth motion runs at the full step. The step is the
    compiled :func:`plant_advance` (the batch loop calls the same one).
    """

    refinement = REFINEMENT  # fixed (the compiled step's); the depth may be lowered
    refinement_depth = REFINEMENT_DEPTH

    def __init__(self, robot: RobotParams, dt: float = 0.001, pose: Pose | None = None,
                 as_printed: AsPrinted = AsPrinted.NONE, surface: tuple[Patch, ...] = ()) -> None:
        self.as_printed = as_printed  # the paper's printed forms (wmr paper's demonstrations)
        self.surface = surface  # the floor's friction patches (wheels that slip only)
        self.reconfigure(robot, dt)
        self.state = PlantState(pose=pose or Pose(), stuck_r=self._sticks, stuck_l=self._sticks)

    def reconfigure(self, robot: RobotParams, dt: float,
                    surface: tuple[Patch, ...] | None = None) -> None:
        """New parameters, step or surface from the next step on; the state is kept (a
        contact turning from rigid to slipping starts with the chassis moving as its wheels
        roll; one turning rigid again turns the wheels as the chassis moves)."""
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"plant step must be positive, got {dt}")
        surface = self.surface if surface is None else surface
        params, systems, spans = compiled_plant(robot, dt, int(self.as_printed), surface)
        was_slipping = hasattr(self, "state") and self.robot.contact.slips
        rolling = self.body_twist if hasattr(self, "state") else (0.0, 0.0, 0.0)
        self.robot, self.dt, self.surface = robot, dt, surface
        self.params, self.systems, self.spans = params, systems, spans
        self._sticks = bool(self.params[P_STICKS])
        self._work = np.zeros((REFINEMENT_DEPTH + 1, STATE_SIZE))
        if hasattr(self, "state"):
            if not self._sticks:
                self.state.stuck_r = self.state.stuck_l = False
            st = self.state
            if robot.contact.slips and not was_slipping:  # the chassis as its wheels rolled
                st.body_vx, st.body_vy, st.body_omega = rolling
            elif was_slipping and not robot.contact.slips:  # the wheels grip the chassis again
                n, c = robot.motor.gear_ratio, robot.chassis
                v_x, _, omega = rolling  # the chassis keeps its motion (its side slip stops)
                omega_r, omega_l = wheel_speeds(c.wheel_radius, c.track_width, v_x, omega)
                st.motor_speed_r, st.motor_speed_l = n * omega_r, n * omega_l
                if st.motor_speed_r or st.motor_speed_l:
                    st.stuck_r = st.stuck_l = False

    # Outputs ---------------------------------------------------------------------------------

    @property
    def wheel_torques(self) -> WheelPair:
        """Motor torque at the wheels, ``N K_t i`` [N m] (JointState effort)."""
        k = self.robot.motor.gear_ratio * self.robot.motor.torque_constant
        return WheelPair(k * self.state.current_r, k * self.state.current_l)

    @property
    def energy(self) -> float:
        """Net electrical energy delivered to both armatures since the start [J]."""
        return self.state.energy

    @property
    def body_twist(self) -> tuple[float, float, float]:
        """(v_x, v_y [m/s], omega [rad/s]) of base_link: the chassis' own where the wheels
        slip, eq. 1-2 from the wheel speeds where they do not."""
        s = self.state
        if self.robot.contact.slips:
            return s.body_vx, s.body_vy, s.body_omega
        v, omega = body_velocity(self.robot, *self.wheel_speeds)
        return v, 0.0, omega

    def sensed_twist(self, measured: WheelPair) -> tuple[float, float, float]:
        """:attr:`body_twist` as sensors report it whose wheel speeds read ``measured`` (with
        their noise): rigid, eq. 1-2 of them; slipping, the chassis' own twist with the
        wheels' noise carried through eq. 1-2."""
        if not self.robot.contact.slips:
            v, omega = body_velocity(self.robot, *measured)
            return v, 0.0, omega
        v, v_y, omega = self.body_twist
        true = self.wheel_speeds
        if measured != true:
            dv, dw = body_velocity(self.robot, measured[0] - true.right,
                                   measured[1] - true.left)
            v, omega = v + dv, omega + dw
        return v, v_y, omega

    @property
    def wheel_slip(self) -> WheelPair:
        """Each wheel's slip velocity [m/s]: its surface speed ``r omega`` less its contact
        point's speed along X_R (``v_x +- (b/2) omega``, right +); 0 where the wheels roll."""
        if not self.robot.contact.slips:
            return WheelPair(0.0, 0.0)
        v_x, _, omega = self.body_twist
        c = self.robot.chassis
        r, half = c.wheel_radius, 0.5 * c.track_width
        w = self.wheel_speeds
        return WheelPair(r * w.right - (v_x + half * omega), r * w.left - (v_x - half * omega))

    # Integration -----------------------------------------------------------------------------

    def advance(self, u_r: float, u_l: float, duration: float) -> None:
        """Hold the voltages for ``duration`` (a whole number of steps, at most an hour)."""
        if not (math.isfinite(duration) and 0.0 < duration <= MAX_ADVANCE_S):
            raise ValueError(f"duration {duration} s: must be finite, positive and at most "
                             f"{MAX_ADVANCE_S:g} s")
        steps = round(duration / self.dt)
        if steps < 1 or abs(steps * self.dt - duration) > 1e-9 * max(1.0, duration):
            raise ValueError(f"duration {duration} is not a multiple of the plant step {self.dt}")
        self._run(u_r, u_l, steps)

    def step(self, u_r: float, u_l: float) -> None:
        """One step of ``dt`` under motor voltage commands ``u_r``, ``u_l`` [V]."""
        self._run(u_r, u_l, 1)

    def _run(self, u_r: float, u_l: float, steps: int) -> None:
        if not 0 <= self.refinement_depth <= REFINEMENT_DEPTH:
            raise ValueError(f"refinement_depth must be 0 to {REFINEMENT_DEPTH}, got "
                             f"{self.refinement_depth}")
        state = pack_state(self.state)
        plant_advance(state, _finite("u_r", u_r), _finite("u_l", u_l), steps, self.params,
                      self.systems, self.spans, self._work, self.refinement_depth)
        self.state = unpack_state(state)


MAX_SUBSTEP = 1e-3  # s: the longest sub-step of the slipping plant
MAX_SLIP_SUBSTEPS = 1000  # sub-steps of one plant step at most (beyond: refused)


def motor_substep(robot: RobotParams) -> float:
    """The longest sub-step [s] the slipping plant may take for its motors: a motor then turns
    its own rotor and wheel only (``J_r``), and its zero-order hold must respond to the load it
    holds as the motor does, monotonically. Half the slow time constant of the unloaded motor
    (armature and shaft, ``s^2 + (R/L + b/J) s + (R b + K_t K_e) / (L J)``) where it is
    overdamped (the default's: 4.3 ms), half of ``1 / omega_n`` where it rings (a rotor so light
    that its mechanical time constant is near the electrical one), and never above
    ``MAX_SUBSTEP``."""
    m = robot.motor
    electrical = m.armature_resistance / m.armature_inductance
    mechanical = m.viscous_friction / m.rotor_inertia
    omega_n = math.sqrt((m.armature_resistance * m.viscous_friction
                         + m.torque_constant * m.back_emf_constant)
                        / (m.armature_inductance * m.rotor_inertia))
    zeta = (electrical + mechanical) / (2.0 * omega_n)
    if zeta < 1.0:
        return min(MAX_SUBSTEP, 0.5 / omega_n)
    slow = omega_n * (zeta - math.sqrt(zeta * zeta - 1.0))
    return min(MAX_SUBSTEP, 0.5 / slow)


def slip_substeps(robot: RobotParams, dt: float) -> int:
    """Sub-steps of a plant step ``dt`` where the wheels slip: none longer than
    :func:`motor_substep` (the backward-Euler contact itself is stable at any step);
    ParameterError beyond ``MAX_SLIP_SUBSTEPS``."""
    longest = motor_substep(robot)
    count = max(1, math.ceil(dt / longest - 1e-9))
    if count > MAX_SLIP_SUBSTEPS:
        raise ParameterError(
            f"wheels that slip need sub-steps of at most {longest:.3g} s with this motor (its "
            f"rotor, motor.rotor_inertia {robot.motor.rotor_inertia:g} kg*m^2, so light that "
            f"it turns in microseconds): {count} per plant step of {dt:g} s, at most "
            f"{MAX_SLIP_SUBSTEPS}; raise motor.rotor_inertia (it holds the wheel's inertia too, "
            "J_wheel / N^2) or shorten the plant step (sim.physics_dt, sim_plant's "
            "physics_rate)")
    return count


def _contact_params(robot: RobotParams, dt: float, surface: tuple[Patch, ...]) -> list[float]:
    """The slipping plant's parameters (P_SLIPS ... and the patches); zeros when rigid."""
    k, c = robot.contact, robot.chassis
    if not k.slips:
        return [0.0] * (PARAM_SIZE - P_SLIPS)
    load = robot.wheel_load()
    return [1.0, k.friction, load, k.longitudinal_stiffness * load,
            k.cornering_stiffness * load, k.slip_speed_floor, c.mass, c.inertia, c.com_offset,
            float(slip_substeps(robot, dt)), float(len(surface)), *surface_floats(surface)]


@functools.lru_cache(maxsize=64)
def compiled_plant(robot: RobotParams, dt: float, as_printed: int = 0,
                   surface: tuple[Patch, ...] = ()
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(parameters, discrete systems, spans) of :func:`plant_advance` for ``robot`` and step
    ``dt``: the ``[Phi | Gamma]`` of all 16 modes (saturated / stuck per motor) for the step and
    its two refinements, ``systems[level, mode]`` (4 x 8). Read-only: shared between plants.
    ``as_printed``: ``AsPrinted`` flags (0: the corrected model). Wheels that slip: each motor
    turns its own wheel (no chassis in ``D``, no ``q``), the levels are the step, its sub-step
    (:func:`slip_substeps`) and the sub-step's two refinements, and the parameters carry the
    contact's and ``surface``'s."""
    m, c = robot.motor, robot.chassis
    printed = AsPrinted(as_printed)
    slips = robot.contact.slips
    if slips and printed:
        raise ParameterError(f"{printed!r}: eq. 5-6 as printed are the rigid plant's "
                             "(contact.model 0)")
    mass = ((m.rotor_inertia, 0.0), (0.0, m.rotor_inertia)) if slips else mass_matrix(robot)
    (d00, d01), (d10, d11) = mass
    constant_stiction = m.stiction_torque if AsPrinted.EQ5_STICTION in printed else 0.0
    breakaway = 0.0 if constant_stiction else max(m.stiction_torque, m.coulomb_friction)
    back_emf = -m.back_emf_constant if AsPrinted.EQ5_BACK_EMF in printed else m.back_emf_constant
    quad = 0.0 if slips else quadratic_coefficient(robot)
    params = np.array([m.gear_ratio, c.wheel_radius, c.track_width, quad,
                       breakaway, float(breakaway > 0.0), m.coulomb_friction, m.torque_constant,
                       m.viscous_friction, d00, d01, d10, d11, m.current_limit,
                       m.armature_resistance, back_emf, m.supply_voltage, m.dead_zone,
                       constant_stiction, float(AsPrinted.EQ6_QUADRATIC in printed),
                       *_contact_params(robot, dt, surface)], dtype=np.float64)
    spans = [dt, dt / slip_substeps(robot, dt)] if slips else [dt]  # the step (, sub-step)
    for _ in range(REFINEMENT_DEPTH):  # and the last one's refinements
        spans.append(spans[-1] / REFINEMENT)
    systems = np.full((len(spans), 16, 4, 8), math.nan)  # NaN: a mode never entered
    entered, augmented = [], []
    for level, span in enumerate(spans):
        for sat_r, sat_l, stuck_r, stuck_l in itertools.product((False, True), repeat=4):
            if (stuck_r or stuck_l) and not breakaway > 0.0:
                continue  # never stuck without friction
            if (sat_r or sat_l) and not m.current_limit > 0.0:
                continue  # never saturated without a limit
            entered.append((level, _mode(sat_r, sat_l, stuck_r, stuck_l)))
            augmented.append(_augmented(robot, span, sat_r, sat_l, stuck_r, stuck_l, back_emf,
                                        mass))
    for (level, mode), e in zip(entered, exponentials(np.array(augmented)), strict=True):
        systems[level, mode] = e[:4, :]  # [Phi | Gamma]
    return params, systems, np.array(spans)


def chassis_forces(robot: RobotParams, omega_r: float, omega_l: float, omega_r_dot: float,
                   omega_l_dot: float) -> tuple[float, float]:
    """Eq. 4 (corrected, docs/errata.md): wheel forces (F_xr, F_xl) [N] along X_R for wheel speeds
    and accelerations [rad/s, rad/s^2]; ``h > 0`` puts the centre of mass ahead of the axle."""
    c = robot.chassis
    r, b, m, h = c.wheel_radius, c.track_width, c.mass, c.com_offset
    rot = (c.inertia + m * h * h) / (b * b)
    quad = m * h * r * r / (b * b)
    f_r = ((m / 4 + rot) * r * omega_r_dot + (m / 4 - rot) * r * omega_l_dot
           - quad * (omega_l * omega_l - omega_r * omega_l))
    f_l = ((m / 4 - rot) * r * omega_r_dot + (m / 4 + rot) * r * omega_l_dot
           - quad * (omega_r * omega_r - omega_r * omega_l))
    return f_r, f_l


def quadratic_coefficient(robot: RobotParams) -> float:
    """``c = M h r^3 / (b^2 N^3)`` of eq. 5-6's quadratic shaft torques [kg m^2]."""
    ch, n = robot.chassis, robot.motor.gear_ratio
    return ch.mass * ch.com_offset * ch.wheel_radius ** 3 / (ch.track_width ** 2 * n ** 3)


def quadratic_torques(robot: RobotParams, w_r: float, w_l: float) -> WheelPair:
    """Eq. 5-6's quadratic shaft torques (ERRATA) [N m] for motor speeds ``w`` [rad/s]:
    ``q_r = c (w_l^2 - w_r w_l)``, ``q_l = c (w_r^2 - w_r w_l)`` (what the plant applies)."""
    return WheelPair(*_quadratic(quadratic_coefficient(robot), w_r, w_l))


def mass_matrix(robot: RobotParams) -> tuple[tuple[float, float], tuple[float, float]]:
    """D of eq. 5-6 at the motor shafts [kg m^2] (rotor inertia plus the reflected chassis)."""
    c, m = robot.chassis, robot.motor
    rot = (c.inertia + c.mass * c.com_offset ** 2) / c.track_width ** 2
    a, b = c.mass / 4 + rot, c.mass / 4 - rot
    k = (c.wheel_radius / m.gear_ratio) ** 2
    return (m.rotor_inertia + k * a, k * b), (k * b, m.rotor_inertia + k * a)


Matrix = tuple[tuple[float, ...], ...]


def discrete_system(robot: RobotParams, dt: float, sat_r: bool, sat_l: bool, stuck_r: bool,
                    stuck_l: bool, back_emf: float | None = None,
                    mass: Matrix | None = None) -> tuple[Matrix, Matrix]:
    """Zero-order-hold (Phi, Gamma) of the linear motor part for states [i_r, i_l, w_r, w_l]
    and inputs [u_r, u_l, g_r, g_l] (armature voltage, extra shaft torque); ``back_emf``: the
    signed constant (default the motor's ``K_e``; its negative is eq. 5 as printed); ``mass``:
    the shafts' inertia matrix (default eq. 4-5's ``D``).

    A saturated motor keeps its current (its row is zero); a stuck shaft keeps w = 0 and drops
    out of the inertia coupling, so the other shaft sees only its own diagonal inertia.
    """
    e = exponentials(_augmented(robot, dt, sat_r, sat_l, stuck_r, stuck_l, back_emf,
                                mass)[None])[0]
    phi, gamma = e[:4, :4], e[:4, 4:]
    return tuple(map(tuple, phi.tolist())), tuple(map(tuple, gamma.tolist()))


def _augmented(robot: RobotParams, dt: float, sat_r: bool, sat_l: bool, stuck_r: bool,
               stuck_l: bool, back_emf: float | None, mass: Matrix | None) -> np.ndarray:
    """``[[A, B], [0, 0]] dt`` (8 x 8) of :func:`discrete_system`: its exponential holds
    ``[[Phi, Gamma], [0, I]]``."""
    m = robot.motor
    d = np.array(mass_matrix(robot) if mass is None else mass)
    moving = [not stuck_r, not stuck_l]
    d_inv = np.zeros((2, 2))
    idx = [j for j in range(2) if moving[j]]
    if idx:
        d_inv[np.ix_(idx, idx)] = np.linalg.inv(d[np.ix_(idx, idx)])
    ra, la = m.armature_resistance, m.armature_inductance
    a = np.zeros((4, 4))
    b = np.zeros((4, 4))
    a[0:2, 0:2] = -ra / la * np.eye(2)
    k_e = m.back_emf_constant if back_emf is None else back_emf
    a[0:2, 2:4] = -k_e / la * np.eye(2)
    a[2:4, 0:2] = m.torque_constant * d_inv
    a[2:4, 2:4] = -m.viscous_friction * d_inv
    b[0:2, 0:2] = np.eye(2) / la
    b[2:4, 2:4] = d_inv
    for j, sat in enumerate((sat_r, sat_l)):
        if sat:
            a[j, :] = 0.0
            b[j, :] = 0.0
    aug = np.zeros((8, 8))
    aug[:4, :4] = a * dt
    aug[:4, 4:] = b * dt
    return aug


class KinematicPlant(_PlantOutputs):
    """Ideal kinematic plant (eq. 1-3): the wheels turn exactly at their references."""

    def __init__(self, robot: RobotParams, dt: float = 0.001, pose: Pose | None = None) -> None:
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"plant step must be positive, got {dt}")
        self.robot = robot
        self.dt = dt
        self.state = PlantState(pose=pose or Pose())

    @property
    def wheel_torques(self) -> WheelPair:
        return WheelPair(0.0, 0.0)

    @property
    def energy(self) -> float:
        return 0.0

    def advance(self, omega_r: float, omega_l: float, duration: float) -> None:
        """Turn the wheels at ``omega_r``, ``omega_l`` [rad/s] for ``duration`` [s]."""
        omega_r, omega_l = _finite("omega_r", omega_r), _finite("omega_l", omega_l)
        s = self.state
        v, theta_dot = body_velocity(self.robot, omega_r, omega_l)
        s.pose = arc_step(s.pose, v, theta_dot, duration)
        s.wheel_angle_r += omega_r * duration
        s.wheel_angle_l += omega_l * duration
        n = self.robot.motor.gear_ratio
        s.motor_speed_r, s.motor_speed_l = omega_r * n, omega_l * n
        s.time += duration

    def step(self, omega_r: float, omega_l: float) -> None:
        self.advance(omega_r, omega_l, self.dt)
