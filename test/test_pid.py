"""Inner loop: eq. 15 against the positional PID, step response, no wind-up."""

import numpy as np
import pytest

from wmr_control.base.spec import ParameterError
from wmr_control.control.pid import PidParams, VelocityPid, WheelSpeedPid
from wmr_control.model.plant import DynamicPlant, Pose
from wmr_control.model.robot import RobotParams
from wmr_control.sim.config import loop_config


def test_velocity_form_equals_the_positional_pid_while_unsaturated():
    kp, ki, kd, T = 2.0, 5.0, 0.03, 0.01
    pid = VelocityPid(kp, ki, kd, T, limit=1e9)
    rng = np.random.default_rng(3)
    errors = rng.normal(size=200)
    integral, previous = 0.0, 0.0
    for e in errors:
        integral += e
        positional = kp * e + ki * T * integral + kd / T * (e - previous)
        previous = e
        assert pid.update(e) == pytest.approx(positional, rel=1e-9, abs=1e-9)


def first_order_plant_step(pid, gain=0.5, tau=0.05, T=0.005, reference=2.0, steps=600):
    y, out = 0.0, []
    a = np.exp(-T / tau)
    for _ in range(steps):
        u = pid.update(reference - y)
        y = a * y + (1 - a) * gain * u
        out.append((y, u))
    return np.array(out)


def test_step_response_reaches_the_reference():
    pid = VelocityPid(kp=4.0, ki=80.0, kd=0.0, period=0.005, limit=48.0)
    trace = first_order_plant_step(pid)
    assert trace[-1, 0] == pytest.approx(2.0, rel=1e-4)  # integral action: no offset
    assert trace[:, 0].max() < 2.0 * 1.2  # no big overshoot


def test_output_is_clamped_and_does_not_wind_up():
    pid = VelocityPid(kp=1.0, ki=50.0, kd=0.0, period=0.01, limit=10.0)
    for _ in range(500):  # a long, large error: the output sits at the limit
        assert pid.update(100.0) == 10.0
    # The error changes sign: a wound-up positional PID would stay saturated for ~2500 samples;
    # the velocity form leaves the limit at once.
    assert pid.update(-1.0) < 10.0 - 1.0


def test_discrete_gains_include_the_sample_time():
    """ERRATA eq. 15: Ki_u = ki T and Kd_u = kd / T."""
    a = VelocityPid(1.0, 10.0, 0.1, 0.01, 100.0)
    b = VelocityPid(1.0, 10.0, 0.1, 0.001, 100.0)
    assert (a.q0, a.q1, a.q2) == pytest.approx((1 + 0.1 + 10, 1 + 20, 10))
    assert (b.q0, b.q1, b.q2) == pytest.approx((1 + 0.01 + 100, 1 + 200, 100))


def test_wheel_pair_and_nan():
    pair = WheelSpeedPid(PidParams(), 48.0)
    u_r, u_l = pair.update(5.0, -5.0, 0.0, 0.0)
    assert u_r == -u_l and u_r > 0
    with pytest.raises(ValueError, match="finite"):
        pair.update(float("nan"), 0.0, 0.0, 0.0)


def test_lowering_the_limit_clamps_the_held_output_at_once():
    """configure() with a lower limit: u(k-1) is clamped then, so the very next output (a
    zero error: du = 0) is within the new limit and a later error builds from the new limit."""
    pid = VelocityPid(kp=0.0, ki=50.0, kd=0.0, period=0.01, limit=24.0)  # du = ki T e
    for _ in range(100):
        pid.update(100.0)
    assert pid.u == 24.0
    pid.configure(0.0, 50.0, 0.0, 0.01, 12.0)
    assert pid.u == 12.0 and pid.saturated
    assert pid.update(0.0) == 12.0
    assert pid.update(-2.0) == pytest.approx(12.0 - 0.5 * 2.0)  # from 12 V, not from 24 V


def test_one_wheel_pair_type_from_the_core_to_the_joint_state():
    """WheelPair is (right, left) by name everywhere; JointState arrays are left first."""
    from wmr_control.base.wheels import WheelPair, wheel_pair
    from wmr_control.model.plant import DynamicPlant
    from wmr_control.model.robot import RobotParams
    from wmr_control.model.sensors import NoiseParams, SensorNoise
    from wmr_control.nodes.messages import wheel_msg

    u = WheelSpeedPid(PidParams(), 48.0).update(5.0, -5.0, 0.0, 0.0)
    assert isinstance(u, WheelPair) and u.right > 0 > u.left
    plant = DynamicPlant(RobotParams())
    plant.advance(20.0, 10.0, 0.5)
    speeds = plant.wheel_speeds
    assert isinstance(speeds, WheelPair) and speeds.right > speeds.left > 0
    assert isinstance(plant.wheel_torques, WheelPair)
    msg = wheel_msg(None, velocity=speeds)
    assert list(msg.velocity) == [speeds.left, speeds.right]
    assert list(msg.name) == ["left_wheel_joint", "right_wheel_joint"]
    assert wheel_pair(msg.name, msg.velocity, "velocity")[0] == speeds
    assert WheelPair.from_joint_order(msg.velocity) == speeds
    assert SensorNoise(NoiseParams()).wheel_speeds(speeds) == speeds
    noisy = SensorNoise(NoiseParams(wheel_speed_std=1e-3, seed=4)).wheel_speeds(speeds)
    assert isinstance(noisy, WheelPair) and noisy.right == pytest.approx(speeds.right, abs=0.01)
    assert noisy.left == pytest.approx(speeds.left, abs=0.01) and noisy != speeds


def wheel_speed_loop(params: PidParams, steps: int = 400) -> np.ndarray:
    """The full dynamic plant (eq. 4-6: inductance, friction, current limit) driven by eq. 15
    towards 3 rad/s on both wheels: the voltages applied to the right wheel."""
    plant = DynamicPlant(RobotParams(), 0.001, Pose())
    pid = WheelSpeedPid(params, 48.0)
    out = []
    for _ in range(steps):
        u_r, u_l = pid.update(3.0, 3.0, *plant.wheel_speeds)
        plant.advance(u_r, u_l, params.period)
        out.append(u_r)
    return np.array(out)


def test_the_stability_check_is_where_the_plant_starts_to_chatter():
    """The bound the check computes from the linearised wheel modes (kp < 43.3 V s/rad for the
    default robot) against the nonlinear plant: at the largest kp accepted the voltage
    settles; the full plant (with the armature inductance the check leaves out) starts to ring
    between the limits at 47.7, so the check is on the safe side, by 10 % (15 % allowed)."""
    lo, hi = 12.0, 100.0  # the bound, by the check itself
    while hi - lo > 0.01:
        mid = (lo + hi) / 2
        try:
            loop_config({"pid.kp": mid})
            lo = mid
        except ParameterError:
            hi = mid
    assert lo == pytest.approx(43.3, abs=0.1)
    settles = wheel_speed_loop(PidParams(kp=lo))
    rings = wheel_speed_loop(PidParams(kp=1.15 * lo))
    assert np.ptp(settles[-100:]) < 0.1  # V, over the last 0.5 s
    assert np.ptp(rings[-100:]) > 10.0 and np.all(np.diff(np.sign(np.diff(rings[-100:]))) != 0)
