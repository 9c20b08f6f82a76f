"""The closed loop on the full plant, and the metrics computed from its time series."""

import math

import numpy as np
import pytest

from wmr_control.analysis.metrics import cross_track_distances, tracking_metrics
from wmr_control.base.spec import ParameterError
from wmr_control.paths.reference import make_path
from wmr_control.sim.config import LoopConfig, loop_config
from wmr_control.sim.loop import run_closed_loop


def test_cross_track_distance_to_a_circle():
    path = make_path("circle")
    line = path.polyline(path.default_duration)
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1, 5, size=(200, 2))
    expected = np.abs(np.hypot(pts[:, 0], pts[:, 1] - path.radius) - path.radius)
    assert cross_track_distances(line, pts) == pytest.approx(expected, abs=2e-6)


@pytest.mark.parametrize("name, cross_track", [("lemniscate", 1.5e-3), ("mixed", 1.2e-3)])
def test_closed_loop_tracks_the_paper_experiments(name, cross_track):
    """20 s of each: RMS cross-track within ~20 % of what it measures (1.27 mm, 0.97 mm; the
    README's 1.2 / 1.1 mm over the whole runs), |e_l| below 0.1 mm after the start (measured
    17 um, 42 um) and no saturated voltage after it (peaks 25 V, 40 V of 48 V)."""
    path = make_path(name)
    config = LoopConfig()
    result = run_closed_loop(path, config, 20.0)
    s = result.series
    assert all(np.all(np.isfinite(v)) for v in s.values())
    m = tracking_metrics(s, config.robot, config.fbl.wheel_speed_limit)
    exact = tracking_metrics(s, config.robot, config.fbl.wheel_speed_limit, path.polyline(20.0))
    # the carrot's 5 ms trace is as good a geometric path as the exact 5 mm polyline
    assert m["cross_track_rms_m"] == pytest.approx(exact["cross_track_rms_m"], abs=2e-6)
    assert m["cross_track_rms_m"] < cross_track
    late = s["t"] > 2.0
    assert np.max(np.abs(s["e_l"][late])) < 1e-4
    for u in (s["u_r"][late], s["u_l"][late]):
        assert np.max(np.abs(u)) < config.robot.motor.supply_voltage  # never saturated
    # metrics' energy from the samples agrees with the plant's own count
    assert m["energy_j"] == pytest.approx(result.energy_j, rel=0.02)


def test_run_is_deterministic():
    path = make_path("square")
    a = run_closed_loop(path, LoopConfig(), 10.0).series
    b = run_closed_loop(path, LoopConfig(), 10.0).series
    assert all(np.array_equal(a[k], b[k]) for k in a)


def test_outer_loop_can_run_slower_than_the_inner_one():
    path = make_path("circle")
    config = loop_config({"fbl.rate": 50.0})
    s = run_closed_loop(path, config, 2.0).series
    refs = s["omega_r_ref"][1:401]
    # references change only every fourth inner step
    changes = np.flatnonzero(np.diff(refs))
    assert len(changes) >= 90  # 100 new references in 400 steps (some may repeat a value)
    assert np.all((changes + 1) % 4 == 3)


def test_loop_config_validation():
    with pytest.raises(ParameterError, match="whole multiple"):
        loop_config({"fbl.rate": 150.0})
    with pytest.raises(ParameterError, match="unknown parameter"):
        loop_config({"pid.kq": 1.0})
    assert loop_config({"initial.theta": math.pi}).initial.theta == math.pi


def test_a_state_that_stops_being_finite_is_an_error_not_a_result(monkeypatch):
    """The step-by-step loop (here: another outer loop than FBL) checks the plant's state."""
    from wmr_control.model.plant import DynamicPlant
    from wmr_control.sim.config import SimulationError

    advance = DynamicPlant.advance

    def failing_advance(self, u_r, u_l, duration):
        advance(self, u_r, u_l, duration)
        if self.state.time > 0.5:
            self.state.current_r = math.nan  # what a broken discretisation gave
    monkeypatch.setattr(DynamicPlant, "advance", failing_advance)
    with pytest.raises(SimulationError, match=r"t = 0\.(495|5)\d* s"):
        run_closed_loop(make_path("circle"), loop_config({}, controller="carrot"), 2.0)


def test_the_compiled_loop_stops_at_the_first_step_that_is_not_finite(monkeypatch):
    """The compiled loop (FBL on the dynamic plant) says when and why: a carrot that is NaN
    from t > 0.5 s makes the wheel-speed errors NaN at the first step after it."""
    from wmr_control.paths.reference import Circle
    from wmr_control.sim.config import SimulationError

    sample_many = Circle.sample_many

    def broken_after_half_a_second(self, times):
        out = sample_many(self, times)
        out[np.arange(len(times)) * 0.005 > 0.5] = math.nan
        return out
    monkeypatch.setattr(Circle, "sample_many", broken_after_half_a_second)
    with pytest.raises(SimulationError,
                       match=r"t = 0\.505 s \(PID error must be finite, got nan\)"):
        run_closed_loop(make_path("circle"), LoopConfig(), 2.0)


def test_the_compiled_loop_checks_the_plants_state():
    """A state that turns non-finite within a step stops the compiled loop at that step."""
    from wmr_control.model.plant import S_I_R, S_TIME, STATE_SIZE, pack_state
    from wmr_control.sim.loop import ClosedLoop, fbl_dynamic_loop

    loop = ClosedLoop(make_path("circle"), LoopConfig())
    state = pack_state(loop.plant.state)
    data = np.zeros((3, 20))
    pid = np.array([loop.pid.right.q0, loop.pid.right.q1, loop.pid.right.q2, 48.0])
    gains = np.array([-40.0, -60.0, 0.05, 0.01, 0.1, 0.0, 0.0, 0.1, 8.0, 0.5, 0.1, 0.4])
    carrot = np.array([[0.05, 0.0, 0.5, 0.0, 0.0]] * 3)
    args = (carrot, 0.005, 1, gains, np.zeros(6), pid, np.zeros(6), 0)
    plant = (loop.plant.params, loop.plant.systems, loop.plant.spans, np.zeros((3, STATE_SIZE)),
             1, 2, 0)
    assert fbl_dynamic_loop(data, 0, 3, *args, state, *plant) == (-1, 0, 0.0)
    assert state[S_TIME] == pytest.approx(0.015)
    state[S_I_R] = math.inf
    k, why, _ = fbl_dynamic_loop(data, 0, 3, *args, state, *plant)
    assert (k, why) == (0, 5)  # _NOT_FINITE at the first step


@pytest.mark.parametrize("values, duration, words", [
    ({}, math.inf, "finite, positive"),
    ({}, math.nan, "finite, positive"),
    ({}, 0.0, "finite, positive"),
    ({}, 1e12, "control steps"),
    ({"sim.physics_dt": 1e-5}, 200.0, "plant steps"),
])
def test_a_runs_cost_is_bounded_up_front(values, duration, words):
    with pytest.raises(ParameterError, match=words):
        run_closed_loop(make_path("line"), loop_config(values), duration)


def test_the_largest_allowed_run_is_accepted_by_the_cost_check():
    from wmr_control.sim.config import MAX_SAMPLES, check_run_cost

    config = LoopConfig()
    check_run_cost(config, MAX_SAMPLES * config.pid.period)
    with pytest.raises(ParameterError):
        check_run_cost(config, (MAX_SAMPLES + 1) * config.pid.period)


@pytest.mark.parametrize("path, values, faults", [
    ("square", {"motor.current_limit": 0.5, "sim.physics_dt": 0.001}, None),
    ("lemniscate", {"fbl.chord_goal": 1, "corner.min_radius": 1.0}, None),
    ("circle", {"motor.dead_zone": 2.0}, {"dead_motor": "left", "plant": {"chassis.mass": 120}}),
])
def test_the_compiled_loop_gives_the_step_by_step_loops_rows(path, values, faults):
    """run_closed_loop's compiled loop and ClosedLoop.step (what the nodes do, block by block:
    Path.sample, fbl_law, WheelSpeedPid.update, DynamicPlant.advance) give the same rows and
    energy, bit for bit, with current saturation, stick-slip and the dead zone all acting."""
    from wmr_control.analysis.series import COLUMNS
    from wmr_control.sim.config import Faults
    from wmr_control.sim.loop import ClosedLoop

    config = loop_config(values)
    fault = Faults(**faults) if faults else None
    compiled = run_closed_loop(make_path(path), config, 6.0, faults=fault)
    loop = ClosedLoop(make_path(path), config, fault)
    assert loop.compiled
    rows, modes = [], set()
    for _ in range(len(compiled.series["t"])):
        rows.append(loop.step())
        s = loop.plant.state
        modes.update(name for name, on in (("saturated", s.sat_r or s.sat_l),
                                           ("stuck", s.stuck_r or s.stuck_l)) if on)
    stepped = np.array(rows)
    for j, column in enumerate(COLUMNS):
        np.testing.assert_array_equal(compiled.series[column], stepped[:, j], err_msg=column)
    assert compiled.energy_j == loop.plant.energy
    if path == "square":
        assert modes == {"saturated", "stuck"}
        assert np.any(np.abs(stepped[:, COLUMNS.index("u_r")]) <= config.robot.motor.dead_zone)
