"""The FBL variants' own claims: the curvature compensation's settled bearing and
offset on a circle, and the improved law (chord goal) ahead of every baseline."""

import math

import numpy as np
import pytest

from wmr_control.paths.reference import make_path
from wmr_control.sim.config import loop_config
from wmr_control.sim.loop import run_closed_loop, run_metrics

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


def test_the_improved_law_starts_without_a_spin_and_within_five_percent_energy():
    """The default circle (kappa = 0.5 / m) from the default start (robot heading at the carrot,
    the carrot speeding up from rest): no reverse wheel-speed reference and no saturated
    voltage in the first second, and energy within 5 % of follow-the-carrot's. Before the
    chord goal was blended in with the carrot's speed, the wheels were commanded -1.8 rad/s and
    the currents sat at the 6 A limit for 30 ms: +6.3 % energy."""
    path = make_path("circle")
    energy = {}
    for controller, keys in (("fbl", {"fbl.chord_goal": 1}), ("carrot", {})):
        config = loop_config(keys, controller=controller)
        s = run_closed_loop(path, config, path.duration).series
        energy[controller] = run_metrics(s, config)["energy_j"]
        first = s["t"] < 1.0
        assert min(s["omega_r_ref"][first].min(), s["omega_l_ref"][first].min()) >= 0.0
        limit = config.robot.motor.supply_voltage
        assert np.abs(np.r_[s["u_r"][first], s["u_l"][first]]).max() < limit
    assert energy["fbl"] <= 1.05 * energy["carrot"]


def test_the_chord_goal_is_continuous_in_the_carrot_speed():
    """At rest the improved law is the paper's; it is blended in proportionally up to
    fbl.goal_blend_speed and fully on from there (no switch at a speed of 1e-9 m/s)."""
    from wmr_control.control.fbl import FblParams, fbl_law
    from wmr_control.model.plant import Pose
    from wmr_control.paths.reference import CarrotPoint

    r, b = 0.1, 0.4
    pose = Pose(0.0, 0.0, 0.3)
    paper = FblParams()
    improved = FblParams(chord_goal=1)
    blend = improved.goal_blend_speed

    def carrot(speed: float) -> CarrotPoint:  # 5 cm ahead, heading 0.5 rad, kappa 2 / m
        return CarrotPoint(0.0, 0.05, 0.02, speed * math.cos(0.5), speed * math.sin(0.5),
                           2.0 * speed)

    at_rest = fbl_law(paper, r, b, pose, carrot(0.0))
    creeping = fbl_law(improved, r, b, pose, carrot(1e-6))
    assert creeping.omega_r_ref == pytest.approx(at_rest.omega_r_ref, abs=1e-3)
    assert creeping.omega_l_ref == pytest.approx(at_rest.omega_l_ref, abs=1e-3)
    full = fbl_law(improved.replace({"fbl.goal_blend_speed": 0.0}), r, b, pose,
                   carrot(blend))
    assert fbl_law(improved, r, b, pose, carrot(blend)) == full
    half = fbl_law(improved, r, b, pose, carrot(0.5 * blend))
    paper_half = fbl_law(paper, r, b, pose, carrot(0.5 * blend))
    unblended = fbl_law(improved.replace({"fbl.goal_blend_speed": 0.0}), r, b, pose,
                        carrot(0.5 * blend))
    assert min(paper_half.omega_r_ref, unblended.omega_r_ref) < half.omega_r_ref < max(
        paper_half.omega_r_ref, unblended.omega_r_ref)
