"""Wheels that slip (``contact.model: 1``): the slipping plant against independent expectations
— the rigid plant as its stiff limit, a wheel on ice, the steady turn's slip angle from the
curve's linear region, the energy balance, and the wheel odometry's drift."""

from __future__ import annotations

import math

import numpy as np
import pytest

from wmr_control.base.spec import ParameterError
from wmr_control.model.contact import (
    Patch,
    dugoff_force,
    parse_patch,
    parse_surface,
    surface_text,
)
from wmr_control.model.odometry import WheelOdometry
from wmr_control.model.plant import DynamicPlant, Pose, contact_forces, pack_state
from wmr_control.model.robot import RobotParams

SLIP = {"contact.model": 1}
STIFF = {**SLIP, "contact.friction": 3.0, "contact.longitudinal_stiffness": 200.0,
         "contact.cornering_stiffness": 200.0}


def _voltages(t: float) -> tuple[float, float]:
    """Straight, a right turn, a left turn, a spin on the spot (8 s)."""
    return (30, 30) if t < 2 else (36, 20) if t < 4 else (15, 35) if t < 6 else (-10, 10)


def _trace(robot: RobotParams, duration: float = 8.0, dt: float = 0.005,
           volts=_voltages) -> tuple[np.ndarray, DynamicPlant]:
    plant = DynamicPlant(robot, dt)
    rows = []
    for k in range(round(duration / 0.005)):
        plant.advance(*volts(k * 0.005), 0.005)
        s = plant.state
        rows.append((s.pose.x, s.pose.y, s.pose.theta, s.current_r, s.current_l))
    return np.array(rows), plant


def test_a_stiff_grippy_contact_reproduces_the_rigid_plant():
    """Contact 7x stiffer than the default at mu = 3: within 1 mm and 1 mrad of the rigid
    plant after 8 s of straight, turning and spinning (measured 0.57 mm, 0.72 mrad; the
    currents agree to 0.25 A of 6 (measured 0.11 A), the difference at the voltage steps, which
    the rigid plant places to 50 us and the slipping one to its 1 ms sub-step)."""
    rigid, rigid_plant = _trace(RobotParams())
    stiff, stiff_plant = _trace(RobotParams().replace(STIFF))
    diff = np.abs(rigid - stiff).max(axis=0)
    assert diff[0] < 1e-3 and diff[1] < 1e-3 and diff[2] < 1e-3
    assert diff[3] < 0.25 and diff[4] < 0.25
    # measured 0.31 %: what even this contact slips (0.2 J), the same with 100x finer steps
    assert stiff_plant.energy == pytest.approx(rigid_plant.energy, rel=0.01)
    assert stiff_plant.state.slip_energy < 0.01 * stiff_plant.energy


def test_the_rigid_plant_reads_none_of_the_contacts_parameters():
    """contact.model 0 (the default) is the paper's plant: the contact's parameters change no
    bit of it. (That it is the plant of before the contact existed, bit for bit, was checked
    against the commit before, 4753112: docs/slip.md.)"""
    a, _ = _trace(RobotParams(), duration=1.0)
    b, _ = _trace(RobotParams().replace({"contact.friction": 0.0,
                                         "contact.longitudinal_stiffness": 1.0}), duration=1.0)
    assert a.tobytes() == b.tobytes()


def test_a_wheel_on_ice_spins_up_alone_while_the_chassis_stays_put():
    """mu = 0: the right motor turns only its own rotor and wheel (``J_r``), as the unloaded
    motor's armature and shaft equations say, integrated here independently (scipy's
    ``solve_ivp``, tolerance 1e-12, from rest, breaking away at once: its torque passes
    stiction within 2 us): ``L di/dt = u - u_dz - R i - K_e w`` with the drive holding
    ``|i| <= i_max`` (6 A from 0.1 ms to 2.6 ms), ``J_r dw/dt = K_t i - b_m w - tau_c``: to 1e-3
    of the speed at 2, 5, 10 and 50 ms (measured 2.5e-4 at 2 ms, where the breakaway and the
    current limit placed to 10 us still show, 5e-9 at 50 ms); its steady speed is
    ``(K_t (u - u_dz) / R - tau_c) / (K_t K_e / R + b_m) / N`` (1e-9). The robot does not
    move."""
    from scipy.integrate import solve_ivp

    robot = RobotParams().replace({**SLIP, "contact.friction": 0.0})
    m = robot.motor
    plant = DynamicPlant(robot, 0.001, Pose(1.0, 2.0, 0.5))
    u = 24.0 - m.dead_zone

    def motor(_t, z):
        i, w = z
        di = (u - m.armature_resistance * i - m.back_emf_constant * w) / m.armature_inductance
        if i >= m.current_limit and di > 0.0:  # the drive's current limit
            di = 0.0
        return [di, (m.torque_constant * min(i, m.current_limit) - m.viscous_friction * w
                     - m.coulomb_friction) / m.rotor_inertia]

    times = (0.002, 0.005, 0.01, 0.05)
    exact = solve_ivp(motor, (0.0, 0.05), [0.0, 0.0], t_eval=times, rtol=1e-12, atol=1e-12,
                      max_step=1e-5)
    elapsed = 0.0
    for t, w in zip(times, exact.y[1], strict=True):
        plant.advance(24.0, 0.0, round(t - elapsed, 9))
        elapsed = t
        assert plant.state.motor_speed_r == pytest.approx(w, rel=1e-3), t
    steady = ((m.torque_constant * u / m.armature_resistance - m.coulomb_friction)
              / (m.torque_constant * m.back_emf_constant / m.armature_resistance
                 + m.viscous_friction) / m.gear_ratio)
    plant.advance(24.0, 0.0, 0.5)
    assert plant.wheel_speeds.right == pytest.approx(steady, rel=1e-9)
    assert plant.wheel_speeds.left == 0.0
    s = plant.state
    assert (s.pose.x, s.pose.y, s.pose.theta) == (1.0, 2.0, 0.5)
    assert plant.body_twist == (0.0, 0.0, 0.0)
    assert s.slip_energy == 0.0  # no force, no work


@pytest.mark.parametrize("motor", [{"motor.rotor_inertia": 1e-7, "motor.gear_ratio": 5.0},
                                   {"motor.rotor_inertia": 1e-6, "motor.gear_ratio": 20.0}])
def test_a_light_rotor_is_sub_stepped_to_its_own_time_and_grips_as_the_rigid_plant(motor):
    """A rotor so light that the unloaded motor rings (its mechanical time constant below the
    electrical one) once drove the robot backwards under forward voltage (its ZOH over a 1 ms
    sub-step answered a load the wrong way): the sub-step follows the motor's own time
    (``motor_substep``: 48 us and 0.15 ms here), and on grippy floor the robot moves as the
    rigid plant's, within 1 mm in 1 s of full voltage (measured 0.1 mm)."""
    rigid = DynamicPlant(RobotParams().replace(motor), 0.005)
    slip = DynamicPlant(RobotParams().replace({**motor, **SLIP}), 0.005)
    for plant in (rigid, slip):
        plant.advance(48.0, 48.0, 1.0)
    assert rigid.state.pose.x > 0.2
    assert slip.state.pose.x == pytest.approx(rigid.state.pose.x, abs=1e-3)
    assert slip.body_twist[0] == pytest.approx(rigid.body_twist[0], rel=1e-3)
    # the slip count within 1 % of the energy drawn either way (measured -0.06 % and
    # +0.55 %: the few joules a light wheel slips starting at the current limit, less the
    # scheme's own error where the limit is entered)
    assert abs(slip.state.slip_energy) < 0.01 * slip.state.energy_drawn


def test_a_rotor_too_light_for_the_step_is_refused_with_what_to_change():
    robot = RobotParams().replace({**SLIP, "motor.rotor_inertia": 1e-9})
    with pytest.raises(ParameterError, match="raise motor.rotor_inertia .* shorten the plant"):
        DynamicPlant(robot, 0.005)
    DynamicPlant(robot, 0.0005)  # a tenth of the step: 105 sub-steps, taken


def test_switching_the_contact_mid_run_keeps_the_motion_and_the_count():
    """Rigid -> slipping while driving: the chassis goes on as its wheels rolled (no jolt: the
    next 0.5 s slip less than 0.01 J); slipping -> rigid: the wheels take the chassis' motion
    (it keeps it), and the slip energy stays counted."""
    plant = DynamicPlant(RobotParams(), 0.005)
    plant.advance(30.0, 30.0, 2.0)
    rolling = plant.body_twist
    plant.reconfigure(RobotParams().replace(SLIP), 0.005)
    assert plant.body_twist == pytest.approx(rolling, abs=1e-12)
    plant.advance(30.0, 30.0, 0.5)
    assert plant.state.slip_energy < 0.01
    plant.advance(48.0, -48.0, 0.5)  # a hard spin: it slips
    slipped, sliding = plant.state.slip_energy, plant.body_twist
    assert slipped > 1.0
    plant.reconfigure(RobotParams(), 0.005)
    # the wheels grip again, turning as the chassis moves: it keeps its motion
    assert plant.body_twist[0] == pytest.approx(sliding[0], abs=1e-12)
    assert plant.body_twist[2] == pytest.approx(sliding[2], abs=1e-12)
    plant.advance(30.0, 30.0, 0.1)
    assert plant.state.slip_energy == slipped


def test_a_steady_turn_slides_outwards_by_the_linear_regions_slip_angle():
    """Constant voltages, a left turn: in steady state the axle's side force is the centripetal
    ``M omega v_x``, shared by the wheels as ``C_a v_y / |v_xj|`` (the curve's linear region:
    ``F_y = -C_a tan a``), so ``v_y = -M omega v_x / (C_a (1/|v_xr| + 1/|v_xl|))`` and each
    wheel's slip angle is ``atan(v_y / |v_xj|)``: to 5e-8 of the analytic value (measured
    8e-9, the sub-step's (omega dt)^2 terms: -0.64 mm/s at 0.50 m/s and 0.43 rad/s, a slip
    angle of -1.05 mrad)."""
    robot = RobotParams().replace(SLIP)
    plant = DynamicPlant(robot, 0.005)
    plant.advance(34.0, 22.0, 10.0)
    v_x, v_y, omega = plant.body_twist
    c, k = robot.chassis, robot.contact
    half = c.track_width / 2
    c_a = k.cornering_stiffness * robot.wheel_load()
    v_xr, v_xl = v_x + omega * half, v_x - omega * half
    assert omega > 0.3 and min(v_xr, v_xl) > k.slip_speed_floor  # a real turn, both rolling
    p, s = plant.params, pack_state(plant.state)
    f_xr, f_yr, f_xl, f_yl = contact_forces(p, s)
    mu_load = k.friction * robot.wheel_load()
    for fx, fy in ((f_xr, f_yr), (f_xl, f_yl)):
        assert math.hypot(fx, fy) < 0.5 * mu_load  # the linear region: f(lambda) = 1
    expected = -c.mass * omega * v_x / (c_a * (1 / abs(v_xr) + 1 / abs(v_xl)))
    assert v_y < 0.0  # outwards: a left turn slides the axle to the right
    assert v_y == pytest.approx(expected, rel=5e-8)
    for v_xj in (v_xr, v_xl):
        alpha = math.atan(v_y / abs(v_xj))
        assert alpha == pytest.approx(math.atan(expected / abs(v_xj)), rel=5e-8)
        assert -0.01 < alpha < -1e-4  # a few mrad on rubber


def _kinetic(robot: RobotParams, plant: DynamicPlant) -> float:
    """Chassis (centre of mass h ahead of the axle), its yaw, and both rotors (J_r at the
    shaft, the wheels included)."""
    c, m, s = robot.chassis, robot.motor, plant.state
    v_x, v_y, omega = plant.body_twist
    return (0.5 * c.mass * (v_x ** 2 + (v_y + c.com_offset * omega) ** 2)
            + 0.5 * c.inertia * omega ** 2
            + 0.5 * m.rotor_inertia * (s.motor_speed_r ** 2 + s.motor_speed_l ** 2)
            + 0.5 * m.armature_inductance * (s.current_r ** 2 + s.current_l ** 2))


@pytest.mark.parametrize("friction", [0.8, 0.2])
def test_the_energy_balance_closes(friction):
    """Electrical energy in = kinetic (and magnetic) change + the armatures' R i^2 + the
    shafts' viscous and Coulomb friction + the floor's slip losses, the losses integrated here
    from the states every 0.5 ms (trapezoid) and the slip power from the contact forces
    (``F_x (r omega - v_x) - F_y v_y`` per wheel): within 0.5 % of the energy in (measured
    0.19 % at mu 0.8, 0.16 % at 0.2: the sampling of the 0.28 ms current transients), over 4 s
    that start at full voltage (the wheels spin up at the current limit) and turn hard. The
    plant's own slip count (the forces it held) agrees within 0.5 % (measured 0.09 %,
    0.14 %)."""
    robot = RobotParams().replace({**SLIP, "contact.friction": friction})
    m, c = robot.motor, robot.chassis
    plant = DynamicPlant(robot, 0.0005)
    dt = plant.dt
    r_over_n, half = c.wheel_radius / m.gear_ratio, c.track_width / 2

    def losses() -> tuple[float, float]:
        s = plant.state
        resist = m.armature_resistance * (s.current_r ** 2 + s.current_l ** 2)
        shaft = sum(m.viscous_friction * w * w + m.coulomb_friction * abs(w)
                    for w in (s.motor_speed_r, s.motor_speed_l))
        f_xr, f_yr, f_xl, f_yl = contact_forces(plant.params, pack_state(s))
        v_x, v_y, omega = plant.body_twist
        slip = (f_xr * (r_over_n * s.motor_speed_r - v_x - omega * half)
                + f_xl * (r_over_n * s.motor_speed_l - v_x + omega * half)
                - (f_yr + f_yl) * v_y)
        return resist + shaft, slip

    start = _kinetic(robot, plant)
    lost = slipped = 0.0
    before = losses()
    for k in range(round(4.0 / dt)):
        t = k * dt
        plant.step(*((48.0, 48.0) if t < 1.5 else (40.0, 12.0) if t < 3.0 else (5.0, -30.0)))
        after = losses()
        lost += 0.5 * (before[0] + after[0]) * dt
        slipped += 0.5 * (before[1] + after[1]) * dt
        before = after
    energy_in = plant.energy
    balance = _kinetic(robot, plant) - start + lost + slipped
    assert energy_in > 50.0 and slipped > 0.2 * energy_in  # it did slip
    assert balance == pytest.approx(energy_in, rel=0.005)
    assert plant.state.slip_energy == pytest.approx(slipped, rel=0.005)


def _odometry_drift(friction: float) -> tuple[float, float, float]:
    """(true distance, dead-reckoned distance, final position error) [m] of a hard start and a
    turn, the wheel odometry (the nodes' WheelOdometry) from the wheel angles."""
    robot = RobotParams().replace({**SLIP, "contact.friction": friction})
    c = robot.chassis
    plant = DynamicPlant(robot, 0.005)
    odom = WheelOdometry(c.wheel_radius, c.track_width)
    odom.update(0, 0.0, 0.0)
    true_distance = 0.0
    last = plant.state.pose
    for k in range(1, 601):
        plant.advance(*((48.0, 48.0) if k < 300 else (44.0, 20.0)), 0.005)
        s = plant.state
        odom.update(k * 5_000_000, s.wheel_angle_r, s.wheel_angle_l)
        true_distance += math.hypot(s.pose.x - last.x, s.pose.y - last.y)
        last = s.pose
    dead = abs(s.wheel_angle_r + s.wheel_angle_l) / 2 * c.wheel_radius
    error = math.hypot(odom.pose.x - s.pose.x, odom.pose.y - s.pose.y)
    return true_distance, dead, error


def test_the_wheel_odometry_drifts_ahead_and_more_as_the_floor_gets_slippery():
    """Wheels that spin cover more ground in odometry than the robot does: the dead-reckoned
    distance exceeds the true one, and the position error grows as mu falls (measured 2.1 cm,
    11 cm, 38 cm after 3 s at mu 0.8, 0.3, 0.1)."""
    errors = []
    for friction in (0.8, 0.3, 0.1):
        true_distance, dead, error = _odometry_drift(friction)
        assert dead > true_distance
        errors.append(error)
    assert errors[0] < errors[1] < errors[2]
    assert errors[2] > 10 * errors[0]


def test_a_split_friction_floor_turns_the_robot_towards_the_slippery_side():
    """The right wheel on ice (y < 0 near the start), the left on rubber, both driven alike:
    only the left pushes, so the robot yaws to the right (omega < 0)."""
    robot = RobotParams().replace(SLIP)
    plant = DynamicPlant(robot, 0.005, surface=(Patch(0.0, y1=0.0),))
    plant.advance(20.0, 20.0, 0.5)
    assert plant.state.pose.theta < -0.05
    assert plant.wheel_speeds.right > plant.wheel_speeds.left


def test_a_timed_fault_lets_the_wheels_go_while_the_robot_coasts():
    robot = RobotParams().replace(SLIP)
    plant = DynamicPlant(robot, 0.005, surface=parse_surface("friction=0 t=1:1.5"))
    plant.advance(30.0, 30.0, 1.0)
    speed, spin = plant.body_twist[0], plant.wheel_speeds.right
    plant.advance(48.0, 48.0, 0.5)  # full voltage on ice
    assert plant.body_twist[0] == pytest.approx(speed, abs=1e-9)  # nothing pushes or brakes
    assert plant.wheel_speeds.right > 1.3 * spin
    plant.advance(30.0, 30.0, 2.0)  # grip again: back to the 30 V speed
    assert plant.wheel_speeds.right == pytest.approx(spin, rel=0.02)


def test_the_curve_is_linear_then_saturates_at_mu_load():
    c_x, c_a, floor = 7848.0, 6540.0, 0.1
    fx, fy = dugoff_force(1.001, 1.0, 0.0, 500.0, c_x, c_a, floor)
    assert fx == pytest.approx(c_x * 0.001 / 1.001) and fy == 0.0  # linear
    fx, _ = dugoff_force(3.0, 1.0, 0.0, 500.0, c_x, c_a, floor)
    assert 0.9 * 500.0 < fx < 500.0  # saturating towards mu F_z, never beyond
    fx, fy = dugoff_force(1.0, 1.0, 0.5, 500.0, c_x, c_a, floor)
    assert fx == 0.0 and -500.0 < fy < -0.9 * 500.0  # sliding sideways: against it
    assert dugoff_force(0.0, 0.0, 0.0, 500.0, c_x, c_a, floor) == (0.0, 0.0)


def test_patches_parse_print_and_refuse_with_a_reason():
    patch = parse_patch("friction=0.2 x=-1:2.5 t=10:")
    assert patch == Patch(0.2, x0=-1.0, x1=2.5, t0=10.0)
    assert parse_patch(patch.text()) == patch
    assert parse_surface(surface_text((patch, Patch(0.0)))) == (patch, Patch(0.0))
    exact = Patch(0.123456789012345, x0=1 / 3, t1=2 / 7)  # printed without rounding
    assert parse_patch(exact.text()) == exact
    for bad, why in (("x=1:2", "friction=MU is required"), ("friction=-1", "from 0 to 3"),
                     ("friction=0.2 x=2:1", "non-empty"), ("friction=0.2 x=1", "LOW:HIGH"),
                     ("friction=nan", "finite"), ("mu=0.2", "expected friction=MU"),
                     ("friction=0.2 t=1:2 t=3:4", "expected friction=MU"),
                     ("friction=1_0", "not a finite number"),
                     ("friction=\u0663", "not a finite number")):
        with pytest.raises(ParameterError, match=why):
            parse_patch(bad)


def test_a_caster_that_would_tip_the_robot_is_refused():
    with pytest.raises(ParameterError, match="tips over"):
        RobotParams().replace({**SLIP, "contact.caster_offset": 0.1})  # h = 0.15 beyond it
    with pytest.raises(ParameterError, match="tips over"):
        RobotParams().replace({**SLIP, "contact.caster_offset": -0.5})
    assert RobotParams().replace({**SLIP, "contact.caster_offset": 0.3}).wheel_load() == \
        pytest.approx(80 * 9.80665 * 0.5 / 2)


@pytest.mark.parametrize("friction", [0.4, 0.8])
def test_a_start_off_the_path_converges_on_a_floor_that_grips(friction):
    """0.5 m off the lemniscate's start, facing backwards: on wheels that slip on a floor of
    friction 0.4 or more the paper's law is back on the path (|e_l| below 1 mm over the last
    20 s of 120 s, no saturation; measured below 0.1 mm). (Below 0.4 it is not: docs/slip.md.)"""
    from wmr_control.paths.reference import make_path
    from wmr_control.sim.config import loop_config
    from wmr_control.sim.loop import run_closed_loop

    config = loop_config({**SLIP, "contact.friction": friction, "initial.x": 0.5,
                          "initial.theta": 3.1})
    s = run_closed_loop(make_path("lemniscate"), config, 120.0).series
    last = slice(round(100.0 / 0.005), None)
    assert np.abs(s["e_l"][:200]).max() > 0.1  # it did start off the path
    assert np.abs(s["e_l"][last]).max() < 1e-3
    assert np.abs(s["u_r"][last]).max() < 47.9 and np.abs(s["u_l"][last]).max() < 47.9
