"""No bad input becomes a bad voltage or a wrong answer (the last 17 holes).

Each test here failed before its fix. The CLI cases run as real processes (two at a time) and
must end in one ``wmr: error:`` line naming the culprit, exit 2, no traceback, in bounded time.
"""

from __future__ import annotations

import math
import os
import socket
import threading
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from test_cli_errors import LONGEST_LINE, _run

from wmr_control.base.spec import ParameterError
from wmr_control.storage.params_files import load_yaml, read_ros_params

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
    from wmr_control.storage.params_files import load_robot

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
    from wmr_control.base.names import frame_id_problem

    assert (frame_id_problem(value, prefix=True) is None) == ok, value


def test_frame_ids_keep_the_rule():
    from wmr_control.base.names import frame_id_problem

    assert frame_id_problem("odom") is None and frame_id_problem("robot1/base_link") is None
    for bad in ("", "/odom", "a//b", "odom/", "a b"):
        assert frame_id_problem(bad), bad


@pytest.mark.parametrize("name", ["fbl_controller", "sim_plant", "carrot", "diff_drive",
                                  "markers"])
def test_every_node_refuses_a_bad_frame_prefix_at_start_and_at_run_time(context, name):
    from rclpy.parameter import Parameter
    from test_node_settings import NODES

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
    # a metric undefined for the run: refused up front (exit 0 with nan before)
    ("tune_settled_short", ["tune", "--trajectory", "line", "--duration", "1",
                            "--holdout-duration", "1", "--bounds", "fbl.k_l=-200:-5", "--budget",
                            "11", "--output", "{d}/t.yaml"], ["cost", "--duration", "2 s"]),
    ("tune_holdout_short", ["tune", "--trajectory", "line", "--duration", "3",
                            "--holdout-duration", "1", "--bounds", "fbl.k_l=-200:-5", "--budget",
                            "11", "--output", "{d}/t.yaml"], ["--holdout-duration"]),
    ("sweep_settled_short", ["sweep", "--trajectory", "circle", "--duration", "1.5", "--grid",
                             "fbl.k_l=-80:-10:3"], ["--metric", "cross_track_rms_settled_m",
                                                    "1.5 s"]),
    ("simulate_too_short", ["simulate", "--trajectory", "line", "--duration", "0.001"],
     ["--duration", "control step"]),
    ("simulate_tiny", ["simulate", "--trajectory", "line", "--duration", "1e-308"],
     ["--duration", "control step"]),
    # options that would do nothing
    ("open_loop_plot", ["simulate", "--open-loop", "1,1", "--duration", "1", "--plot",
                        "{d}/x.png"], ["--plot", "--open-loop", "nothing"]),
    ("open_loop_controller", ["simulate", "--open-loop", "1,1", "--duration", "1",
                              "--controller", "kanayama"], ["--controller", "--open-loop"]),
    ("open_loop_trajectory", ["simulate", "--open-loop", "1,1", "--duration", "1",
                              "--trajectory", "line"], ["--trajectory", "--open-loop"]),
    ("storage_without_record", ["bringup", "--lockstep", "--duration", "0.1", "--storage",
                                "sqlite3"], ["--storage", "--record"]),
    ("overwrite_without_record", ["bringup", "--lockstep", "--duration", "0.1", "--overwrite"],
     ["--overwrite", "--record"]),
    ("seed_without_random", ["sweep", "--grid", "fbl.k_l=-80:-10:3", "--seed", "3"],
     ["--seed", "--random"]),
    # two outputs on one path
    ("csv_json_same", ["simulate", "--trajectory", "line", "--duration", "0.5", "--csv",
                       "{d}/same.out", "--json", "{d}/same.out"], ["same.out", "two outputs"]),
    ("sweep_csv_plot_same", ["sweep", "--trajectory", "line", "--duration", "3", "--grid",
                             "fbl.k_l=-80:-10:2", "--csv", "{d}/sw.csv", "--plot", "{d}/sw.csv"],
     ["sw.csv", "two outputs"]),
    # --dask to what is not a scheduler: one line, bounded time
    ("dask_junk", ["sweep", "--trajectory", "line", "--duration", "3", "--grid",
                   "fbl.k_l=-80:-10:2", "--dask", "tcp://127.0.0.1:{junk}"],
     ["--dask", "not a Dask scheduler"]),
    ("dask_silent", ["tune", "--trajectory", "line", "--duration", "3", "--holdout-duration",
                     "3", "--bounds", "fbl.k_l=-80:-10", "--budget", "11", "--output",
                     "{d}/t.yaml", "--dask", "tcp://127.0.0.1:{silent}"],
     ["--dask", "no Dask scheduler answered within"]),
    # seeds name their option; a failed write names its file
    ("seed_negative", ["sweep", "--random", "chassis.mass=normal:80:8", "--runs", "2", "--seed",
                       "-1"], ["--seed", "-1"]),
    ("fault_seed_negative", ["sweep", "--grid", "fbl.k_l=-80:-10:2", "--drop-share", "0.1",
                             "--fault-seed", "-5"], ["--fault-seed", "-5"]),
    ("tune_seed_huge", ["tune", "--bounds", "fbl.k_l=-80:-10", "--seed", str(2**64),
                        "--output", "{d}/t.yaml"], ["--seed"]),
    ("sweep_csv_disk_full", ["sweep", "--trajectory", "line", "--duration", "3", "--grid",
                             "fbl.k_l=-80:-10:2", "--workers", "1", "--csv", "/dev/full"],
     ["/dev/full: No space left on device"]),
]


def _files(d: Path) -> None:
    os.mkfifo(d / "fifo.yaml")
    (d / "sexa.yaml").write_text("/**:\n  ros__parameters:\n    chassis: {mass: 1:30}\n")


def _servers() -> tuple[dict[str, str], list[socket.socket]]:
    """Two TCP ports that are no Dask scheduler: one sends an SSH banner and junk bytes, one
    accepts and never answers."""
    junk, silent = socket.socket(), socket.socket()
    for s in (junk, silent):
        s.bind(("127.0.0.1", 0))
        s.listen(8)
    kept: list[socket.socket] = []

    def serve() -> None:
        while True:
            try:
                conn, _ = junk.accept()
            except OSError:
                return
            kept.append(conn)
            conn.sendall(b"SSH-2.0-OpenSSH_9.6\r\n" + bytes(range(256)) * 4)

    threading.Thread(target=serve, daemon=True).start()
    ports = {"junk": str(junk.getsockname()[1]), "silent": str(silent.getsockname()[1])}
    return ports, [junk, silent, *kept]


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory) -> dict[str, tuple[int | None, str]]:
    d = tmp_path_factory.mktemp("hostile")
    _files(d)
    ports, sockets = _servers()
    fill = {"{d}": str(d), "{junk}": ports["junk"], "{silent}": ports["silent"]}

    def expand(a: str) -> str:
        for k, v in fill.items():
            a = a.replace(k, v)
        return a

    argvs = {name: [expand(a) for a in argv] for name, argv, _ in CASES}
    try:
        with ThreadPoolExecutor(max_workers=2) as pool:
            results = dict(zip(argvs, pool.map(_run, argvs.values()), strict=True))
    finally:
        for s in sockets:
            s.close()
    results["_dir"] = (0, str(d))
    return results


@pytest.mark.parametrize("name, words", [(n, w) for n, _, w in CASES], ids=[c[0] for c in CASES])
def test_refused_in_one_line(outcomes, name, words):
    status, err = outcomes[name]
    assert status is not None, err  # no hang
    assert "Traceback" not in err, err[-2000:]
    assert status == 2, (status, err[-2000:])
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("wmr: error: "), err[-2000:]
    assert len(lines[0]) <= LONGEST_LINE, lines[0][:400]
    for word in words:
        assert word in lines[0], (word, lines[0])


# The motors ----------------------------------------------------------------------------------

def test_the_pid_core_refuses_a_huge_speed_and_cannot_overflow():
    """One measured 1e308 among valid samples jumped to -48 V then +48 V (eq. 15 overflowed to
    an infinite du, clamped to full scale): now refused, nothing updated."""
    from wmr_control.control.pid import PidParams, VelocityPid, WheelSpeedPid
    from wmr_control.graph.validation import wheel_speed_bound
    from wmr_control.model.robot import RobotParams

    for bound in (math.inf, wheel_speed_bound(RobotParams())):
        pid = WheelSpeedPid(PidParams(), 48.0, bound)
        before = [pid.update(3.0, 3.0, 2.9, 2.9) for _ in range(10)][-1]
        state = (pid.right.u, pid.right.e1, pid.left.u, pid.left.e1)
        for bad in ((3.0, 3.0, 1e308, 2.9), (1e308, -1e308, 0.0, 0.0), (3.0, 3.0, 2.9, -1e200)):
            with pytest.raises(ValueError):
                pid.update(*bad)
            assert (pid.right.u, pid.right.e1, pid.left.u, pid.left.e1) == state  # untouched
        after = pid.update(3.0, 3.0, 2.9, 2.9)
        assert abs(after.right - before.right) < 1.0  # no jump to full scale
    channel = VelocityPid(1e4, 1e6, 100.0, 1e-4, 48.0)  # the largest gains: q0 ~ 1e6
    with pytest.raises(ValueError):
        channel.update(1e303)  # q0 e would overflow


def test_wheel_speed_and_voltage_bounds_are_physical():
    from wmr_control.base.wheels import LEFT_JOINT, RIGHT_JOINT, wheel_pair
    from wmr_control.graph.validation import pose_problem, voltage_bound, wheel_speed_bound
    from wmr_control.model.robot import RobotParams

    robot = RobotParams()
    bound = wheel_speed_bound(robot)
    assert 10 * robot.max_wheel_speed < bound < 100.0  # ten times the no-load speed: 88 rad/s
    names = [LEFT_JOINT, RIGHT_JOINT]
    assert wheel_pair(names, [bound, -bound], "velocity", bound)[1] is None
    _, problem = wheel_pair(names, [1e308, 0.0], "velocity", bound, "rad/s")
    assert problem and "physical bound" in problem
    assert voltage_bound(robot) == pytest.approx(48.0)
    assert pose_problem(1e7, 0.0, 0.0, 0.0, 0.0, 1.0)  # beyond the waypoint bound (1e6 m)
    assert pose_problem(1e6, -1e6, 0.0, 0.0, 0.0, 1.0) is None


def _sent_to(sent: list, msg_type: type):
    """A publisher's stand-in: what would go out, in order, as messages (the nodes publish
    their per-step messages serialized)."""
    from rclpy.serialization import deserialize_message

    def publish(msg) -> None:
        sent.append(deserialize_message(msg, msg_type) if isinstance(msg, bytes) else msg)

    return publish


def _lockstep_pid(context):
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from wmr_control.nodes.pid_controller import PidController

    pid = PidController(context=context, parameter_overrides=[
        Parameter("lockstep", value=True), Parameter("stamp_tolerance", value=0.0)])
    sent: list = []
    pid.voltage_pub.publish = _sent_to(sent, JointState)  # what would go out, in order
    return pid, sent


def _step(pid, k, reference, measured, position=(0.0, 0.0)):
    from wmr_control.nodes.messages import stamp_of, wheel_msg

    stamp = stamp_of(10**9 + k * 5_000_000)
    pid._on_reference(wheel_msg(stamp, velocity=reference))
    pid._on_joints(wheel_msg(stamp, position=position, velocity=measured))


def test_pid_controller_turns_no_huge_input_into_a_bad_voltage(context):
    """Valid inputs at 200 Hz, then one joint_states of 1e308 and two references of +-1e308:
    297 of the next 298 voltages were NaN. Now the huge ones are dropped as NaN is."""
    pid, sent = _lockstep_pid(context)
    try:
        for k in range(50):
            _step(pid, k, (3.0, 3.0), (2.9, 2.9))
        _step(pid, 50, (3.0, 3.0), (1e308, 1e308))
        _step(pid, 51, (1e308, -1e308), (2.9, 2.9))
        _step(pid, 52, (-1e308, 1e308), (2.9, 2.9))
        for k in range(53, 350):
            _step(pid, k, (3.0, 3.0), (2.9, 2.9))
        volts = [tuple(m.effort) for m in sent]
        assert len(volts) == 347
        assert all(math.isfinite(u) and abs(u) <= 48.0 for pair in volts for u in pair)
        assert pid.guard.dropped == {"joint_states": 1, "wheel_speed_ref": 2}
    finally:
        pid.destroy_node()


def test_pid_controller_refuses_an_infinite_wheel_position(context):
    pid, sent = _lockstep_pid(context)
    try:
        _step(pid, 0, (3.0, 3.0), (2.9, 2.9), position=(math.inf, 0.0))
        _step(pid, 1, (3.0, 3.0), (2.9, 2.9), position=(2e9, 0.0))
        assert not sent and pid.guard.dropped == {"joint_states": 2}
        _step(pid, 2, (3.0, 3.0), (2.9, 2.9), position=(1e3, 0.0))
        assert len(sent) == 1
    finally:
        pid.destroy_node()


@pytest.mark.parametrize("output", [(math.nan, 1.0), (1.0, math.inf), (100.0, 1.0)])
def test_pid_controller_never_publishes_a_bad_voltage(context, output):
    """The last line: whatever the PID gives, a non-finite or out-of-range voltage goes out as
    0 V, the PID is reset, and /diagnostics says ERROR."""
    from wmr_control.base.wheels import WheelPair
    from wmr_control.graph.health import ERROR

    pid, sent = _lockstep_pid(context)
    try:
        _step(pid, 0, (3.0, 3.0), (2.9, 2.9))
        pid.pid.right.u = 5.0
        pid.pid.update = lambda *a: WheelPair(*output)
        _step(pid, 1, (3.0, 3.0), (2.9, 2.9))
        assert tuple(sent[-1].effort) == (0.0, 0.0)
        assert pid.pid.right.u == 0.0  # reset
        problems, values = pid._health(0)
        assert any(p is not None and p.level == ERROR and "refused 1 commands" in p.message
                   for p in problems), problems
        assert values["refused commands"] == 1
    finally:
        pid.destroy_node()


def test_fbl_controller_never_publishes_a_bad_wheel_speed(context):
    from sensor_msgs.msg import JointState

    from wmr_control.control.fbl import FblOutput
    from wmr_control.graph.health import ERROR
    from wmr_control.nodes.fbl_controller import FblController

    fbl = FblController(context=context)
    sent: list = []
    fbl.ref_pub.publish = _sent_to(sent, JointState)
    try:
        for out in (FblOutput(1e6, 1.0, 0.0, 0.0, False, False),
                    FblOutput(math.nan, 1.0, 0.0, 0.0, False, False)):
            fbl._publish(1, 0, out)
            assert tuple(sent[-1].velocity) == (0.0, 0.0)
        assert fbl.commands.refused == 2
        problems, _ = fbl._health(0)
        assert any(p is not None and p.level == ERROR for p in problems)
    finally:
        fbl.destroy_node()


def test_sim_plant_refuses_a_stale_initialpose_and_a_voltage_beyond_the_supply(context):
    from geometry_msgs.msg import PoseWithCovarianceStamped

    from wmr_control.nodes.messages import stamp_of, wheel_msg
    from wmr_control.nodes.sim_plant import SimPlant

    plant = SimPlant(context=context)
    try:
        now = plant._stamp_ns()
        msg = PoseWithCovarianceStamped()
        msg.header.frame_id = "odom"
        msg.pose.pose.position.x = 3.0
        msg.pose.pose.orientation.w = 1.0
        msg.header.stamp = stamp_of(now - 100 * 10**9)  # 100 s old
        plant._on_initial_pose(msg)
        assert plant.plant.state.pose.x == 0.0
        assert plant.guard.dropped == {"initialpose": 1}
        msg.header.stamp = stamp_of(now)
        plant._on_initial_pose(msg)
        assert plant.plant.state.pose.x == 3.0
        for effort in ((60.0, 0.0), (1e308, 1e308)):
            assert plant._valid_voltage(wheel_msg(stamp_of(now), effort=effort)) is None
        assert plant._valid_voltage(wheel_msg(stamp_of(now), effort=(48.0, -48.0))) == (48.0,
                                                                                        -48.0)
    finally:
        plant.destroy_node()


def test_refused_runs_write_no_file(outcomes):
    d = Path(outcomes["_dir"][1])
    assert not (d / "t.yaml").exists() and not (d / "x.png").exists()
    assert not (d / "same.out").exists() and not (d / "sw.csv").exists()


def test_tune_writes_no_params_file_from_a_non_finite_cost(tmp_path, monkeypatch, capfd):
    """The last line of wmr tune: whatever made the cost NaN, no "tuned" file is written."""
    import wmr_control.sim.tune as tune_module
    from wmr_control.cli.main import main

    def nan_tune(spec, bounds, *a, **k):
        keys = tuple(b.key for b in bounds)
        return tune_module.TuneResult(keys, dict.fromkeys(keys, -20.0),
                                      dict.fromkeys(keys, -30.0), math.nan, math.nan, 11, 1, 0.1)

    monkeypatch.setattr(tune_module, "tune", nan_tune)
    monkeypatch.setattr(tune_module, "compare", lambda *a, **k: [])
    monkeypatch.setattr(tune_module, "format_comparison", lambda rows: "")
    out = tmp_path / "t.yaml"
    code = main(["tune", "--trajectory", "line", "--duration", "3", "--holdout-duration", "3",
                 "--bounds", "fbl.k_l=-200:-5", "--budget", "11", "--workers", "1",
                 "--output", str(out)])
    err = capfd.readouterr().err
    assert code == 2 and "cost is not finite" in err and "no params file" in err
    assert not out.exists()


def test_a_lone_carrot_point_gives_no_cross_track_figure():
    """One sample made cross_track_rms_m the distance to a point (0.05 m, exit 0)."""
    import numpy as np

    from wmr_control.analysis.metrics import cross_track_distances, metric_problem

    assert np.all(np.isnan(cross_track_distances(np.array([[0.0, 0.0]]),
                                                 np.array([[0.05, 0.0]]))))
    assert metric_problem("cross_track_rms_settled_m", 1.5)
    assert metric_problem("cross_track_rms_settled_m", 2.0) is None
    assert metric_problem("cross_track_rms_m", 0.1) is None


# Ctrl-C early ----------------------------------------------------------------------------------

def test_a_stop_while_a_pool_worker_starts_leaves_no_worker_behind(monkeypatch):
    """A Ctrl-C as a worker is forked but before the pool has registered it (the first second
    of a pooled sweep) left it unregistered: it outlived the pool and printed a
    ``SemLock._rebuild`` traceback. Now the stop waits until it is registered and ended."""
    import multiprocessing.process
    import signal

    from wmr_control.sim import sweep

    started: list = []
    original = multiprocessing.process.BaseProcess.start

    def start(self):
        original(self)
        started.append(self)
        if len(started) == 1:
            signal.raise_signal(signal.SIGINT)  # the Ctrl-C, right after the fork

    monkeypatch.setattr(multiprocessing.process.BaseProcess, "start", start)
    tasks = [(sweep.SweepSpec("line", 3.0), i, {}) for i in range(2)]
    with pytest.raises(KeyboardInterrupt):
        list(sweep._results_local(tasks, 2))
    assert started and not any(p.is_alive() for p in started)


def test_wmr_holds_a_stop_from_its_first_line(tmp_path):
    """The stop handler is installed by entry's first lines, before anything else is imported:
    a Ctrl-C while the CLI's modules load (here: delivered right after entry is imported, as
    wmr's console script imports it) ends in 'wmr: interrupted' and 130, no traceback. Before,
    it was a KeyboardInterrupt traceback from the imports (or death by SIGINT)."""
    import subprocess
    import sys

    code = ("import sys, os, signal; sys.argv = ['/x/bin/wmr', 'bringup', '--lockstep', "
            "'--duration', '3']\n"
            "from wmr_control.cli.entry import main\n"
            "os.kill(os.getpid(), signal.SIGINT)\n"
            "sys.exit(main())\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120, cwd=tmp_path)
    assert proc.returncode == 130, proc.stderr[-2000:]
    assert proc.stderr.strip() == "wmr: interrupted", proc.stderr[-2000:]


def test_importing_entry_elsewhere_changes_no_handler():
    import signal

    from wmr_control.base import stop
    from wmr_control.cli import entry  # noqa: F401 - its import alone must change nothing

    assert stop._before == {} and signal.getsignal(signal.SIGINT) is not stop._remember
