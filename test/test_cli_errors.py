"""Bad input to `wmr simulate` / `params` / `bringup`, as a hostile user would give it.

One row per case: the command must exit with status 2, print exactly one stderr line that names
the culprit (key, option or file), no traceback, and finish in bounded time (the subprocess
timeout). The cases run as real processes, two at a time, before the rows are checked.
"""

from __future__ import annotations

import subprocess
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from conftest import Processes

TIMEOUT_S = 60.0
LONGEST_LINE = 300  # characters: "one short line", not a dump of the input

# (id, argv with {d} for the case directory, words the error line must contain)
CASES: list[tuple[str, list[str], list[str]]] = [
    # tracebacks before: OverflowError, IndexError, RecursionError, RCLError
    ("gear_ratio_1e300", ["simulate", "--trajectory", "circle", "--set", "motor.gear_ratio=1e300"],
     ["motor.gear_ratio", "<="]),
    ("wheel_radius_1e300", ["simulate", "--trajectory", "circle", "--set",
                            "chassis.wheel_radius=1e300"], ["chassis.wheel_radius"]),
    ("initial_x_1e300", ["simulate", "--trajectory", "circle", "--set", "initial.x=1e300"],
     ["initial.x"]),
    ("duration_inf", ["simulate", "--trajectory", "line", "--duration", "inf"], ["--duration"]),
    ("argparse_choice", ["simulate", "--trajectory", "foo"], ["--trajectory", "foo"]),
    ("tune_budget_huge", ["tune", "--trajectory", "line", "--duration", "1", "--bounds",
                          "fbl.k_l=-50:-10", "--budget", "1000000000", "--output", "{d}/t.yaml"],
     ["--budget"]),
    ("argparse_float", ["simulate", "--duration", "0x10"], ["--duration", "0x10"]),
    ("record_empty", ["bringup", "--lockstep", "--duration", "0.1", "--record", ""],
     ["--record"]),
    ("record_existing", ["bringup", "--lockstep", "--duration", "0.1", "--record", "{d}"],
     ["exists already"]),
    ("base_with_trajectory", ["bringup", "--base", "--trajectory", "circle"], ["--trajectory"]),
    ("foxglove_port_huge", ["bringup", "--lockstep", "--duration", "0.1", "--foxglove",
                            "70000"], ["--foxglove", "70000"]),
    ("foxglove_port_negative", ["bringup", "--lockstep", "--duration", "0.1", "--foxglove=-1"],
     ["--foxglove", "-1"]),
    ("foxglove_address_alone", ["bringup", "--lockstep", "--duration", "0.1",
                                "--foxglove-address", "0.0.0.0"], ["--foxglove-address"]),
    ("foxglove_address_blank", ["bringup", "--lockstep", "--duration", "0.1", "--foxglove", "0",
                                "--foxglove-address", " "], ["--foxglove-address"]),
    ("foxglove_address_unknown", ["bringup", "--lockstep", "--duration", "0.1", "--foxglove",
                                  "0", "--foxglove-address", "no.such.host.invalid"],
     ["cannot serve Foxglove", "no.such.host.invalid"]),
    ("open_loop_beyond_supply", ["simulate", "--open-loop", "1e300,1", "--duration", "1"],
     ["--open-loop", "supply"]),
    ("params_file_deep", ["simulate", "--trajectory", "line", "--params-file", "{d}/deep.yaml"],
     ["deep.yaml", "line 1"]),
    ("node_section_mixed_list", ["bringup", "--lockstep", "--duration", "0.1", "--params-file",
                                 "{d}/mixed.yaml"], ["mixed.yaml", "foo"]),
    ("namespace_space", ["bringup", "--lockstep", "--duration", "0.1", "--namespace", "bad ns"],
     ["--namespace", "bad ns"]),
    ("namespace_digit", ["bringup", "--lockstep", "--duration", "0.1", "--namespace", "1abc"],
     ["--namespace", "1abc"]),
    ("namespace_slashes", ["bringup", "--lockstep", "--duration", "0.1", "--namespace", "//"],
     ["--namespace", "//"]),
    ("rtf_negative", ["bringup", "--duration", "0.1", "--real-time-factor", "-1"],
     ["--real-time-factor"]),
    ("rtf_nan", ["bringup", "--duration", "0.1", "--real-time-factor", "nan"],
     ["--real-time-factor"]),
    ("rtf_huge", ["bringup", "--duration", "0.1", "--real-time-factor", "1e9"],
     ["--real-time-factor"]),
    ("rtf_zero", ["bringup", "--duration", "0.1", "--real-time-factor", "0"],
     ["--real-time-factor"]),
    # hangs and memory before: bounded up front
    ("params_file_dev_zero", ["simulate", "--trajectory", "line", "--params-file", "/dev/zero"],
     ["/dev/zero"]),
    ("params_file_too_large", ["simulate", "--trajectory", "line", "--params-file",
                               "{d}/large.yaml"], ["large.yaml", "too large"]),
    ("params_file_directory", ["params", "--params-file", "{d}"], ["is a directory"]),
    ("params_file_empty_name", ["bringup", "--lockstep", "--duration", "0.1", "--params-file",
                                ""], ["--params-file"]),
    ("duration_1e12", ["simulate", "--trajectory", "line", "--duration", "1e12"],
     ["--duration", "steps"]),
    ("bringup_duration_1e12", ["bringup", "--lockstep", "--duration", "1e12"],
     ["--duration", "steps"]),
    ("physics_dt_1e-9", ["simulate", "--trajectory", "line", "--duration", "1", "--set",
                         "sim.physics_dt=1e-9"], ["sim.physics_dt"]),
    ("physics_steps_too_many", ["simulate", "--trajectory", "line", "--duration", "200",
                                "--set", "sim.physics_dt=1e-5"], ["sim.physics_dt", "plant steps"]),
    ("lemniscate_period_tiny", ["simulate", "--trajectory", "lemniscate", "--set",
                                "lemniscate.period=1e-300"], ["lemniscate.period"]),
    ("lemniscate_period_0.1", ["simulate", "--trajectory", "lemniscate", "--set",
                               "lemniscate.period=0.1"], ["lemniscate.period"]),
    ("lemniscate_too_fast", ["simulate", "--trajectory", "lemniscate", "--set",
                             "lemniscate.period=1.5"], ["lemniscate.period = 1.5", "peak speed"]),
    # wrong results with exit 0 before
    ("inductance_1e-300", ["simulate", "--trajectory", "circle", "--set",
                           "motor.armature_inductance=1e-300"], ["motor.armature_inductance"]),
    ("inductance_1e-20", ["simulate", "--trajectory", "circle", "--set",
                          "motor.armature_inductance=1e-20"], ["motor.armature_inductance"]),
    ("voltage_limit_above_supply", ["simulate", "--trajectory", "circle", "--set",
                                    "pid.voltage_limit=100"],
     ["pid.voltage_limit", "motor.supply_voltage"]),
    # --plot and other outputs
    ("plot_directory", ["simulate", "--trajectory", "line", "--duration", "0.5", "--plot", "{d}"],
     ["is a directory"]),
    ("plot_dev_full", ["simulate", "--trajectory", "line", "--duration", "0.5", "--plot",
                       "/dev/full"], ["/dev/full", "No space left on device"]),
    ("csv_dev_full", ["simulate", "--trajectory", "line", "--duration", "0.5", "--csv",
                      "/dev/full"], ["/dev/full: No space left on device"]),
    ("json_missing_directory", ["simulate", "--trajectory", "line", "--duration", "0.5",
                                "--json", "{d}/nowhere/run.json"], ["nowhere"]),
    # keys of another trajectory are validated too
    ("other_path_key", ["simulate", "--trajectory", "line", "--duration", "0.5", "--set",
                        "circle.radius=-5"], ["circle.radius"]),
    ("other_path_key_open_loop", ["simulate", "--open-loop", "1,1", "--duration", "0.5", "--set",
                                  "lemniscate.size=0"], ["lemniscate.size"]),
    # unclear errors before
    ("alias_bomb", ["simulate", "--trajectory", "line", "--params-file", "{d}/bomb.yaml"],
     ["bomb.yaml", "alias"]),
    ("circle_speed_1e300", ["simulate", "--trajectory", "circle", "--set", "circle.speed=1e300"],
     ["circle.speed", "m/s"]),
    ("lemniscate_size_1e300", ["simulate", "--trajectory", "lemniscate", "--set",
                               "lemniscate.size=1e300"], ["lemniscate.size", " m"]),
    ("binary_params_file", ["simulate", "--trajectory", "line", "--params-file", "{d}/bin.yaml"],
     ["bin.yaml"]),
    ("nul_params_file", ["params", "--params-file", "{d}/nul.yaml"], ["nul.yaml"]),
    ("malformed_yaml", ["simulate", "--trajectory", "line", "--params-file", "{d}/bad.yaml"],
     ["bad.yaml", "line 4, column"]),
    ("huge_integer", ["simulate", "--trajectory", "line", "--set", "chassis.mass=" + "9" * 5000],
     ["chassis.mass"]),
    ("long_value", ["simulate", "--trajectory", "line", "--set", "chassis.mass=" + "x" * 100000],
     ["chassis.mass"]),
    ("open_loop_infinite", ["simulate", "--open-loop", "1e400,0", "--duration", "1"],
     ["--open-loop"]),
    ("params_command", ["params", "--set", "motor.gear_ratio=1e300"], ["motor.gear_ratio"]),
    # wmr sweep and wmr tune specs (issue 14)
    ("grid_reversed", ["sweep", "--grid", "fbl.k_l=1:0:3"], ["--grid", "fbl.k_l=1:0:3", "LO"]),
    ("grid_count", ["sweep", "--grid", "fbl.k_l=-80:-10:2.5"], ["--grid", "N"]),
    ("grid_unknown_key", ["sweep", "--grid", "fbl.k_x=-80:-10:3"], ["fbl.k_x"]),
    ("grid_out_of_bounds", ["sweep", "--grid", "fbl.k_l=-10:10:3"], ["fbl.k_l"]),
    ("random_distribution", ["sweep", "--random", "chassis.mass=gauss:80:8"],
     ["--random", "gauss"]),
    ("random_std", ["sweep", "--random", "chassis.mass=normal:80:-1"], ["--random", "STD"]),
    ("random_unknown_key", ["sweep", "--random", "chassis.mas=normal:80:8", "--runs", "3"],
     ["chassis.mas"]),
    ("random_runs", ["sweep", "--random", "chassis.mass=normal:80:8", "--runs", "0"], ["--runs"]),
    ("grid_and_random", ["sweep", "--grid", "fbl.k_l=-80:-10:3", "--random",
                         "chassis.mass=normal:80:8"], ["--grid", "--random"]),
    ("sweep_metric", ["sweep", "--grid", "fbl.k_l=-80:-10:3", "--metric", "speed"],
     ["--metric", "speed"]),
    ("tune_not_a_gain", ["tune", "--bounds", "chassis.mass=50:100", "--output", "{d}/t.yaml"],
     ["--bounds", "chassis.mass"]),
    ("tune_bound_outside", ["tune", "--bounds", "fbl.k_l=-10:10", "--output", "{d}/t.yaml"],
     ["fbl.k_l"]),
    ("tune_budget", ["tune", "--bounds", "fbl.k_l=-80:-10", "--budget", "3", "--output",
                     "{d}/t.yaml"], ["--budget"]),
]


def _files(d: Path) -> None:
    (d / "deep.yaml").write_text("[" * 100_000)
    (d / "mixed.yaml").write_text('sim_plant:\n  ros__parameters:\n    foo: [1, "a"]\n')
    (d / "large.yaml").write_text("#" * (2 << 20) + "\n")
    (d / "bomb.yaml").write_text("a: &a [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n" + "".join(
        f"{chr(98 + k)}: &{chr(98 + k)} [{', '.join(['*' + chr(97 + k)] * 9)}]\n"
        for k in range(8)))
    (d / "bin.yaml").write_bytes(bytes(range(256)) * 4)
    (d / "nul.yaml").write_bytes(b"/**:\n  ros__parameters:\n    a: \x00\x01\n")
    (d / "bad.yaml").write_text("/**:\n  ros__parameters:\n    chassis: {mass: 1\n    x: [\n")


def _run(argv: list[str]) -> tuple[int | None, str]:
    try:
        proc = Processes().run("wmr", *argv, timeout=TIMEOUT_S)
    except subprocess.TimeoutExpired:
        return None, f"no answer in {TIMEOUT_S:g} s"
    return proc.returncode, proc.stderr


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory) -> dict[str, tuple[int | None, str]]:
    d = tmp_path_factory.mktemp("bad_inputs")
    _files(d)
    argvs = {name: [a.replace("{d}", str(d)) for a in argv] for name, argv, _ in CASES}
    with ThreadPoolExecutor(max_workers=2) as pool:
        results = dict(zip(argvs, pool.map(_run, argvs.values()), strict=True))
    results["_dir"] = (0, str(d))
    return results


@pytest.mark.parametrize("name, words", [(n, w) for n, _, w in CASES], ids=[c[0] for c in CASES])
def test_bad_input_gives_one_line_and_exit_2(outcomes, name, words):
    status, err = outcomes[name]
    assert "Traceback" not in err, err[-2000:]
    lines = err.splitlines()
    assert status == 2, (status, err[-2000:])
    assert len(lines) == 1, err[-2000:]
    line = lines[0]
    assert line.startswith("wmr: error: "), line
    assert len(line) <= LONGEST_LINE, line[:400]
    for word in words:
        assert word in line, (word, line)


def test_failed_runs_write_nothing(outcomes):
    d = Path(outcomes["_dir"][1])
    assert not list(d.glob("*.png")) and not list(d.glob(".*.tmp"))
    assert not (d / "nowhere").exists()
    assert not list(Path("/dev").glob(".full.*.tmp"))
