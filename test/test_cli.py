"""The `wmr` command: short runs, files it writes, one-line errors with exit status 2."""

import json
import shutil
import subprocess
import sys

import numpy as np
import pytest

from wmr_control.cli import main
from wmr_control.loop import COLUMNS
from wmr_control.params import RobotParams, load_robot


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
    assert doc["metrics"]["cross_track_rms_m"] < 0.01
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_simulate_kinematic_plant_and_overrides(capsys):
    assert main(["simulate", "--trajectory", "line", "--duration", "2", "--plant", "kinematic",
                 "--set", "fbl.k_l=-10", "--set", "initial.y=0.3", "--set",
                 "line.speed=0.3"]) == 0
    assert "kinematic plant" in capsys.readouterr().out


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


def test_console_script_unknown_trajectory_exits_2():
    exe = shutil.which("wmr") or [sys.executable, "-m", "wmr_control.cli"]
    cmd = [exe] if isinstance(exe, str) else exe
    proc = subprocess.run(cmd + ["simulate", "--trajectory", "spiral"], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2 and "invalid choice" in proc.stderr
