"""Baseline outer loops against cases with known answers, and the improved FBL variant."""

import math

import numpy as np
import pytest

from wmr_control.analysis.metrics import tracking_metrics
from wmr_control.base.spec import ParameterError
from wmr_control.control.fbl import FblParams
from wmr_control.control.outer_laws import (
    CarrotParams,
    KanayamaParams,
    PurePursuitParams,
    carrot_law,
    kanayama_law,
    pure_pursuit_law,
    wheel_references,
)
from wmr_control.model.plant import KinematicPlant, Pose
from wmr_control.model.robot import RobotParams
from wmr_control.paths.reference import CarrotPoint, make_path
from wmr_control.sim.config import loop_config
from wmr_control.sim.loop import run_closed_loop

R, B = 0.1, 0.5
LIMIT = FblParams(wheel_speed_limit=100.0)


def kinematic_run(law, params, path, start, seconds, dt=0.005):
    plant = KinematicPlant(RobotParams(), dt, start)
    poses = []
    for k in range(int(seconds / dt)):
        out = law(params, LIMIT, R, B, plant.state.pose, path.sample(k * dt))
        plant.advance(out.omega_r_ref, out.omega_l_ref, dt)
        poses.append((k * dt, plant.state.pose.x, plant.state.pose.y, plant.state.pose.theta))
    return np.array(poses)


def test_wheel_references_invert_eq_1_2():
    w_r, w_l, limited = wheel_references(0.4, 0.8, R, B, 100.0)
    assert not limited
    assert (R / 2 * (w_r + w_l), R / B * (w_r - w_l)) == pytest.approx((0.4, 0.8))


def test_pure_pursuit_converges_onto_a_straight_line():
    """Coulter's arc through the goal point brings the robot onto the line and along it."""
    trace = kinematic_run(pure_pursuit_law, PurePursuitParams(), make_path("line"),
                          Pose(0.0, 0.3, 0.4), 20.0)
    late = trace[trace[:, 0] > 15.0]
    assert np.max(np.abs(late[:, 2])) < 1e-3  # y -> 0
    assert np.max(np.abs(late[:, 3])) < 1e-3  # heading along the line
    assert np.max(np.abs(trace[:, 2])) < 0.32  # no swing wider than the start offset


def test_classic_carrot_converges_onto_a_straight_line():
    trace = kinematic_run(carrot_law, CarrotParams(), make_path("line"), Pose(0.0, -0.2, 0.0),
                          10.0)
    assert np.max(np.abs(trace[trace[:, 0] > 6.0][:, 2])) < 1e-3


def test_kanayama_posture_error_decays_on_the_kinematic_plant():
    """Kanayama et al. prove the posture error converges for v_r > 0: it does, on a circle."""
    path = make_path("circle")
    trace = kinematic_run(kanayama_law, KanayamaParams(), path, Pose(0.3, -0.2, 0.5), 12.0)
    err = []
    for t, x, y, th in trace:
        c = path.sample(t + 0.005)
        err.append(math.hypot(c.x - x, c.y - y) + abs(math.remainder(c.heading - th, math.tau)))
    err = np.array(err)
    assert err[0] > 0.3 and err[-1] < 1e-3
    assert np.all(err[::200][1:] < err[::200][:-1] + 1e-6)  # decreasing, second by second


def test_kanayama_uses_the_reference_turn_rate():
    """On the path, aligned, the law returns the reference motion exactly (feed-forward)."""
    c = CarrotPoint(0.0, 1.0, 2.0, 0.3, 0.4, 0.25)
    out = kanayama_law(KanayamaParams(), LIMIT, R, B, Pose(1.0, 2.0, c.heading), c)
    v, omega = R / 2 * (out.omega_r_ref + out.omega_l_ref), R / B * (
        out.omega_r_ref - out.omega_l_ref)
    assert (v, omega) == pytest.approx((0.5, 0.25))


def test_curvature_compensation_beats_the_paper_on_the_lemniscate():
    path = make_path("lemniscate")
    results = {}
    for label, keys in (("paper", {}), ("improved", {"fbl.curvature_compensation": 1.0})):
        config = loop_config(keys)
        series = run_closed_loop(path, config, 45.0).series  # one full cycle
        results[label] = tracking_metrics(series, config.robot, config.fbl.wheel_speed_limit)
    paper, improved = results["paper"], results["improved"]
    assert improved["cross_track_rms_m"] <= 0.1 * paper["cross_track_rms_m"]
    assert improved["voltage_saturation_share"] <= paper["voltage_saturation_share"]
    assert loop_config({}).fbl.curvature_compensation == 0.0  # the paper stays the default


def test_every_controller_runs_the_dynamic_plant():
    path = make_path("mixed")
    for controller in ("fbl", "carrot", "pure_pursuit", "kanayama"):
        config = loop_config({}, controller=controller)
        s = run_closed_loop(path, config, 8.0).series
        m = tracking_metrics(s, config.robot, config.fbl.wheel_speed_limit)
        assert m["cross_track_rms_m"] < 0.01, controller
    with pytest.raises(ParameterError, match="controller"):
        loop_config({}, controller="mpc")
