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
    assert icy["wheel_odom_distance_m"] > 1.2 * icy["distance_m"]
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


# The floor: --surface ------------------------------------------------------------------------

def speed(series: dict) -> np.ndarray:
    return np.hypot(np.gradient(series["x"], series["t"]), np.gradient(series["y"], series["t"]))


def test_a_timed_fault_without_friction_leaves_the_robot_coasting():
    """``friction=0 t=2:3`` on the line while the carrot accelerates (ramp 5 s): no force on
    the wheels, so the robot keeps its 0.200 m/s through the window (Newton's first law; on
    grip it goes from 0.20 to 0.30 m/s) while the PID, the robot falling behind, spins the
    wheels up from 2.0 to 4.8 rad/s; grip back at 3 s, it catches up."""
    from wmr_control.model.contact import parse_patch

    values = {**SLIP, "initial.ramp": 5.0}
    fault = loop_config(values, surface=(parse_patch("friction=0 t=2:3"),))
    grip = loop_config(values)
    s = run_closed_loop(make_path("line"), fault, 5.0).series
    g = run_closed_loop(make_path("line"), grip, 5.0).series
    t = s["t"]
    window = (t > 2.005) & (t < 2.995)
    before, last = np.flatnonzero(t <= 2.0)[-1], np.flatnonzero(window)[-1]
    v, v_grip = speed(s), speed(g)
    assert np.ptp(v[window]) < 1e-3 and v[window].max() < v[before] + 1e-3
    assert v_grip[last] - v_grip[before] > 0.09  # on grip it accelerates
    # the wheels speed up (unloaded, the PID tuned for the chassis' inertia rings at the
    # sampling frequency: every other sample 4.8 and 6.2 rad/s at the window's end)
    assert np.mean(s["omega_r"][last - 19:last + 1]) - s["omega_r"][before] > 2.5
    for c in ("x", "omega_r", "u_r"):  # the same run up to the fault
        np.testing.assert_array_equal(s[c][t < 2.0], g[c][t < 2.0])


def test_a_patch_of_ice_acts_only_where_it_is():
    """``friction=0.03 x=0.1:`` across the line: the run is the run on grip, bit for bit,
    until the wheels reach x = 0.1 m, then, the robot still accelerating, they slip: more
    slip energy, the odometry drifts. (Within the curve's linear part, below half of mu F_z,
    the force does not depend on mu: a patch of ice at x = 1 m, where the robot cruises,
    changes nothing.)"""
    from wmr_control.model.contact import parse_patch

    ice = loop_config(SLIP, surface=(parse_patch("friction=0.03 x=0.1:"),))
    grip = loop_config(SLIP)
    a = run_closed_loop(make_path("line"), ice, 6.0)
    b = run_closed_loop(make_path("line"), grip, 6.0)
    off = a.series["x"] < 0.1 - 0.005
    assert off.sum() > 100
    for c in ("x", "omega_r", "u_l"):
        np.testing.assert_array_equal(a.series[c][off], b.series[c][off])
        assert not np.array_equal(a.series[c], b.series[c])
    assert a.slip_energy_j > 2 * b.slip_energy_j
    m = run_metrics(a.series, ice, slip_energy_j=a.slip_energy_j)
    assert m["wheel_odom_drift_m"] > 10 * run_metrics(
        b.series, grip, slip_energy_j=b.slip_energy_j)["wheel_odom_drift_m"]


def test_simulate_takes_surface_patches(capsys, tmp_path):
    """``--surface`` (repeatable, ``;`` between patches too) reaches the run: the timed fault
    above from the command line, its slip energy in the printout and the JSON (5.4 J against
    0.005 J on grip), with ``--set contact.model=1`` named in --help."""
    import json

    from wmr_control.cli.main import main

    run = ["simulate", "--trajectory", "line", "--duration", "5", "--set", "contact.model=1",
           "--set", "initial.ramp=5"]
    assert main([*run, "--json", str(tmp_path / "grip.json")]) == 0
    assert main([*run, "--surface", "friction=0 t=2:3", "--surface", "friction=0.5 x=50:60;"
                 "friction=0.1 y=5:6", "--json", str(tmp_path / "fault.json")]) == 0
    out = capsys.readouterr().out
    assert "slip_energy_j" in out and "wheel_odom_drift_m" in out
    grip, fault = (json.loads((tmp_path / f"{n}.json").read_text())["metrics"]
                   for n in ("grip", "fault"))
    assert grip["slip_energy_j"] < 0.01 < 5.0 < fault["slip_energy_j"] < 6.0
    assert fault["wheel_odom_distance_m"] > fault["distance_m"] + 0.1
    with pytest.raises(SystemExit):
        main(["simulate", "--help"])
    assert "contact.model=1" in capsys.readouterr().out.replace("\n", " ")


@pytest.mark.parametrize("argv, words", [
    (["--surface", "friction=x"], "'x' is not a finite number"),
    (["--surface", "friction=5"], "surface friction must be from 0 to 3, got 5"),
    (["--surface", "x=1:2"], "friction=MU is required"),
    (["--surface", "friction=0.2 x=2:1"], "surface x=2:1"),
    (["--surface", "friction=0.2 t=3"], "t is a range LOW:HIGH"),
    (["--surface", "friction=0.2 z=1:2"], "expected friction=MU"),
    (["--surface", ""], "friction=MU is required"),
    (["--surface", " ; "], "expected friction=MU"),
    (["--surface", "friction=0.2 t=nan:1"], "'nan' is not a finite number"),
    (["--surface", "; ".join(["friction=0.2"] * 65)], "at most 64 patches, got 65"),
])
def test_bad_surfaces_are_one_line_and_exit_2(argv, words, capsys):
    from wmr_control.cli.main import main

    assert main(["simulate", "--trajectory", "line", "--duration", "1", "--set",
                 "contact.model=1", *argv]) == 2
    err = capsys.readouterr().err
    assert err.startswith("wmr: error: --surface: ") and words in err, err
    assert err.count("\n") == 1 and len(err) < 300


@pytest.mark.parametrize("argv", [
    ["simulate", "--trajectory", "line", "--duration", "1"],
    ["simulate", "--open-loop", "5,5", "--duration", "1"],
    ["sweep", "--trajectory", "line", "--duration", "3", "--grid", "contact.friction=0.1:0.5:2"],
    ["tune", "--trajectory", "line", "--duration", "3", "--bounds", "fbl.k_l=-50:-10",
     "--output", "never.yaml"],
    ["convergence", "--trajectory", "line", "--duration", "3", "--window", "1"],
])
def test_a_surface_under_wheels_that_do_not_slip_is_refused(argv, capsys, tmp_path,
                                                           monkeypatch):
    from wmr_control.cli.main import main

    monkeypatch.chdir(tmp_path)
    assert main([*argv, "--surface", "friction=0.1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("wmr: error: --surface would do nothing") and "contact.model" in err
    assert err.count("\n") == 1 and not list(tmp_path.iterdir())


def test_wheels_that_slip_on_the_kinematic_plant_are_refused(capsys):
    """The kinematic plant's wheels turn at their references: contact.model 1 would do
    nothing there, and says so."""
    from wmr_control.cli.main import main

    assert main(["simulate", "--trajectory", "line", "--duration", "1", "--plant", "kinematic",
                 "--set", "contact.model=1"]) == 2
    err = capsys.readouterr().err
    assert "needs the dynamic plant" in err and err.count("\n") == 1


def test_the_open_loop_runs_on_the_surface(capsys):
    """The plant alone at 30 V, on ice (mu 0.01) from t = 0.05 s: the wheels reach the same
    speed (5.40 rad/s), the robot gets 0.74 m instead of 1.06 m, the slipping dissipates
    1.3 J."""
    from wmr_control.cli.main import main

    run = ["simulate", "--open-loop", "30,30", "--duration", "2", "--set", "contact.model=1"]
    assert main(run) == 0
    grip = capsys.readouterr().out
    assert main([*run, "--surface", "friction=0.01 t=0.05:"]) == 0
    ice = capsys.readouterr().out

    def value(out: str, key: str, word: int = -1) -> float:
        line = next(line for line in out.splitlines() if line.startswith(key))
        return float(line.split()[word])

    assert value(ice, "final wheel", 5) == pytest.approx(value(grip, "final wheel", 5), rel=0.01)
    assert value(ice, "final pose", 4) < 0.8 * value(grip, "final pose", 4)
    assert value(ice, "slip_energy_j") > 1.0
    assert main(["simulate", "--open-loop", "30,30", "--duration", "2"]) == 0
    assert "slip_energy_j" not in capsys.readouterr().out  # rigid: as before


def test_convergence_runs_on_the_surface():
    """A map's runs carry its surface (``MapSpec.surface``)."""
    from wmr_control.model.contact import parse_patch
    from wmr_control.sim.convergence import MapSpec, _run

    spec = MapSpec("line", dict(SLIP), duration=4.0, window=1.0)
    ice = MapSpec("line", dict(SLIP), duration=4.0, window=1.0,
                  surface=(parse_patch("friction=0 t=2:3"),))
    assert _run(spec, None)[0] == _run(ice, None)[0] == "ok"
    assert _run(spec, None)[1:] != _run(ice, None)[1:]


# Sweeps over the contact -------------------------------------------------------------------

def sweep_rows(tmp_path, *argv: str) -> list[dict]:
    import io

    from wmr_control.cli.main import main
    from wmr_control.sim.sweep import read_rows

    out = tmp_path / "rows.csv"
    assert main(["sweep", *argv, "--csv", str(out), "--quiet"]) == 0
    return read_rows(io.StringIO(out.read_text()))


def test_a_friction_sweep_finds_where_tracking_breaks_down(tmp_path, capsys):
    """``--grid contact.friction=0.1:0.4:4`` on 20 s of the mixed path, on the pool: one row
    per value, each the ``wmr simulate`` run of that friction, with the slip metrics. At
    0.3 and 0.4 the tracking is the rigid robot's (RMS cross-track 0.93 mm, 0.2 J slipped);
    below 0.25 the turns need more grip than there is: 37 mm at 0.2, 100 mm at 0.1, and
    hundreds of joules slipped."""
    import json

    from wmr_control.cli.main import main
    from wmr_control.sim.sweep import metric_columns

    run = ["--trajectory", "mixed", "--duration", "20", "--set", "contact.model=1"]
    rows = sweep_rows(tmp_path, *run, "--grid", "contact.friction=0.1:0.4:4", "--workers", "2",
                      "--metric", "wheel_odom_drift_m")
    assert [r["contact.friction"] for r in rows] == pytest.approx([0.1, 0.2, 0.3, 0.4])
    assert all(r["status"] == "ok" for r in rows)
    assert list(rows[0])[3:] == list(metric_columns(slip=True))
    xt = [r["cross_track_rms_m"] for r in rows]
    assert xt[3] == pytest.approx(xt[2], rel=0.02) and xt[2] < 1.5e-3
    assert xt[0] > 2 * xt[1] > 2 * 10 * xt[2]
    assert rows[1]["slip_energy_j"] > 100 * rows[2]["slip_energy_j"]
    assert "best   run 3: wheel_odom_drift_m" in capsys.readouterr().out
    assert main(["simulate", *run, "--set", "contact.friction=0.2", "--json",
                 str(tmp_path / "one.json")]) == 0
    one = json.loads((tmp_path / "one.json").read_text())["metrics"]
    assert {k: rows[1][k] for k in one} == one


def test_a_stiffness_sweep_drifts_the_odometry_as_one_over_the_stiffness(tmp_path):
    """Other contact keys sweep too: with grip to spare the wheels' traction slip is
    F_x / C_x, so the odometry's drift and the slip energy on the line fall as 1 / C_x
    (measured 1.90, 0.92, 0.60, 0.44 mm for C_x / F_z = 10, 20, 30, 40)."""
    rows = sweep_rows(tmp_path, "--trajectory", "line", "--duration", "6", "--set",
                      "contact.model=1", "--grid", "contact.longitudinal_stiffness=10:40:4",
                      "--workers", "1")
    drift = np.array([r["wheel_odom_drift_m"] for r in rows])
    energy = np.array([r["slip_energy_j"] for r in rows])
    stiffness = np.array([10.0, 20.0, 30.0, 40.0])
    np.testing.assert_allclose(drift * stiffness, drift[0] * 10.0, rtol=0.1)
    np.testing.assert_allclose(energy * stiffness, energy[0] * 10.0, rtol=0.05)


def test_a_sweep_carries_its_surface_to_every_run(tmp_path):
    """``--surface 'friction=0 t=2:3'`` with ``--grid contact.model=0:1:2``: both rows have
    the slip columns; the rigid one rolls on (no slip energy, drift 6e-8 m), the slipping
    one coasts through the fault, its wheels spinning: 0.26 m of drift in 0.8 m."""
    rows = sweep_rows(tmp_path, "--trajectory", "line", "--duration", "4", "--set",
                      "initial.ramp=5", "--grid", "contact.model=0:1:2", "--surface",
                      "friction=0 t=2:3", "--workers", "1")
    rigid, slipping = rows
    assert rigid["slip_energy_j"] == 0.0 and rigid["wheel_odom_drift_m"] < 1e-6
    assert slipping["slip_energy_j"] > 1.0 and slipping["wheel_odom_drift_m"] > 0.2
    assert slipping["wheel_odom_distance_m"] > 1.25 * slipping["distance_m"]
    same = sweep_rows(tmp_path, "--trajectory", "line", "--duration", "4", "--set",
                      "initial.ramp=5", "--set", "contact.model=1", "--grid",
                      "contact.friction=0.8:0.8:1", "--surface", "friction=0 t=2:3",
                      "--workers", "2")[0]
    assert {k: same[k] for k in SLIP_METRICS} == {k: slipping[k] for k in SLIP_METRICS}


def test_a_rigid_sweep_keeps_its_columns_and_refuses_slip_metrics(tmp_path, capsys):
    from wmr_control.cli.main import main
    from wmr_control.sim.sweep import metric_columns

    rows = sweep_rows(tmp_path, "--trajectory", "line", "--duration", "3", "--grid",
                      "fbl.k_l=-50:-30:2", "--workers", "1")
    assert list(rows[0])[3:] == list(metric_columns())
    assert not set(SLIP_METRICS) & set(rows[0])
    assert main(["sweep", "--trajectory", "line", "--duration", "3", "--grid",
                 "fbl.k_l=-50:-30:2", "--metric", "slip_energy_j"]) == 2
    err = capsys.readouterr().err
    assert "--metric slip_energy_j: no run's wheels slip" in err and err.count("\n") == 1


def test_wheels_that_slip_in_the_plant_only(tmp_path):
    """``--plant-set contact.model=1``: the plant slips under controllers that keep the rigid
    model: the rows have the slip metrics."""
    [row] = sweep_rows(tmp_path, "--trajectory", "mixed", "--duration", "10", "--plant-set",
                       "contact.model=1", "--plant-set", "contact.friction=0.1", "--grid",
                       "fbl.k_l=-40:-40:1", "--workers", "1")
    assert row["slip_energy_j"] > 10.0 and row["wheel_odom_drift_m"] > 0.1


def test_a_sweep_row_counts_saturation_at_the_pids_clamp_as_simulate_does(tmp_path):
    """``pid.voltage_limit`` 20 V on the lemniscate (peaks 28 V): the sweep's share of
    saturated samples is wmr simulate's (it was counted at the 48 V supply: 0)."""
    import json

    from wmr_control.cli.main import main

    run = ["--trajectory", "lemniscate", "--duration", "10"]
    [row] = sweep_rows(tmp_path, *run, "--grid", "pid.voltage_limit=20:20:1", "--workers",
                       "1")
    assert main(["simulate", *run, "--set", "pid.voltage_limit=20", "--json",
                 str(tmp_path / "one.json")]) == 0
    one = json.loads((tmp_path / "one.json").read_text())["metrics"]
    assert one["voltage_saturation_share"] > 0
    assert {k: row[k] for k in one} == one


# The outer loop on the wheel odometry: --feedback wheel_odom ---------------------------------

def test_on_rigid_wheels_the_wheel_odometry_is_as_good_as_the_truth():
    """Rigid wheels: the odometry is the plant's pose (to 1e-7 m), so the run on it is the
    run on the truth (measured: 2e-8 m apart over 20 s of the mixed path), step by step
    instead of compiled; it reports the odometry's drift, and no slip energy."""
    truth = loop_config({})
    odom = loop_config({}, feedback="wheel_odom")
    a = run_closed_loop(make_path("mixed"), truth, 20.0)
    b = run_closed_loop(make_path("mixed"), odom, 20.0)
    for c in ("x", "y", "theta", "e_l"):
        np.testing.assert_allclose(b.series[c], a.series[c], rtol=0, atol=1e-6, err_msg=c)
    assert reports_slip(odom) and not reports_slip(truth)
    m = run_metrics(b.series, odom, slip_energy_j=b.slip_energy_j)
    assert m["slip_energy_j"] == 0.0 and m["wheel_odom_drift_max_m"] < 1e-6


def test_on_wheel_odometry_the_controller_is_content_while_the_robot_falls_behind():
    """On the line at friction 0.03 the wheels spin: on the truth the law sees the robot
    fall 0.38 m behind (max e_l) and catches up; on the wheel odometry it sees |e_l| below
    1 mm all along (the odometry runs with the carrot) while the robot, recorded as it truly
    is, ends the odometry's drift behind it: 0.38 m behind the carrot's rho, for 0.39 m of
    drift."""
    values = {"contact.friction": 0.03}
    _, _, on_truth = slip_run(values)
    config, result, on_odom = slip_run(values, feedback="wheel_odom")
    s = result.series
    assert on_truth["e_l_max_m"] > 0.3 and on_odom["e_l_max_m"] < 1e-3
    gap = math.hypot(s["x"][-1] - s["x_ref"][-1], s["y"][-1] - s["y_ref"][-1])
    behind = gap - config.fbl.rho  # the truth's own e_l
    assert behind > 0.3
    assert behind == pytest.approx(on_odom["wheel_odom_drift_m"], rel=0.05)
    assert on_odom["wheel_odom_distance_m"] > on_odom["distance_m"] + 0.3


def test_simulate_and_sweep_take_feedback(tmp_path, capsys):
    import json

    from wmr_control.cli.main import main

    run = ["--trajectory", "line", "--duration", "4", "--set", "contact.model=1", "--set",
           "contact.friction=0.05", "--feedback", "wheel_odom"]
    assert main(["simulate", *run, "--json", str(tmp_path / "one.json")]) == 0
    assert "(dynamic plant, fbl on wheel_odom)" in capsys.readouterr().out
    doc = json.loads((tmp_path / "one.json").read_text())
    assert doc["run"]["feedback"] == "wheel_odom"
    [row] = sweep_rows(tmp_path, *run, "--grid", "contact.friction=0.05:0.05:1", "--workers",
                       "2")
    assert {k: row[k] for k in doc["metrics"]} == doc["metrics"]
    rigid = sweep_rows(tmp_path, "--trajectory", "line", "--duration", "3", "--feedback",
                       "wheel_odom", "--grid", "fbl.k_l=-40:-40:1", "--workers", "1")[0]
    assert rigid["wheel_odom_drift_m"] < 1e-6  # the odometry's metrics come with it
    assert main(["simulate", "--open-loop", "5,5", "--duration", "1", "--feedback",
                 "wheel_odom"]) == 2
    assert "--feedback would do nothing with --open-loop" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--trajectory", "line", "--feedback", "gps"])
    assert exc.value.code == 2 and "invalid choice: 'gps'" in capsys.readouterr().err


def test_a_params_files_surface_is_the_batch_runs_floor_too(tmp_path, capsys):
    """sim_plant's ``surface`` in a params file's ``/**`` section (what ``wmr bringup`` hands
    the node) is the floor of ``wmr simulate`` too, before any ``--surface``: the same run as
    with ``--surface``; a bad one is refused naming the file, one on rigid wheels too."""
    import json

    from wmr_control.cli.main import main

    def run(*extra: str) -> dict:
        out = tmp_path / "m.json"
        assert main(["simulate", "--trajectory", "line", "--duration", "3", "--quiet",
                     "--json", str(out), *extra]) == 0
        return json.loads(out.read_text())["metrics"]

    params = tmp_path / "floor.yaml"
    params.write_text('/**:\n  ros__parameters:\n    contact: {model: 1}\n'
                      '    surface: "friction=0 t=1:2"\n')
    from_file = run("--params-file", str(params))
    from_option = run("--set", "contact.model=1", "--surface", "friction=0 t=1:2")
    grippy = run("--set", "contact.model=1")
    assert from_file == from_option and from_file["slip_energy_j"] != grippy["slip_energy_j"]
    capsys.readouterr()
    params.write_text('/**:\n  ros__parameters:\n    contact: {model: 1}\n'
                      '    surface: "friction=5"\n')
    assert main(["simulate", "--trajectory", "line", "--duration", "1", "--params-file",
                 str(params)]) == 2
    err = capsys.readouterr().err
    assert f"--params-file {params}: surface: " in err and "from 0 to 3" in err
    params.write_text('/**:\n  ros__parameters:\n    surface: "friction=0.1"\n')
    assert main(["simulate", "--trajectory", "line", "--duration", "1", "--params-file",
                 str(params)]) == 2
    assert "--surface would do nothing" in capsys.readouterr().err
