"""The dynamic plant against the checks ERRATA.md lists for eq. 4-6 and Fig. 2."""

import math

import numpy as np
import pytest

from wmr_control.params import ParameterError, RobotParams
from wmr_control.plant import (
    DynamicPlant,
    KinematicPlant,
    Pose,
    arc_step,
    chassis_forces,
    discrete_system,
    mass_matrix,
)


def run(plant, u_r, u_l, seconds):
    plant.advance(u_r, u_l, seconds)
    return plant


# Eq. 4 --------------------------------------------------------------------------------------

def newton_euler_forces(robot, w_r, w_l, wd_r, wd_l):
    """Wheel forces solved from ERRATA's Newton-Euler equations, independently of eq. 4."""
    c = robot.chassis
    r, b, m, h, inertia = c.wheel_radius, c.track_width, c.mass, c.com_offset, c.inertia
    v, th_d = r / 2 * (w_r + w_l), r / b * (w_r - w_l)
    v_d, th_dd = r / 2 * (wd_r + wd_l), r / b * (wd_r - wd_l)
    total = m * (v_d - h * th_d**2)  # F_xr + F_xl
    diff = 2 / b * ((inertia + m * h * h) * th_dd + m * h * v * th_d)  # F_xr - F_xl
    return (total + diff) / 2, (total - diff) / 2


def test_eq4_matches_newton_euler(robot):
    rng = np.random.default_rng(1)
    for w_r, w_l, wd_r, wd_l in rng.uniform(-8, 8, size=(50, 4)):
        assert chassis_forces(robot, w_r, w_l, wd_r, wd_l) == pytest.approx(
            newton_euler_forces(robot, w_r, w_l, wd_r, wd_l), rel=1e-12, abs=1e-9)


def test_eq4_steady_turn_and_straight_line(robot):
    c = robot.chassis
    w_r, w_l = 6.0, 3.0
    v, th_d = c.wheel_radius / 2 * (w_r + w_l), c.wheel_radius / c.track_width * (w_r - w_l)
    f_r, f_l = chassis_forces(robot, w_r, w_l, 0.0, 0.0)
    assert f_r + f_l == pytest.approx(-c.mass * c.com_offset * th_d**2)
    assert f_r - f_l == pytest.approx(2 / c.track_width * c.mass * c.com_offset * v * th_d)
    assert chassis_forces(robot, 5.0, 5.0, 0.0, 0.0) == (0.0, 0.0)


def test_plant_uses_eq4_reflected_through_the_gear(robot):
    """D - J_r I and the quadratic coefficient are eq. 4 seen at the motor shaft (r F / N)."""
    n, r, j = robot.motor.gear_ratio, robot.chassis.wheel_radius, robot.motor.rotor_inertia
    d = np.array(mass_matrix(robot))
    for wd in ((1.0, 0.0), (0.0, 1.0)):
        # Load torque r F / N for motor accelerations wd (wheel accelerations wd / N).
        f = np.array(chassis_forces(robot, 0, 0, wd[0] / n, wd[1] / n))
        assert (d - j * np.eye(2)) @ np.array(wd) == pytest.approx(r * f / n, rel=1e-12)
    plant = DynamicPlant(robot)
    w_r, w_l = 400.0, 250.0
    f = np.array(chassis_forces(robot, w_r / n, w_l / n, 0, 0))
    q = np.array([plant._quad * (w_l**2 - w_r * w_l), plant._quad * (w_r**2 - w_r * w_l)])
    assert q == pytest.approx(-r * f / n, rel=1e-12)


# Eq. 5-6 and Fig. 2 -------------------------------------------------------------------------

def test_equal_voltages_drive_straight(robot):
    plant = run(DynamicPlant(robot), 20.0, 20.0, 3.0)
    w_r, w_l = plant.wheel_speeds
    assert w_r == pytest.approx(w_l, rel=1e-12) and w_r > 1.0
    assert plant.state.pose.theta == pytest.approx(0.0, abs=1e-12)
    assert plant.state.pose.y == pytest.approx(0.0, abs=1e-12)
    assert plant.state.pose.x > 1.0


def test_mirrored_voltages_mirror_the_motion(robot):
    a = run(DynamicPlant(robot), 30.0, 10.0, 2.0).state
    b = run(DynamicPlant(robot), 10.0, 30.0, 2.0).state
    assert (a.pose.x, a.pose.y, a.pose.theta) == pytest.approx(
        (b.pose.x, -b.pose.y, -b.pose.theta), rel=1e-9, abs=1e-12)
    assert a.pose.theta > 0.1


def test_steady_speed_without_coulomb_friction(ideal_motor_robot):
    """ERRATA: steady motor speed under u is K_t u / (R_a b_m + K_t K_e) in a straight line."""
    m = ideal_motor_robot.motor
    u = 24.0
    plant = run(DynamicPlant(ideal_motor_robot), u, u, 6.0)
    expected = m.torque_constant * u / (
        m.armature_resistance * m.viscous_friction + m.torque_constant * m.back_emf_constant)
    assert plant.state.motor_speed_r == pytest.approx(expected, rel=1e-6)
    assert plant.state.motor_speed_l == pytest.approx(expected, rel=1e-6)


def test_back_emf_opposes_the_voltage(ideal_motor_robot):
    """Current falls as the motor speeds up (the corrected sign of eq. 5's K_t K_e term)."""
    plant = DynamicPlant(ideal_motor_robot, dt=0.0005)
    plant.advance(12.0, 12.0, 0.005)
    early = plant.state.current_r
    plant.advance(12.0, 12.0, 2.0)
    assert 0 < plant.state.current_r < 0.1 * early


def test_friction_decelerates_and_stops(robot):
    plant = run(DynamicPlant(robot), 30.0, 30.0, 2.0)
    speeds = [plant.wheel_speeds[0]]
    for _ in range(40):
        plant.advance(0.0, 0.0, 0.05)
        speeds.append(plant.wheel_speeds[0])
    assert speeds[0] > 3.0
    assert all(b <= a + 1e-12 for a, b in zip(speeds, speeds[1:], strict=False))
    assert speeds[-1] == 0.0 and plant.state.stuck_r and plant.state.stuck_l
    x = plant.state.pose.x
    plant.advance(0.0, 0.0, 1.0)
    assert plant.state.pose.x == x  # at rest it stays at rest: no creep


def torque_voltage(robot, torque):
    """Voltage that gives a stalled motor the shaft torque ``torque`` (dead zone included)."""
    m = robot.motor
    return m.dead_zone + m.armature_resistance * torque / m.torque_constant


def test_stiction_holds_below_breakaway_and_releases_above(robot):
    m = robot.motor
    below = torque_voltage(robot, 0.95 * m.stiction_torque)
    above = torque_voltage(robot, 1.05 * m.stiction_torque)
    held = run(DynamicPlant(robot), below, below, 1.0)
    assert held.wheel_speeds == (0.0, 0.0) and held.state.pose.x == 0.0
    assert held.state.current_r > 0.0  # torque is applied, friction holds it
    moved = run(DynamicPlant(robot), above, above, 1.0)
    assert moved.wheel_speeds[0] > 0.0 and moved.state.pose.x > 0.0


def test_stiction_is_not_a_constant_torque(robot):
    """Between tau_c and T_s: a shaft at rest stays at rest, a turning one keeps turning."""
    m = robot.motor
    u = torque_voltage(robot, 0.5 * (m.coulomb_friction + m.stiction_torque))
    at_rest = run(DynamicPlant(robot), u, u, 2.0)
    assert at_rest.wheel_speeds == (0.0, 0.0)
    rolling = run(DynamicPlant(robot), 10.0, 10.0, 1.0)
    rolling.advance(u, u, 2.0)
    assert rolling.wheel_speeds[0] > 0.0


def test_dead_zone_gives_no_current(robot):
    plant = run(DynamicPlant(robot), 0.9 * robot.motor.dead_zone, 0.0, 0.5)
    assert plant.state.current_r == 0.0 and plant.wheel_speeds == (0.0, 0.0)


def test_current_saturation(robot):
    limit = robot.motor.current_limit
    plant = DynamicPlant(robot, dt=0.0005)
    peak = 0.0
    for _ in range(400):
        plant.step(48.0, -48.0)
        peak = max(peak, abs(plant.state.current_r), abs(plant.state.current_l))
    assert peak == pytest.approx(limit)
    unlimited = DynamicPlant(robot.replace({"motor.current_limit": 0.0}), dt=0.0005)
    unlimited.advance(48.0, -48.0, 0.01)
    assert abs(unlimited.state.current_r) > 3 * limit


def test_voltage_is_clamped_to_the_supply(robot):
    a = run(DynamicPlant(robot), 48.0, 48.0, 1.0).state
    b = run(DynamicPlant(robot), 480.0, 480.0, 1.0).state
    assert a == b


def test_nan_voltage_is_refused(robot):
    plant = DynamicPlant(robot)
    with pytest.raises(ValueError, match="finite"):
        plant.step(float("nan"), 0.0)
    assert plant.state.time == 0.0


# Integration accuracy -----------------------------------------------------------------------

def test_default_step_matches_a_much_finer_one(robot):
    """The exact ZOH discretisation keeps the 0.28 ms electrical mode stable at 5 ms steps."""
    coarse, fine = DynamicPlant(robot, dt=0.005), DynamicPlant(robot, dt=0.00005)
    profile = [(48.0, 48.0), (10.0, 30.0), (-20.0, 5.0), (0.0, 0.0), (0.3, 0.3), (25.0, -25.0)]
    for u_r, u_l in profile:
        for _ in range(100):  # 0.5 s each
            coarse.step(u_r, u_l)
            fine.advance(u_r, u_l, 0.005)
            a, b = coarse.state, fine.state
            assert math.hypot(a.pose.x - b.pose.x, a.pose.y - b.pose.y) < 2e-4
            assert abs(a.motor_speed_r - b.motor_speed_r) < 0.5  # rad/s at the motor (of ~800)
            assert abs(a.current_r - b.current_r) < 0.05


def test_electrical_transient_is_exact_for_a_locked_rotor(ideal_motor_robot):
    """With the rotor held (huge inertia), i(t) = u/R (1 - exp(-R t / L)) at any step."""
    m = ideal_motor_robot.motor
    # the heaviest accepted robot on the largest wheels and an overdrive: about 6e6 kg m^2
    # at each motor shaft
    heavy = ideal_motor_robot.replace({"motor.rotor_inertia": 10.0, "chassis.mass": 1e4,
                                       "chassis.wheel_radius": 5.0, "motor.gear_ratio": 0.1})
    plant = DynamicPlant(heavy, dt=0.0002)
    u = 2.0
    for k in range(1, 11):
        plant.step(u, u)
        t = k * 0.0002
        expected = u / m.armature_resistance * (1 - math.exp(-m.armature_resistance * t
                                                             / m.armature_inductance))
        assert plant.state.current_r == pytest.approx(expected, rel=1e-6)


# Kinematics ---------------------------------------------------------------------------------

def test_arc_step_is_exact_on_a_circle():
    v, omega = 0.5, 0.25
    pose = Pose()
    for _ in range(100):
        pose = arc_step(pose, v, omega, 0.1)
    t, radius = 10.0, v / omega
    assert (pose.x, pose.y) == pytest.approx(
        (radius * math.sin(omega * t), radius * (1 - math.cos(omega * t))), abs=1e-12)


def test_kinematic_plant_follows_eq_3(robot):
    plant = KinematicPlant(robot)
    plant.advance(5.0, 5.0, 2.0)
    assert plant.state.pose.x == pytest.approx(robot.chassis.wheel_radius * 5.0 * 2.0)
    plant.advance(1.0, -1.0, math.pi / 2 / (2 * robot.chassis.wheel_radius
                                            / robot.chassis.track_width))
    assert plant.state.pose.theta == pytest.approx(math.pi / 2)


@pytest.mark.parametrize("overrides", [
    {"motor.armature_inductance": 1e-6, "motor.armature_resistance": 1e3},  # L/R = 1 ns
    {"motor.armature_inductance": 1e-6, "motor.armature_resistance": 1e3,
     "motor.rotor_inertia": 1e-9, "motor.viscous_friction": 10.0},
    {"motor.armature_inductance": 10.0, "motor.armature_resistance": 1e-3},  # L/R = 1e4 s
])
@pytest.mark.parametrize("dt", [1e-6, 0.005, 1.0])
def test_zero_order_hold_stays_exact_at_the_bounds(overrides, dt):
    """At the electrical time constant's bounds and any step, Phi and Gamma keep the motor's
    equilibrium (i, w) under a constant voltage: A z + B u = 0 => Phi z + Gamma u = z."""
    robot = RobotParams().replace({**overrides, "motor.coulomb_friction": 0.0,
                                   "motor.stiction_torque": 0.0})
    m = robot.motor
    phi, gamma = (np.array(x) for x in discrete_system(robot, dt, False, False, False, False))
    u = np.array([24.0, -12.0, 0.0, 0.0])
    w = m.torque_constant * u[:2] / (m.armature_resistance * m.viscous_friction
                                     + m.torque_constant * m.back_emf_constant)
    z = np.concatenate([m.viscous_friction * w / m.torque_constant, w])
    assert phi @ z + gamma @ u == pytest.approx(z, rel=1e-6, abs=1e-9 * np.max(np.abs(z)))


@pytest.mark.parametrize("inductance", [1e-20, 1e-300])
def test_inductances_that_break_the_discretisation_are_refused(inductance):
    with pytest.raises(ParameterError, match="motor.armature_inductance: must be >= 1e-06 H"):
        RobotParams().replace({"motor.armature_inductance": inductance})
