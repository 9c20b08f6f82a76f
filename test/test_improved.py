"""The FBL variants' own claims (issue 12, 15): the curvature compensation's settled bearing and
offset on a circle, and the improved law (chord goal) ahead of every baseline."""

import math

import numpy as np
import pytest

from wmr_control.loop import loop_config, run_closed_loop, run_metrics
from wmr_control.paths import make_path

RADIUS = 1.0  # kappa = 1 / m: the paper's inward offset rho^2 kappa / 2 is 1.25 mm


def circle_run(keys: dict, plant: str = "dynamic") -> tuple[dict, np.ndarray, np.ndarray]:
    path = make_path("circle", {"circle.radius": RADIUS})
    config = loop_config(keys, plant=plant)
    s = run_closed_loop(path, config, 8.0).series
    late = s["t"] >= 4.0
    # the lateral offset from the circle, exactly (positive: inside)
    offset = RADIUS - np.hypot(s["x"][late], s["y"][late] - RADIUS)
    return s, s["e_theta"][late], offset


@pytest.mark.parametrize("plant", ["kinematic", "dynamic"])
def test_the_papers_law_cuts_a_circle_by_rho_squared_kappa_over_two(plant):
    rho = loop_config({}).fbl.rho
    _, e_theta, offset = circle_run({}, plant)
    assert np.max(np.abs(e_theta)) < 1e-6  # it drives the bearing to zero ...
    assert offset == pytest.approx(rho * rho / (2 * RADIUS), rel=0.01)  # ... and cuts inside


@pytest.mark.parametrize("plant", ["kinematic", "dynamic"])
@pytest.mark.parametrize("keys", [{"fbl.curvature_compensation": 1.0}, {"fbl.chord_goal": 1}])
def test_compensation_settles_at_the_on_path_bearing_with_no_offset(plant, keys):
    """Settled e_theta = asin(rho kappa / 2), the bearing of the carrot from a robot on the
    circle, and the rho^2 kappa / 2 offset (1.25 mm) gone (below 1 um)."""
    rho = loop_config({}).fbl.rho
    _, e_theta, offset = circle_run(keys, plant)
    assert e_theta == pytest.approx(math.asin(rho / (2 * RADIUS)), abs=1e-7)
    assert np.max(np.abs(offset)) < 1e-6


BASELINES = ("carrot", "pure_pursuit", "kanayama")


def test_the_improved_law_beats_every_baseline_on_the_mixed_path():
    """Same plant, PID, limits and start; RMS cross-track over the whole run and settled below
    every baseline's and at most a third of the best, no more voltage saturation, at most 5 %
    more energy."""
    path = make_path("mixed")
    results = {}
    for name, controller, keys in (("improved", "fbl", {"fbl.chord_goal": 1}),
                                   *((b, b, {}) for b in BASELINES)):
        config = loop_config(keys, controller=controller)
        results[name] = run_metrics(run_closed_loop(path, config, path.duration).series, config)
    ours = results.pop("improved")
    for key in ("cross_track_rms_m", "cross_track_rms_settled_m"):
        best = min(m[key] for m in results.values())
        assert ours[key] <= best / 3, key
    assert ours["voltage_saturation_share"] <= min(
        m["voltage_saturation_share"] for m in results.values())
    assert ours["energy_j"] <= 1.05 * min(m["energy_j"] for m in results.values())


def test_the_papers_law_stays_the_default():
    fbl = loop_config({}).fbl
    assert fbl.curvature_compensation == 0.0 and fbl.chord_goal == 0
