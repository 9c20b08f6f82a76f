"""Wheels that slip in the batch runs: the slip energy and the wheel odometry's drift in a run's
metrics, the floor's patches (``--surface``), the controllers on wheel odometry, sweeps over
the contact keys."""

import math

import numpy as np
import pytest

from wmr_control.analysis.metrics import SLIP_METRICS, odometry_metrics
from wmr_control.model.odometry import WheelOdometry, dead_reckon, wheel_angles
from wmr_control.model.plant import Pose
from wmr_control.paths.reference import make_path
from wmr_control.sim.config import loop_config
from wmr_control.sim.loop import reports_slip, run_closed_loop, run_metrics

SLIP = {"contact.model": 1}


def slip_run(values: dict, duration: float = 6.0, path: str = "line", **kw):
    config = loop_config({**SLIP, **values}, **kw)
    result = run_closed_loop(make_path(path), config, duration)
    return config, result, run_metrics(result.series, config,
                                       slip_energy_j=result.slip_energy_j)


# Dead reckoning from a run's series ---------------------------------------------------------

def test_dead_reckon_is_wheel_odometry_sample_by_sample():
    """The vectorised dead reckoning gives WheelOdometry.update's poses, turning through
    +-pi several times and skipping an encoder jump as it does."""
    rng = np.random.default_rng(3)
    n = 3000
    stamps = np.cumsum(rng.integers(1_000_000, 9_000_000, n))  # 1-9 ms apart
    phi_r = np.cumsum(rng.normal(0.04, 0.03, n))
    phi_l = np.cumsum(rng.normal(0.01, 0.03, n))
    phi_r[1700:] += 50.0  # an encoder reset: ignored, re-anchored
    start = Pose(1.0, -2.0, 3.0)
    odo = WheelOdometry(0.1, 0.5, Pose(start.x, start.y, start.theta))
    expected = []
    for k in range(n):
        odo.update(int(stamps[k]), float(phi_r[k]), float(phi_l[k]))
        expected.append((odo.pose.x, odo.pose.y, odo.pose.theta))
    expected = np.array(expected)
    got = dead_reckon(stamps, phi_r, phi_l, 0.1, 0.5, start)
    assert odo.resets == 1
    assert np.ptp(np.unwrap(expected[:, 2])) > 4 * math.pi  # several turns
    np.testing.assert_allclose(got[:, :2], expected[:, :2], rtol=0, atol=1e-9)
    turn = np.angle(np.exp(1j * (got[:, 2] - expected[:, 2])))
    assert np.max(np.abs(turn)) < 1e-9
    assert np.all((-math.pi < got[:, 2]) & (got[:, 2] <= math.pi))
    with pytest.raises(ValueError, match="increasing"):
        dead_reckon(stamps[::-1], phi_r, phi_l, 0.1, 0.5)


def test_wheel_angles_are_the_trapezoid_of_the_speeds():
    """Exact for a speed linear in time: a t + b t^2 / 2."""
    t = np.linspace(0.0, 2.0, 401)
    np.testing.assert_allclose(wheel_angles(t, 3.0 + 0.5 * t), 3.0 * t + 0.25 * t * t,
                               rtol=0, atol=1e-12)


def test_a_rigid_runs_wheel_odometry_is_the_truth_and_its_metrics_are_as_before():
    """Without slip the plant moves by the arc of its mean wheel speeds, which is what the
    odometry integrates: drift ~1e-7 m over 120 m (left by the steps refined where the motors
    break away). A rigid run reports no slip metrics (its outputs stay as they were)."""
    config = loop_config({})
    result = run_closed_loop(make_path("lemniscate"), config, 360.0)
    drift = odometry_metrics(result.series, config.robot)
    assert drift["distance_m"] == pytest.approx(122.0, abs=1.0)
    assert drift["wheel_odom_drift_max_m"] < 1e-6
    assert abs(drift["wheel_odom_distance_m"] - drift["distance_m"]) < 1e-6
    assert result.slip_energy_j == 0.0
    assert not reports_slip(config)
    metrics = run_metrics(result.series, config)
    assert not set(SLIP_METRICS) & set(metrics)


def test_slipping_wheels_drift_the_odometry_longer_than_the_path():
    """On the line (accelerating for 1 s, then 0.5 m/s): rigid drift ~1e-7 m; on a floor of
    friction 0.3 the wheels' traction slip (C_x kappa = F_x) already drifts 0.6 mm, the
    odometry 0.6 mm ahead of the truth; on 0.03 the traction saturates and the wheels spin:
    1.0 m of drift, the odometry 3.71 m for 2.69 m travelled, and 16.6 J dissipated by the
    sliding (0.027 J on 0.3)."""
    rigid = loop_config({})
    truth = odometry_metrics(run_closed_loop(make_path("line"), rigid, 6.0).series, rigid.robot)
    _, grippy, firm = slip_run({"contact.friction": 0.3})
    _, _, icy = slip_run({"contact.friction": 0.03})
    assert tuple(firm)[-len(SLIP_METRICS):] == SLIP_METRICS
    assert truth["wheel_odom_drift_m"] < 1e-6
    assert 3e-4 < firm["wheel_odom_drift_m"] < 1e-3
    assert icy["wheel_odom_drift_m"] > 0.5
    for m in (firm, icy):
        assert m["wheel_odom_distance_m"] > m["distance_m"]  # the wheels turned more
        assert m["wheel_odom_distance_m"] - m["distance_m"] == pytest.approx(
            m["wheel_odom_drift_m"], rel=0.05)  # on a line the drift is that difference
    assert icy["wheel_odom_distance_m"] > 1.3 * icy["distance_m"]
    assert 0.0 < firm["slip_energy_j"] < 0.1 < 10.0 < icy["slip_energy_j"]
    assert grippy.slip_energy_j == firm["slip_energy_j"]


def test_the_compiled_loop_gives_the_step_by_step_loops_slip_energy():
    """The slip energy comes out of the compiled run as its energy does: as ClosedLoop.step
    counts it, bit for bit."""
    from wmr_control.sim.loop import ClosedLoop

    config, result, _ = slip_run({"contact.friction": 0.05}, 3.0)
    loop = ClosedLoop(make_path("line"), config)
    assert loop.compiled
    for _ in range(len(result.series["t"])):
        loop.step()
    assert result.slip_energy_j == loop.plant.state.slip_energy > 1.0
    assert result.energy_j == loop.plant.energy
