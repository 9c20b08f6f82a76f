"""The robot: the dynamic plant (eq. 1-6 with the errata's corrections) and an ideal kinematic one.

Dynamic plant, per motor j in {r, l} (ERRATA.md, Fig. 2 and eq. 5-6)::

    L_a di_j/dt = u_j - R_a i_j - K_e w_j                     back-EMF subtracts
    D [dw_r/dt, dw_l/dt] = K_t i - b_m w + q(w) - f           the 2x2 coupling solved together
    D = J_r I + (r/N)^2 [[A, B], [B, A]],  A, B = M/4 +- (I + M h^2)/b^2           (eq. 4-5)
    q_r = +c (w_l^2 - w_r w_l),  q_l = +c (w_r^2 - w_r w_l),  c = M h r^3 / (b^2 N^3)

``w`` are motor-shaft speeds (``w = N omega``), ``f`` is Coulomb friction ``tau_c sign(w)`` while
a shaft turns and the holding torque (up to the breakaway torque ``T_s``) while it sticks
(Karnopp). Sign convention: ``h > 0`` puts the centre of mass ahead of the axle, which gives the
``-(M h r^2/b^2)(...)`` force terms of ERRATA.md and therefore ``+c`` above.

Nonlinearities: supply clamp ``|u| <= V``, voltage dead zone, current saturation ``|i| <= i_max``
(the drive then holds the current at its limit), stick-slip friction. Each is off at 0.

Integration: the linear electromechanical part is discretised exactly (zero-order hold,
matrix exponential) for each combination of saturated / stuck motors, so the 0.28 ms electrical
time constant is stable at any step; ``q`` and Coulomb friction are held over a step. The pose
follows eq. 1-3 with the exact arc for the step's mean wheel speeds.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm

from .params import RobotParams
from .wheels import WheelPair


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


def wrap_angle(angle: float) -> float:
    """Wrap to (-pi, pi]."""
    wrapped = math.remainder(angle, math.tau)
    return math.pi if wrapped == -math.pi else wrapped


def yaw_from_quaternion(x: float, y: float, z: float, w: float) -> float:
    """Heading [rad] of a unit quaternion (rotation about z for a planar robot)."""
    return math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def arc_step(pose: Pose, v: float, omega: float, dt: float) -> Pose:
    """Exact integration of eq. 3 over ``dt`` at constant ``v`` [m/s] and ``omega`` [rad/s]."""
    dtheta = omega * dt
    if abs(dtheta) < 1e-9:
        mid = pose.theta + 0.5 * dtheta
        dx, dy = v * dt * math.cos(mid), v * dt * math.sin(mid)
    else:
        radius = v / omega
        dx = radius * (math.sin(pose.theta + dtheta) - math.sin(pose.theta))
        dy = -radius * (math.cos(pose.theta + dtheta) - math.cos(pose.theta))
    return Pose(pose.x + dx, pose.y + dy, wrap_angle(pose.theta + dtheta))


def body_velocity(robot: RobotParams, omega_r: float, omega_l: float) -> tuple[float, float]:
    """Eq. 1-2: wheel speeds [rad/s] -> (v [m/s], theta_dot [rad/s])."""
    r, b = robot.chassis.wheel_radius, robot.chassis.track_width
    return 0.5 * r * (omega_r + omega_l), r / b * (omega_r - omega_l)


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


class DynamicPlant(_PlantOutputs):
    """The full robot model of Section II, integrated with a fixed step ``dt`` [s].

    A step in which a motor changes mode (sticks, breaks away, enters or leaves current
    saturation) is redone as ``refinement`` sub-steps, twice nested, so such events are placed
    to within ``dt / refinement**2`` while smooth motion runs at the full step.
    """

    refinement = 10
    refinement_depth = 2

    def __init__(self, robot: RobotParams, dt: float = 0.001, pose: Pose | None = None) -> None:
        self.reconfigure(robot, dt)
        self.state = PlantState(pose=pose or Pose(), stuck_r=self._sticks, stuck_l=self._sticks)

    def reconfigure(self, robot: RobotParams, dt: float) -> None:
        """New parameters or step from the next step on; the state is kept."""
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"plant step must be positive, got {dt}")
        self.robot = robot
        self.dt = dt
        m = robot.motor
        self._mass_matrix = mass_matrix(robot)
        self._quad = quadratic_coefficient(robot)
        self._breakaway = max(m.stiction_torque, m.coulomb_friction)
        self._sticks = self._breakaway > 0.0
        self._systems: dict[tuple, tuple] = {}
        if hasattr(self, "state") and not self._sticks:
            self.state.stuck_r = self.state.stuck_l = False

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

    # Integration -----------------------------------------------------------------------------

    def advance(self, u_r: float, u_l: float, duration: float) -> None:
        """Hold the voltages for ``duration`` (a whole number of steps)."""
        steps = round(duration / self.dt)
        if steps < 1 or abs(steps * self.dt - duration) > 1e-9 * max(1.0, duration):
            raise ValueError(f"duration {duration} is not a multiple of the plant step {self.dt}")
        for _ in range(steps):
            self.step(u_r, u_l)

    def step(self, u_r: float, u_l: float) -> None:
        """One step of ``dt`` under motor voltage commands ``u_r``, ``u_l`` [V]."""
        m = self.robot.motor
        ua_r = apply_dead_zone(_finite("u_r", u_r), m.supply_voltage, m.dead_zone)
        ua_l = apply_dead_zone(_finite("u_l", u_l), m.supply_voltage, m.dead_zone)
        self.state = self._advance(self.state, ua_r, ua_l, self.dt, self.refinement_depth)

    def _advance(self, s: PlantState, ua_r: float, ua_l: float, span: float,
                 depth: int) -> PlantState:
        """``span`` [s] from ``s``: one step, or ``refinement`` sub-steps if a mode changed."""
        new, event = self._integrate(s, ua_r, ua_l, span)
        if not event or depth == 0:
            return new
        sub = span / self.refinement
        for _ in range(self.refinement):
            s = self._advance(s, ua_r, ua_l, sub, depth - 1)
        return s

    def _integrate(self, s: PlantState, ua_r: float, ua_l: float,
                   span: float) -> tuple[PlantState, bool]:
        """One zero-order-hold step of ``span`` [s] from ``s``; also says whether a motor
        changed mode (stuck, saturated) or is about to break away within it."""
        w_r0, w_l0 = s.motor_speed_r, s.motor_speed_l
        q_r, q_l = self._quadratic(w_r0, w_l0)  # eq. 5-6 quadratic terms (ERRATA)
        stuck_r, stuck_l, f_r, f_l = self._friction(s.stuck_r, s.stuck_l, w_r0, w_l0,
                                                    s.current_r, s.current_l, q_r, q_l)
        inputs = (ua_r, ua_l, q_r - f_r, q_l - f_l)
        start, (i_r1, i_l1, w_r1, w_l1), (sat_r, sat_l) = self._saturation_pass(
            s, inputs, stuck_r, stuck_l, span)
        if self._sticks:
            w_r1, stuck_r = self._stick_pass(w_r0, w_r1, stuck_r)
            w_l1, stuck_l = self._stick_pass(w_l0, w_l1, stuck_l)
        event = (stuck_r, stuck_l, sat_r, sat_l) != (s.stuck_r, s.stuck_l, s.sat_r, s.sat_l)
        if not event and (stuck_r or stuck_l):
            event = self._breaks_away(stuck_r, stuck_l, w_r1, w_l1, i_r1, i_l1)

        energy, drawn = self._energy_step(ua_r, ua_l, start, (i_r1, i_l1),
                                          (w_r0 + w_r1, w_l0 + w_l1), sat_r, sat_l, span)
        n = self.robot.motor.gear_ratio
        omega_r = 0.5 * (w_r0 + w_r1) / n
        omega_l = 0.5 * (w_l0 + w_l1) / n
        v, theta_dot = body_velocity(self.robot, omega_r, omega_l)
        new = PlantState(arc_step(s.pose, v, theta_dot, span), s.wheel_angle_r + omega_r * span,
                         s.wheel_angle_l + omega_l * span, w_r1, w_l1, i_r1, i_l1, stuck_r,
                         stuck_l, sat_r, sat_l, s.energy + energy, s.energy_drawn + drawn,
                         s.time + span)
        return new, event

    def _quadratic(self, w_r: float, w_l: float) -> tuple[float, float]:
        """:func:`quadratic_torques` with the coefficient computed once."""
        c = self._quad
        return c * (w_l * w_l - w_r * w_l), c * (w_r * w_r - w_r * w_l)

    def _saturation_pass(self, s: PlantState, inputs: tuple[float, ...], stuck_r: bool,
                         stuck_l: bool, span: float
                         ) -> tuple[tuple[float, ...], tuple[float, ...], tuple[bool, bool]]:
        """Current saturation: (start state, end state, (sat_r, sat_l)) of one step.

        A motor whose free response would exceed ``i_max`` is held at ``+-i_max`` (the drive's
        current loop) for the whole step. Holding it from the start of the step is exact
        enough because that step is a mode change, so it is redone in sub-steps until the
        entry is placed to within ``dt / refinement**2``. Flags only ever turn on, and
        saturating one motor changes the other's response through the inertia coupling, so
        this is redone until nothing changes: at most one pass per motor, three in all, and
        the result always has both motors consistent (an unsaturated motor within the limit).
        """
        limit = self.robot.motor.current_limit
        start = (s.current_r, s.current_l, s.motor_speed_r, s.motor_speed_l)
        sat = (False, False)
        end = self._discrete_step(span, start, inputs, False, False, stuck_r, stuck_l)
        while limit > 0.0:
            new = (sat[0] or abs(end[0]) > limit, sat[1] or abs(end[1]) > limit)
            if new == sat:
                break
            sat = new
            start = (math.copysign(limit, end[0]) if sat[0] else s.current_r,
                     math.copysign(limit, end[1]) if sat[1] else s.current_l,
                     s.motor_speed_r, s.motor_speed_l)
            end = self._discrete_step(span, start, inputs, *sat, stuck_r, stuck_l)
        return start, end, sat

    @staticmethod
    def _stick_pass(w0: float, w1: float, stuck: bool) -> tuple[float, bool]:
        """Stick-slip for one shaft: (speed, stuck) at the end of the step. A shaft whose
        speed crosses zero in the step stops there and is held (Karnopp) until breakaway."""
        if stuck or (w0 != 0.0 and w1 * w0 < 0.0):
            return 0.0, True
        return w1, False

    def _breaks_away(self, stuck_r: bool, stuck_l: bool, w_r: float, w_l: float, i_r: float,
                     i_l: float) -> bool:
        """Whether a stuck shaft breaks away at the end of the step (an event too)."""
        after = self._friction(stuck_r, stuck_l, w_r, w_l, i_r, i_l, *self._quadratic(w_r, w_l))
        return after[:2] != (stuck_r, stuck_l)

    def _friction(self, stuck_r: bool, stuck_l: bool, w_r: float, w_l: float, i_r: float,
                  i_l: float, q_r: float, q_l: float) -> tuple[bool, bool, float, float]:
        """Karnopp stick-slip for the coupled pair: (stuck_r, stuck_l, friction_r, friction_l).

        A stuck shaft is held by whatever torque keeps it at rest, up to the breakaway torque
        ``max(T_s, tau_c)``; beyond it, it slips with Coulomb friction ``tau_c sign``.
        """
        if not self._sticks:
            return False, False, 0.0, 0.0
        m = self.robot.motor
        tau_c = m.coulomb_friction
        if not (stuck_r or stuck_l):
            return False, False, tau_c * _sign(w_r), tau_c * _sign(w_l)
        d = self._mass_matrix
        # Net torque on each shaft without friction, at its current speed.
        drive = (m.torque_constant * i_r - m.viscous_friction * w_r + q_r,
                 m.torque_constant * i_l - m.viscous_friction * w_l + q_l)
        stuck = [stuck_r, stuck_l]
        friction = [tau_c * _sign(w_r), tau_c * _sign(w_l)]
        for _ in range(2):  # releasing one shaft changes the other's holding torque
            for j, k in ((0, 1), (1, 0)):
                if not stuck[j]:
                    continue
                if stuck[k]:
                    hold = drive[j]
                else:
                    hold = drive[j] - d[j][k] * (drive[k] - friction[k]) / d[k][k]
                if abs(hold) > self._breakaway:
                    stuck[j] = False
                    friction[j] = tau_c * _sign(hold)
                else:
                    friction[j] = hold
        return stuck[0], stuck[1], friction[0], friction[1]

    def _discrete_step(self, span: float, z: tuple[float, ...], u: tuple[float, ...],
                       sat_r: bool, sat_l: bool, stuck_r: bool,
                       stuck_l: bool) -> tuple[float, ...]:
        """``Phi z + Gamma u`` for the state ``z = [i_r, i_l, w_r, w_l]`` and the inputs
        ``u = [u_r, u_l, g_r, g_l]`` of the mode's discrete system (cached per mode)."""
        key = (span, sat_r, sat_l, stuck_r, stuck_l)
        rows = self._systems.get(key)
        if rows is None:
            phi, gamma = discrete_system(self.robot, *key)
            rows = self._systems[key] = tuple(p + g for p, g in zip(phi, gamma, strict=True))
        return _times(rows, (*z, *u))

    def _energy_step(self, ua_r: float, ua_l: float, z0: tuple[float, ...],
                     i1: tuple[float, float], w_sum: tuple[float, float], sat_r: bool,
                     sat_l: bool, span: float) -> tuple[float, float]:
        """(net, drawn) electrical energy of one step [J]."""
        m = self.robot.motor
        net = drawn = 0.0
        for j, ua, saturated in ((0, ua_r, sat_r), (1, ua_l, sat_l)):
            i_mean = 0.5 * (z0[j] + i1[j])
            # At the current limit the drive lowers the armature voltage to R i + K_e w.
            u = (m.armature_resistance * i_mean + m.back_emf_constant * 0.5 * w_sum[j]
                 if saturated else ua)
            p = u * i_mean * span
            net += p
            drawn += max(p, 0.0)
        return net, drawn


def _sign(x: float) -> float:
    return (x > 0.0) - (x < 0.0)


def chassis_forces(robot: RobotParams, omega_r: float, omega_l: float, omega_r_dot: float,
                   omega_l_dot: float) -> tuple[float, float]:
    """Eq. 4 (corrected, ERRATA.md): wheel forces (F_xr, F_xl) [N] along X_R for wheel speeds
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


def _times(rows: Matrix, x: tuple[float, ...]) -> tuple[float, ...]:
    """The 4x8 matrix ``[Phi | Gamma]`` times ``[z; u]`` (eight terms per row, in order)."""
    x0, x1, x2, x3, x4, x5, x6, x7 = x
    return tuple([r[0] * x0 + r[1] * x1 + r[2] * x2 + r[3] * x3
                  + r[4] * x4 + r[5] * x5 + r[6] * x6 + r[7] * x7 for r in rows])


def quadratic_coefficient(robot: RobotParams) -> float:
    """``c = M h r^3 / (b^2 N^3)`` of eq. 5-6's quadratic shaft torques [kg m^2]."""
    ch, n = robot.chassis, robot.motor.gear_ratio
    return ch.mass * ch.com_offset * ch.wheel_radius ** 3 / (ch.track_width ** 2 * n ** 3)


def quadratic_torques(robot: RobotParams, w_r: float, w_l: float) -> WheelPair:
    """Eq. 5-6's quadratic shaft torques (ERRATA) [N m] for motor speeds ``w`` [rad/s]:
    ``q_r = c (w_l^2 - w_r w_l)``, ``q_l = c (w_r^2 - w_r w_l)`` (what the plant applies)."""
    c = quadratic_coefficient(robot)
    return WheelPair(c * (w_l * w_l - w_r * w_l), c * (w_r * w_r - w_r * w_l))


def mass_matrix(robot: RobotParams) -> tuple[tuple[float, float], tuple[float, float]]:
    """D of eq. 5-6 at the motor shafts [kg m^2] (rotor inertia plus the reflected chassis)."""
    c, m = robot.chassis, robot.motor
    rot = (c.inertia + c.mass * c.com_offset ** 2) / c.track_width ** 2
    a, b = c.mass / 4 + rot, c.mass / 4 - rot
    k = (c.wheel_radius / m.gear_ratio) ** 2
    return (m.rotor_inertia + k * a, k * b), (k * b, m.rotor_inertia + k * a)


Matrix = tuple[tuple[float, ...], ...]


def discrete_system(robot: RobotParams, dt: float, sat_r: bool, sat_l: bool, stuck_r: bool,
                    stuck_l: bool) -> tuple[Matrix, Matrix]:
    """Zero-order-hold (Phi, Gamma) of the linear motor part for states [i_r, i_l, w_r, w_l]
    and inputs [u_r, u_l, g_r, g_l] (armature voltage, extra shaft torque).

    A saturated motor keeps its current (its row is zero); a stuck shaft keeps w = 0 and drops
    out of the inertia coupling, so the other shaft sees only its own diagonal inertia.
    """
    m = robot.motor
    d = np.array(mass_matrix(robot))
    moving = [not stuck_r, not stuck_l]
    d_inv = np.zeros((2, 2))
    idx = [j for j in range(2) if moving[j]]
    if idx:
        d_inv[np.ix_(idx, idx)] = np.linalg.inv(d[np.ix_(idx, idx)])
    ra, la = m.armature_resistance, m.armature_inductance
    a = np.zeros((4, 4))
    b = np.zeros((4, 4))
    a[0:2, 0:2] = -ra / la * np.eye(2)
    a[0:2, 2:4] = -m.back_emf_constant / la * np.eye(2)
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
    e = expm(aug)
    phi, gamma = e[:4, :4], e[:4, 4:]
    return tuple(map(tuple, phi.tolist())), tuple(map(tuple, gamma.tolist()))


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
