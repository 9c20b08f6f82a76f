"""The dynamic plant against the checks docs/errata.md lists for eq. 4-6 and Fig. 2."""

import math

import numpy as np
import pytest

from wmr_control.base.spec import ParameterError
from wmr_control.model.plant import (
    DynamicPlant,
    KinematicPlant,
    PlantState,
    Pose,
    arc_step,
    chassis_forces,
    discrete_system,
    mass_matrix,
    quadratic_torques,
)
from wmr_control.model.robot import RobotParams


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
    w_r, w_l = 400.0, 250.0
    f = np.array(newton_euler_forces(robot, w_r / n, w_l / n, 0, 0))
    assert np.array(quadratic_torques(robot, w_r, w_l)) == pytest.approx(-r * f / n, rel=1e-12)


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

def continuous_reference(robot, profile, seconds):
    """The linear motors of Fig. 2 under ERRATA's Newton-Euler chassis (not eq. 4-6 nor the
    plant's matrices): ``J_r dw/dt + (r/N) F(w/N, dw/dt/N) = K_t i - b_m w``, ``L di/dt = u -
    R i - K_e w`` and eq. 1-3, by an adaptive stiff solver; the state after each segment."""
    from scipy.integrate import solve_ivp

    m, c = robot.motor, robot.chassis
    n, r = m.gear_ratio, robot.chassis.wheel_radius

    def rhs(t, y, u):
        i, w, theta = y[0:2], y[2:4], y[6]
        f0 = np.array(newton_euler_forces(robot, *(w / n), 0.0, 0.0))
        k = np.column_stack([np.array(newton_euler_forces(robot, *(w / n), *e)) - f0
                             for e in np.eye(2)])  # F is linear in the wheel accelerations
        a = m.rotor_inertia * np.eye(2) + r / n**2 * k
        w_dot = np.linalg.solve(a, m.torque_constant * i - m.viscous_friction * w - r / n * f0)
        i_dot = (np.array(u) - m.armature_resistance * i - m.back_emf_constant * w) / (
            m.armature_inductance)
        v, theta_dot = r / 2 * (w[0] + w[1]) / n, r / c.track_width * (w[0] - w[1]) / n
        return [*i_dot, *w_dot, v * math.cos(theta), v * math.sin(theta), theta_dot]

    y, out = np.zeros(7), []
    for u in profile:
        y = solve_ivp(rhs, (0.0, seconds), y, args=(u,), method="LSODA", rtol=1e-10,
                      atol=1e-12).y[:, -1]
        out.append(y)
    return out


def test_default_step_matches_an_independent_continuous_model(ideal_motor_robot):
    """The exact ZOH discretisation keeps the 0.28 ms electrical mode stable and accurate at
    5 ms steps: both motors' currents and speeds within 1e-8 A and 1e-7 rad/s of a stiff
    solver on the continuous equations (measured 2e-9 A, 3e-8 rad/s of ~800), the pose within
    0.1 mm and 0.2 mrad (the step's mean wheel speed; measured 64 um, 0.10 mrad)."""
    plant = DynamicPlant(ideal_motor_robot, dt=0.005)
    profile = [(48.0, 48.0), (10.0, 30.0), (-20.0, 5.0), (0.0, 0.0), (25.0, -25.0)]
    for u, y in zip(profile, continuous_reference(ideal_motor_robot, profile, 0.5),
                    strict=True):
        plant.advance(*u, 0.5)
        s = plant.state
        assert (s.current_r, s.current_l) == pytest.approx(tuple(y[0:2]), abs=1e-8)
        assert (s.motor_speed_r, s.motor_speed_l) == pytest.approx(tuple(y[2:4]), abs=1e-7)
        assert (s.pose.x, s.pose.y) == pytest.approx(tuple(y[4:6]), abs=1e-4)
        assert s.pose.theta == pytest.approx(y[6], abs=2e-4)
    assert plant.state.motor_speed_r > 400 and plant.state.motor_speed_l < -400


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


# Stick-slip, dead zone and saturation in detail ----------------------------------------------

def left_contact(plant):
    """Where the left wheel touches the ground (it sits b/2 to the robot's left)."""
    p, b = plant.state.pose, plant.robot.chassis.track_width
    return p.x - b / 2 * math.sin(p.theta), p.y + b / 2 * math.cos(p.theta)


def test_one_wheel_stays_stuck_while_the_other_turns(robot):
    """Left at 0 V, right ramped up slowly (the coupling torque stays below breakaway): the
    left shaft is held the whole time, so the robot pivots about the left wheel's contact point
    and theta = (r / b) * the right wheel's angle (eq. 2 with omega_l = 0)."""
    m, c = robot.motor, robot.chassis
    plant = DynamicPlant(robot, dt=0.005)
    held = []
    for k in range(800):
        plant.step(min(m.dead_zone + 3.0 * k * 0.005, 12.0), 0.0)
        held.append(plant.state.stuck_l and plant.state.motor_speed_l == 0.0)
    assert all(held) and not plant.state.stuck_r and plant.wheel_speeds.right > 2.0
    assert left_contact(plant) == pytest.approx((0.0, c.track_width / 2), abs=1e-9)
    assert plant.state.pose.theta == pytest.approx(
        c.wheel_radius / c.track_width * plant.state.wheel_angle_r, rel=1e-9)
    assert plant.state.pose.theta > 0.5
    free = DynamicPlant(robot.replace({"motor.coulomb_friction": 0.0,
                                       "motor.stiction_torque": 0.0}), dt=0.005)
    for k in range(800):
        free.step(min(m.dead_zone + 3.0 * k * 0.005, 12.0), 0.0)
    assert abs(free.wheel_speeds.left) > 1e-3  # without friction the coupling turns it


def test_a_reversing_torque_below_breakaway_sticks_the_shaft_at_zero(robot):
    """Karnopp at a reversal: a torque between tau_c and T_s opposing the motion stops the
    shaft and then cannot start it the other way; with T_s = tau_c the same torque reverses it."""
    m = robot.motor
    u = -torque_voltage(robot, 0.5 * (m.coulomb_friction + m.stiction_torque))
    plant = run(DynamicPlant(robot, dt=0.005), 10.0, 10.0, 1.0)
    assert plant.wheel_speeds.right > 100.0 / m.gear_ratio
    speeds = []
    for _ in range(400):
        plant.step(u, u)
        speeds.append(plant.wheel_speeds.right)
    assert min(speeds) == 0.0 and speeds[-1] == 0.0 and plant.state.stuck_r
    x = plant.state.pose.x
    plant.advance(u, u, 1.0)
    assert plant.state.pose.x == x
    coulomb_only = robot.replace({"motor.stiction_torque": m.coulomb_friction})
    reversed_ = run(run(DynamicPlant(coulomb_only, dt=0.005), 10.0, 10.0, 1.0), u, u, 3.0)
    assert reversed_.wheel_speeds.right < 0.0


def test_a_reversing_torque_above_breakaway_stops_then_reverses(robot):
    m = robot.motor
    u = -torque_voltage(robot, 1.5 * m.stiction_torque)
    plant = run(DynamicPlant(robot, dt=0.005), 10.0, 10.0, 1.0)
    plant.advance(u, u, 3.0)
    assert plant.wheel_speeds.right < 0.0 and not plant.state.stuck_r


def test_breakaway_happens_when_the_torque_reaches_the_static_limit(robot):
    """A slow voltage ramp on a stalled motor: the shaft holds until K_t (u - dead zone) / R
    reaches T_s (the current lags by L / R = 0.28 ms), released within one step of that."""
    m = robot.motor
    dt, rate = 0.001, 2.0  # V/s
    plant = DynamicPlant(robot, dt=dt)
    while plant.state.stuck_r and plant.state.time < 1.0:
        t = plant.state.time + dt
        plant.step(rate * t, rate * t)
    expected = torque_voltage(robot, m.stiction_torque) / rate
    assert expected <= plant.state.time <= expected + dt + m.armature_inductance / (
        m.armature_resistance) + 1e-12
    assert not plant.state.stuck_l  # the same torque on the other shaft


def locked_rotor_robot(**overrides):
    """The rotor held still by a huge inertia (about 6e6 kg m^2 at each shaft): the armature
    is a plain R-L circuit."""
    return RobotParams().replace({"motor.rotor_inertia": 10.0, "chassis.mass": 1e4,
                                  "chassis.wheel_radius": 5.0, "motor.gear_ratio": 0.1,
                                  "motor.coulomb_friction": 0.0, "motor.stiction_torque": 0.0,
                                  **overrides})


@pytest.mark.parametrize("u", [3.0, -3.0, 48.0])
def test_above_the_dead_zone_the_armature_gets_the_excess(u):
    """u beyond the dead zone d drives the armature with u - d sign(u) (the supply first)."""
    robot = locked_rotor_robot(**{"motor.dead_zone": 1.0, "motor.current_limit": 0.0})
    m = robot.motor
    plant = DynamicPlant(robot, dt=0.0002)
    armature = math.copysign(min(abs(u), m.supply_voltage) - 1.0, u)
    for k in range(1, 11):
        plant.step(u, -u)
        expected = armature / m.armature_resistance * (
            1 - math.exp(-m.armature_resistance * k * 0.0002 / m.armature_inductance))
        assert (plant.state.current_r, plant.state.current_l) == pytest.approx(
            (expected, -expected), rel=1e-6)


@pytest.mark.parametrize("dt", [1e-4, 1e-3])
def test_energy_while_saturated(dt):
    """Locked rotor at the full supply: i rises as V/R (1 - exp(-t R/L)) until i_max at t*,
    then the drive holds i_max with R i_max^2 into the armature. The step in which the limit is
    reached holds i_max from its start (plant.py's saturation pass): refined, that costs at most
    one finest sub-step (dt / refinement^2) of the excess (V - R i_max) i_max per motor;
    without the refinement, the whole of t*'s overshoot shows (~1e-3 of the energy)."""
    robot = locked_rotor_robot(**{"motor.dead_zone": 0.0})
    m = robot.motor
    r, ell, v, i_max = (m.armature_resistance, m.armature_inductance, m.supply_voltage,
                        m.current_limit)
    tau, duration = ell / r, 0.1
    t_star = -tau * math.log(1 - i_max * r / v)
    rising = v * v / r * (t_star - tau * (1 - math.exp(-t_star / tau)))
    expected = 2 * (rising + r * i_max**2 * (duration - t_star))  # both motors
    bound = 2 * (v - r * i_max) * i_max * dt / DynamicPlant.refinement ** 2
    plant = run(DynamicPlant(robot, dt=dt), v, -v, duration)
    assert plant.state.sat_r and plant.state.sat_l
    assert (plant.state.current_r, plant.state.current_l) == (i_max, -i_max)
    assert plant.energy == pytest.approx(expected, abs=bound)
    assert plant.state.energy_drawn == pytest.approx(plant.energy, rel=1e-12)  # no regeneration
    coarse = DynamicPlant(robot, dt=dt)
    coarse.refinement_depth = 0
    coarse.advance(v, -v, duration)
    assert abs(coarse.energy - expected) > bound


def assert_currents_within_the_limit(plant):
    limit = plant.robot.motor.current_limit
    for i, sat in ((plant.state.current_r, plant.state.sat_r),
                   (plant.state.current_l, plant.state.sat_l)):
        assert abs(i) <= limit * (1 + 1e-12)
        assert abs(i) == limit or not sat


def test_no_unsaturated_motor_ends_a_step_beyond_the_current_limit(robot):
    """The saturation pass repeats until both motors' modes agree with their currents: here
    the left motor saturates first and, through the coupling, pushes the right one past the
    limit, which a single pass would leave unsaturated at -2.28 A."""
    free = robot.replace({"motor.current_limit": 2.0, "motor.coulomb_friction": 0.0,
                          "motor.stiction_torque": 0.0})
    plant = DynamicPlant(free, dt=0.005)
    plant.refinement_depth = 0  # the pass itself, on one whole step
    plant.state = PlantState(Pose(), 0.0, 0.0, -397.28506681, 2370.5941623, -0.65553176,
                             -1.39888213)
    plant.step(-25.85834794, -43.0059551)
    assert plant.state.sat_r and plant.state.sat_l
    assert_currents_within_the_limit(plant)
    rng = np.random.default_rng(7)
    for dt in (0.0005, 0.005):
        plant = DynamicPlant(robot.replace({"motor.current_limit": 1.5}), dt=dt)
        for u_r, u_l in rng.uniform(-48.0, 48.0, size=(600, 2)):
            plant.step(u_r, u_l)
            assert_currents_within_the_limit(plant)
