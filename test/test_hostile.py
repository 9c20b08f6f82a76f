"""Issue 25: no bad input becomes a bad voltage or a wrong answer (the last 17 holes).

Each test here failed before its fix. The CLI cases run as real processes (two at a time) and
must end in one ``wmr: error:`` line naming the culprit, exit 2, no traceback, in bounded time.
"""

from __future__ import annotations

import math
import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from test_cli_errors import LONGEST_LINE, _run

from wmr_control.params import ParameterError, load_yaml, read_ros_params

# Params files are read as rcl reads them ------------------------------------------------------


@pytest.mark.parametrize("text, value", [
    ("1:30", "1:30"),  # YAML 1.1 base 60 made it 90; rcl hands the string
    ("0o120", "0o120"), ("1_000", "1_000"), ("~", "~"), ("null", "null"), ("1e400", "1e400"),
    ("010", 8), ("0x1A", 26), ("-0x10", -16), ("+7", 7), ("99999999999999999999", 1e20),
    ("1e-6", 1e-6), (".5", 0.5), ("1.", 1.0), ("0x1p3", 8.0), ("inf", math.inf),
    (".inf", math.inf), ("-.Inf", -math.inf), ("y", True), ("Off", False), ('"5"', "5"),
])
def test_params_file_scalars_are_typed_as_rcl_types_them(text, value):
    """Each row as rcl_yaml_param_parser typed it (checked against a node given the file)."""
    got = load_yaml(f"a: {text}\n")["a"]
    assert got == value and type(got) is type(value), (text, got)


def test_a_sexagesimal_mass_is_refused_not_read_as_90(tmp_path):
    path = tmp_path / "p.yaml"
    path.write_text("/**:\n  ros__parameters:\n    chassis: {mass: 1:30, y: 2}\n")
    assert read_ros_params(path) == {"chassis.mass": "1:30", "chassis.y": 2}  # keys stay names
    from wmr_control.params import load_robot

    path.write_text("/**:\n  ros__parameters:\n    chassis: {mass: 1:30}\n")
    with pytest.raises(ParameterError, match="chassis.mass.*'1:30'"):
        load_robot(path)


def test_a_fifo_as_params_file_is_refused_without_opening_it(tmp_path):
    fifo = tmp_path / "p.yaml"
    os.mkfifo(fifo)
    with ThreadPoolExecutor(1) as pool:  # a blocking open would hang this thread, not the test
        future = pool.submit(read_ros_params, fifo)
        try:
            with pytest.raises(ParameterError, match="not a regular file"):
                future.result(timeout=10.0)
        finally:
            if not future.done():  # unblock the open so the pool can end
                os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))


# Frame prefixes: one rule for every node and every way of setting -----------------------------

@pytest.mark.parametrize("value, ok", [
    ("", True), ("~", True), ("robot1", True), ("/robot1/", True), ("a/b", True),
    ("/a//b/", False), ("a b", False), ("//", False), ("a/", True), ("a//", False),
    ("/", False), ("a\tb", False),
])
def test_frame_prefix_rule(value, ok):
    from wmr_control.params import frame_id_problem

    assert (frame_id_problem(value, prefix=True) is None) == ok, value


def test_frame_ids_keep_the_rule():
    from wmr_control.params import frame_id_problem

    assert frame_id_problem("odom") is None and frame_id_problem("robot1/base_link") is None
    for bad in ("", "/odom", "a//b", "odom/", "a b"):
        assert frame_id_problem(bad), bad


@pytest.mark.parametrize("name", ["fbl_controller", "sim_plant", "carrot", "diff_drive",
                                  "markers"])
def test_every_node_refuses_a_bad_frame_prefix_at_start_and_at_run_time(context, name):
    from rclpy.parameter import Parameter
    from test_node_params import NODES

    bad = Parameter("tf_frame_prefix", value="/a//b/")
    with pytest.raises(ParameterError, match="empty name"):
        NODES[name](context=context, parameter_overrides=[bad])
    node = NODES[name](context=context)
    try:
        (result,) = node.set_parameters([bad])
        assert not result.successful and "empty name" in result.reason
        assert node.get_parameter("tf_frame_prefix").value == "~"
        (result,) = node.set_parameters([Parameter("tf_frame_prefix", value="/robot1/")])
        assert result.successful, result.reason
    finally:
        node.destroy_node()


# One line, exit 2 ----------------------------------------------------------------------------

CASES: list[tuple[str, list[str], list[str]]] = [
    ("params_fifo", ["params", "--params-file", "{d}/fifo.yaml"], ["fifo.yaml", "regular"]),
    ("simulate_fifo", ["simulate", "--trajectory", "line", "--params-file", "{d}/fifo.yaml"],
     ["fifo.yaml", "regular"]),
    ("sexagesimal_mass", ["params", "--params-file", "{d}/sexa.yaml"], ["chassis.mass", "1:30"]),
    ("urdf_prefix", ["urdf", "--prefix", "a//b/"], ["--prefix", "a//b/"]),
]


def _files(d: Path) -> None:
    os.mkfifo(d / "fifo.yaml")
    (d / "sexa.yaml").write_text("/**:\n  ros__parameters:\n    chassis: {mass: 1:30}\n")


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory) -> dict[str, tuple[int | None, str]]:
    d = tmp_path_factory.mktemp("hostile")
    _files(d)
    argvs = {name: [a.replace("{d}", str(d)) for a in argv] for name, argv, _ in CASES}
    with ThreadPoolExecutor(max_workers=2) as pool:
        return dict(zip(argvs, pool.map(_run, argvs.values()), strict=True))


@pytest.mark.parametrize("name, words", [(n, w) for n, _, w in CASES], ids=[c[0] for c in CASES])
def test_refused_in_one_line(outcomes, name, words):
    status, err = outcomes[name]
    assert "Traceback" not in err, err[-2000:]
    assert status == 2, (status, err[-2000:])
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("wmr: error: "), err[-2000:]
    assert len(lines[0]) <= LONGEST_LINE, lines[0][:400]
    for word in words:
        assert word in lines[0], (word, lines[0])
