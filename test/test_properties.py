"""Property-based tests (hypothesis): over wide input ranges the core's FBL, PID and plant
step give finite outputs within their limits."""

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from wmr_control.base.spec import ParameterError
from wmr_control.control.fbl import FblParams, fbl_law
from wmr_control.control.outer_laws import CONTROLLERS, outer_law
from wmr_control.control.pid import VelocityPid
from wmr_control.model.plant import DynamicPlant, Pose
from wmr_control.model.robot import RobotParams
from wmr_control.paths.reference import CarrotPoint
from wmr_control.sim.config import loop_config

coord = st.floats(-1e3, 1e3, allow_nan=False)
speed = st.floats(-5.0, 5.0, allow_nan=False)
angle = st.floats(-10.0, 10.0, allow_nan=False)
small = st.floats(-1e-9, 1e-9, allow_nan=False)

poses = st.builds(Pose, coord, coord, angle)
carrots = st.builds(CarrotPoint, st.just(0.0), coord, coord, speed, speed,
                    st.floats(-3.0, 3.0, allow_nan=False))
near = st.tuples(small, small)  # carrot offsets right on the robot


def assert_limited_as_flagged(out, limit, on_the_limit=True):
    """A pair is within the limit; a limited one scaled exactly onto it (``on_the_limit``:
    the baselines and the uniform scaling; the FBL law's catch-up cut may end below it)."""
    peak = max(abs(out.omega_r_ref), abs(out.omega_l_ref))
    assert peak <= limit * (1 + 1e-12)
    if out.limited and on_the_limit:
        assert peak == pytest.approx(limit, rel=1e-12)


@settings(max_examples=400, deadline=None)
@given(poses, carrots, st.sampled_from(sorted(CONTROLLERS)))
def test_outer_loops_are_finite_and_limited(pose, carrot, controller):
    config = loop_config({}, controller=controller)
    out = outer_law(controller, config, 0.1, 0.5, pose, carrot)
    assert all(math.isfinite(v) for v in out[:4])
    assert_limited_as_flagged(out, config.fbl.wheel_speed_limit, controller != "fbl")


@settings(max_examples=300, deadline=None)
@given(poses, near, speed, speed)
def test_fbl_is_finite_with_the_carrot_on_the_robot(pose, offset, vx, vy):
    carrot = CarrotPoint(0.0, pose.x + offset[0], pose.y + offset[1], vx, vy)
    params = FblParams(rho=0.0, catch_up_share=0.0)  # the references scaled as one
    out = fbl_law(params, 0.1, 0.5, pose, carrot)
    assert all(math.isfinite(v) for v in out[:4])
    assert_limited_as_flagged(out, params.wheel_speed_limit)
    free = fbl_law(params.replace({"fbl.wheel_speed_limit": 1e6}), 0.1, 0.5, pose, carrot)
    if out.limited and not free.limited:  # scaled by one factor: the curvature is kept
        k = params.wheel_speed_limit / max(abs(free.omega_r_ref), abs(free.omega_l_ref))
        assert (out.omega_r_ref, out.omega_l_ref) == pytest.approx(
            (k * free.omega_r_ref, k * free.omega_l_ref), rel=1e-9, abs=1e-12)
    elif not free.limited:
        assert (out.omega_r_ref, out.omega_l_ref) == (free.omega_r_ref, free.omega_l_ref)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=1, max_size=200),
       st.floats(0.0, 100.0), st.floats(0.0, 1e4), st.floats(0.0, 1.0),
       st.floats(1e-4, 0.1), st.floats(1.0, 48.0))
def test_pid_output_is_finite_and_clamped(errors, kp, ki, kd, period, limit):
    pid = VelocityPid(kp, ki, kd, period, limit)
    for e in errors:
        u = pid.update(e)
        assert math.isfinite(u) and -limit <= u <= limit


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(-1e3, 1e3, allow_nan=False),
                          st.floats(-1e3, 1e3, allow_nan=False)), min_size=1, max_size=40),
       st.floats(0.0, 0.01), st.one_of(st.just(0.0), st.floats(0.2, 12.0)), st.floats(0.0, 2.0))
def test_plant_state_stays_finite_and_within_limits(voltages, stiction, current_limit,
                                                     dead_zone):
    # current_limit: 0 (none) or enough to break away from the largest stiction drawn (a motor
    # that could never start is refused: 0.01 N m / K_t = 0.17 A)
    robot = RobotParams().replace({"motor.stiction_torque": max(stiction, 0.00337)
                                   if stiction else 0.0, "motor.current_limit": current_limit,
                                   "motor.dead_zone": dead_zone})
    plant = DynamicPlant(robot, 0.005)
    top = 1.5 * robot.max_wheel_speed * robot.motor.gear_ratio + 1.0
    for u_r, u_l in voltages:
        for _ in range(10):
            plant.step(u_r, u_l)
        s = plant.state
        values = (s.pose.x, s.pose.y, s.pose.theta, s.motor_speed_r, s.motor_speed_l,
                  s.current_r, s.current_l, s.energy)
        assert all(math.isfinite(v) for v in values)
        if current_limit:
            assert abs(s.current_r) <= current_limit + 1e-9
            assert abs(s.current_l) <= current_limit + 1e-9
        assert abs(s.motor_speed_r) <= top and abs(s.motor_speed_l) <= top


@settings(max_examples=120, deadline=None)
@given(st.lists(st.tuples(st.floats(-1e3, 1e3, allow_nan=False),
                          st.floats(-1e3, 1e3, allow_nan=False)), min_size=1, max_size=20),
       st.floats(0.0, 3.0), st.floats(0.5, 200.0), st.floats(0.5, 200.0),
       st.floats(0.01, 1.0), st.sampled_from([1e-5, 1e-3, 0.005, 0.05]),
       st.sampled_from([{}, {"chassis.mass": 0.1, "chassis.inertia": 1e-6},
                        {"chassis.mass": 1e4, "chassis.inertia": 1e6}]),
       st.sampled_from([1e-9, 1e-7, 1e-6, 1.4635e-5, 1e-3]), st.sampled_from([0.1, 5.0, 90.0,
                                                                            1e3]),
       st.sampled_from([0.01, 0.1, 1.0]))
def test_wheels_that_slip_stay_finite_and_dissipate(voltages, friction, k_x, k_a, floor, dt,
                                                    chassis, rotor, gear, radius):
    """Any contact, step, chassis (a 0.1 kg toy to a 10 t vehicle), rotor, gear and wheel
    within their bounds, any voltages: either refused at construction (a motor too fast for
    the step: ParameterError) or the state stays finite, the currents within their limit, the
    wheels below the unloaded motor's top speed, the chassis no faster than the fastest
    wheel's surface can take it and its kinetic energy below what went in. The slip count may
    dip below 0 by the scheme's own error (the force at a sub-step's end held over it), by at
    most 5 % of the energy drawn."""
    try:
        robot = RobotParams().replace({"contact.model": 1, "contact.friction": friction,
                                       "contact.longitudinal_stiffness": k_x,
                                       "contact.cornering_stiffness": k_a,
                                       "contact.slip_speed_floor": floor,
                                       "motor.rotor_inertia": rotor, "motor.gear_ratio": gear,
                                       "chassis.wheel_radius": radius, **chassis})
        plant = DynamicPlant(robot, dt)
    except ParameterError as exc:
        assert "sub-steps" in str(exc) or "never start" in str(exc), exc
        return
    m, c = robot.motor, robot.chassis
    top = 1.5 * robot.max_wheel_speed * m.gear_ratio + 1.0
    surface_top = 1.5 * robot.max_wheel_speed * c.wheel_radius + 1e-3
    steps = max(1, round(0.05 / dt))
    for u_r, u_l in voltages:
        plant.advance(u_r, u_l, steps * dt)
        s = plant.state
        v_x, v_y, omega = plant.body_twist
        values = (s.pose.x, s.pose.y, s.pose.theta, s.motor_speed_r, s.motor_speed_l,
                  s.current_r, s.current_l, s.energy, v_x, v_y, omega, s.slip_energy)
        assert all(math.isfinite(v) for v in values)
        assert abs(s.current_r) <= m.current_limit + 1e-9
        assert abs(s.current_l) <= m.current_limit + 1e-9
        assert abs(s.motor_speed_r) <= top and abs(s.motor_speed_l) <= top
        assert abs(v_x) <= surface_top
        kinetic = 0.5 * c.mass * (v_x ** 2 + (v_y + c.com_offset * omega) ** 2) + \
            0.5 * c.inertia * omega ** 2
        assert kinetic <= max(s.energy_drawn, 0.0) * 1.01 + 1e-9
        assert s.slip_energy >= -0.05 * s.energy_drawn - 1e-12
