"""Honest metrics (issue 12, 15): cross-track is the lateral distance to the path, behind its
start too; sparse polylines; the saturation share against the PID's clamp; settled figures."""

import math

import numpy as np
import pytest

from wmr_control.analysis.metrics import cross_track_distances, tracking_metrics
from wmr_control.analysis.series import COLUMNS
from wmr_control.paths.reference import make_path
from wmr_control.sim.config import loop_config
from wmr_control.sim.loop import run_closed_loop


def test_a_robot_behind_the_start_is_measured_by_its_lateral_offset():
    path = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.5]])
    behind = np.array([[-0.05, 0.002], [-0.3, -0.01], [2.0 + 0.2 * 2 / math.sqrt(5),
                                                        0.5 + 0.2 / math.sqrt(5) + 0.003]])
    # behind the start: against the first segment's line; past the end: the last segment's
    lateral = [0.002, 0.01, 0.003 * 2 / math.sqrt(5)]
    assert cross_track_distances(path, behind) == pytest.approx(lateral, rel=1e-9)


def test_a_path_crossing_its_own_start_still_measures_behind_the_start():
    """A figure eight's other branch passes near the start: the tangent line is checked anyway."""
    s = np.linspace(0.0, 1.0, 400)
    branch = np.column_stack([0.03 + s, 0.03 + s])  # the start, heading 45 deg
    other = np.column_stack([0.5 - s, -0.5 + s])[::-1]  # a later branch through the origin
    line = np.concatenate([branch, other])
    robot = np.array([[0.01, 0.0101]])  # 2.8 cm behind the start, 0.07 mm off its line
    assert cross_track_distances(line, robot)[0] == pytest.approx(1e-4 / math.sqrt(2), rel=1e-6)


def test_a_sparse_polyline_is_measured_to_its_nearest_segment():
    """Four vertices: the vertex nearest a point need not end the segment nearest to it."""
    line = np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 1.0], [0.2, 1.0]])
    pts = np.array([[5.0, 0.4], [5.0, 0.7], [9.5, 0.5], [3.0, -0.2]])
    assert cross_track_distances(line, pts) == pytest.approx([0.4, 0.3, 0.5, 0.2], abs=1e-12)


def _series(n: int, **columns: float) -> dict[str, np.ndarray]:
    s = {c: np.zeros(n) for c in COLUMNS}
    s["t"] = np.arange(n) * 0.01
    s["x"] = s["x_ref"] = np.arange(n) * 0.001
    for key, value in columns.items():
        s[key] = np.full(n, value)
    return s


def test_the_voltage_saturation_share_counts_the_pids_clamp_below_the_supply():
    config = loop_config({"pid.voltage_limit": 24.0})
    limit = config.pid.output_limit(config.robot.motor.supply_voltage)
    assert limit == 24.0
    s = _series(100)
    s["u_r"][:25] = 24.0  # a quarter of the run at the clamp, never near the 48 V supply
    m = tracking_metrics(s, config.robot, 8.0, voltage_limit=limit)
    assert m["voltage_saturation_share"] == pytest.approx(0.25)
    assert tracking_metrics(s, config.robot, 8.0)["voltage_saturation_share"] == 0.0


def test_settled_figures_leave_out_the_start():
    config = loop_config({"initial.lead": 0.0, "initial.ramp": 0.0})  # the paper's start
    path = make_path("line")
    s = run_closed_loop(path, config, 6.0).series
    m = tracking_metrics(s, config.robot, config.fbl.wheel_speed_limit, settle=2.0)
    late = s["t"] >= 2.0
    assert m["settle_s"] == 2.0
    assert m["e_l_max_m"] == pytest.approx(config.fbl.rho)  # the start falls back by rho
    assert m["e_l_max_settled_m"] == pytest.approx(np.max(np.abs(s["e_l"][late])))
    assert m["e_l_max_settled_m"] < 1e-6
    assert m["voltage_saturation_share"] > 0.0 == m["voltage_saturation_share_settled"]
