"""The `wmr` command: short runs, files it writes, one-line errors with exit status 2."""

import json

import numpy as np
import pytest

from wmr_control.analysis.series import COLUMNS
from wmr_control.cli.main import main
from wmr_control.model.robot import RobotParams
from wmr_control.storage.params_files import load_robot


def test_params_prints_a_loadable_params_file(capsys, tmp_path):
    assert main(["params", "--set", "chassis.mass=95", "--set", "motor.dead_zone=0"]) == 0
    f = tmp_path / "p.yaml"
    f.write_text(capsys.readouterr().out)
    assert load_robot(f) == RobotParams().replace({"chassis.mass": 95, "motor.dead_zone": 0})


def test_simulate_writes_csv_json_and_plot(tmp_path, capsys):
    csv, js, png = tmp_path / "run.csv", tmp_path / "run.json", tmp_path / "run.png"
    assert main(["simulate", "--trajectory", "circle", "--duration", "3", "--csv", str(csv),
                 "--json", str(js), "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "cross_track_rms_m" in out and "real time" in out
    header = csv.read_text().splitlines()[0].split(",")
    assert set("t,x,y,theta,x_ref,y_ref,e_l,e_theta,omega_r_ref,omega_l_ref,omega_r,omega_l,"
               "u_r,u_l,i_r,i_l".split(",")) <= set(header)
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    assert data.shape == (601, len(COLUMNS))  # 3 s at 5 ms, both ends
    assert np.all(np.isfinite(data))
    doc = json.loads(js.read_text())
    assert doc["metrics"]["cross_track_rms_m"] < 0.7e-3  # measured 0.60 mm; README: 0.6 mm
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_simulate_kinematic_plant_and_overrides(tmp_path, capsys):
    """Every --set reaches the run: the CSV is the batch run of exactly those keys (and not
    the default one), starting at initial.y, the carrot at line.speed."""
    from wmr_control.paths.reference import make_path
    from wmr_control.sim.config import loop_config
    from wmr_control.sim.loop import run_closed_loop

    csv = tmp_path / "k.csv"
    assert main(["simulate", "--trajectory", "line", "--duration", "2", "--plant", "kinematic",
                 "--set", "fbl.k_l=-10", "--set", "initial.y=0.3", "--set",
                 "line.speed=0.3", "--csv", str(csv)]) == 0
    assert "kinematic plant" in capsys.readouterr().out
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    column = {name: data[:, k] for k, name in enumerate(COLUMNS)}
    assert column["y"][0] == 0.3
    assert np.diff(column["x_ref"])[-1] == pytest.approx(0.3 * 0.005, rel=1e-9)
    path = make_path("line", {"line.speed": 0.3})
    same = run_closed_loop(path, loop_config({"fbl.k_l": -10, "initial.y": 0.3},
                                             plant="kinematic"), 2.0).series
    assert column["x"] == pytest.approx(same["x"], abs=1e-9)
    assert column["y"] == pytest.approx(same["y"], abs=1e-9)
    gains = run_closed_loop(path, loop_config({"initial.y": 0.3}, plant="kinematic"),
                            2.0).series  # the default k_l: another run
    assert np.max(np.abs(gains["y"] - same["y"])) > 1e-4  # 0.5 mm (the catch-up is cut at
    # half the headroom either way) against the 1e-9 of the same run


def test_open_loop_step_response(tmp_path, capsys):
    csv = tmp_path / "ol.csv"
    assert main(["simulate", "--open-loop", "24,24", "--duration", "2", "--csv", str(csv),
                 "--set", "motor.coulomb_friction=0", "--set", "motor.stiction_torque=0",
                 "--set", "motor.dead_zone=0"]) == 0
    data = np.loadtxt(csv, delimiter=",", skiprows=1)
    w_r = data[:, COLUMNS.index("omega_r")]
    m = RobotParams().motor
    steady = m.torque_constant * 24 / (m.armature_resistance * m.viscous_friction
                                       + m.torque_constant * m.back_emf_constant) / m.gear_ratio
    assert w_r[-1] == pytest.approx(steady, rel=1e-4)
    assert np.all(np.diff(w_r) >= -1e-12)  # a first-order-like rise, no oscillation


@pytest.mark.parametrize("argv, words", [
    (["simulate", "--trajectory", "circle", "--set", "chassis.mass=-1"], "chassis.mass"),
    (["simulate", "--trajectory", "circle", "--set", "fbl.k_l=3"], "fbl.k_l"),
    (["simulate", "--trajectory", "circle", "--set", "nope.x=1"], "unknown parameter"),
    (["simulate", "--trajectory", "circle", "--set", "fbl.k_l"], "KEY=VALUE"),
    (["simulate", "--trajectory", "circle", "--set", "pid.period=0.003"], "whole multiple"),
    (["simulate", "--open-loop", "1,x", "--duration", "1"], "U_R,U_L"),
    (["simulate"], "--trajectory"),
    (["simulate", "--trajectory", "line", "--params-file", "/nonexistent.yaml"], "cannot read"),
])
def test_user_errors_are_one_line_and_exit_2(argv, words, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert words in err and err.count("\n") == 1 and "Traceback" not in err


def test_console_script_unknown_trajectory_exits_2(processes):
    proc = processes.run("wmr", "simulate", "--trajectory", "spiral", timeout=60)
    assert proc.returncode == 2 and "invalid choice" in proc.stderr


def test_plot_goes_to_exactly_the_path_given(tmp_path, capsys):
    target = tmp_path / "figure"  # no suffix: still this file, a PNG
    assert main(["simulate", "--trajectory", "line", "--duration", "0.5", "--plot",
                 str(target)]) == 0
    assert f"plot written to {target}\n" in capsys.readouterr().out
    assert target.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["figure"]


def test_json_is_strict_json_even_with_undefined_metrics(tmp_path, capsys):
    csv, js = tmp_path / "ol.csv", tmp_path / "m.json"
    assert main(["simulate", "--open-loop", "24,24", "--duration", "0.5", "--csv",
                 str(csv)]) == 0
    assert main(["analyze", str(csv), "--json", str(js)]) == 0  # no carrot: e_l is NaN

    def refuse(token):
        raise AssertionError(f"{token} is not JSON")
    doc = json.loads(js.read_text(), parse_constant=refuse)
    assert doc["metrics"]["e_l_rms_m"] is None


def test_a_failed_output_leaves_no_partial_file(tmp_path, capsys):
    csv = tmp_path / "run.csv"
    csv.write_text("previous\n")
    assert main(["simulate", "--trajectory", "line", "--duration", "0.5", "--csv", str(csv),
                 "--plot", str(tmp_path)]) == 2  # refused before the run: nothing written
    assert csv.read_text() == "previous\n"
    assert main(["simulate", "--trajectory", "line", "--duration", "1e9", "--csv",
                 str(tmp_path / "new.csv")]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.csv"]


@pytest.mark.parametrize("base", [False, True])
def test_lockstep_refuses_a_pid_period_other_than_the_plants_publish_period(tmp_path, capfd,
                                                                            base):
    """In lockstep the PID steps once per joint_states: a params file giving pid_controller
    a period that is not 1 / sim_plant's publish_rate is one line and exit 2 before any step
    (pid.period via --set sets both and is accepted)."""
    f = tmp_path / "p.yaml"
    f.write_text("pid_controller:\n  ros__parameters:\n    period: 0.01\n")
    mode = ["--base"] if base else ["--trajectory", "line"]
    code = main(["bringup", *mode, "--lockstep", "--duration", "0.05", "--params-file", str(f)])
    err = capfd.readouterr().err
    assert code == 2
    assert "period (0.01 s) must be 1 / sim_plant's publish_rate (200 Hz" in err
    assert len([line for line in err.splitlines() if "error" in line]) == 1
    assert "Traceback" not in err
    if not base:
        assert main(["bringup", *mode, "--lockstep", "--duration", "0.05", "--quiet",
                     "--set", "pid.period=0.01", "--set", "fbl.rate=100"]) == 0
