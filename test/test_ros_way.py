"""Running it the ROS way from the venv: sourcing tools/venv.sh leaves the shell as it was, the
editable install is in the venv's ament index (what ros2 pkg/run/launch look up), and the
launch file's launch arguments win over every parameter file."""

from __future__ import annotations

import hashlib
import importlib.util
import math
import os
import shutil
import subprocess
import sys
import types
from pathlib import Path

import pytest
import yaml
from ros_helpers import EXECUTABLES

from wmr_control.graph import launch_plan
from wmr_control.paths.reference import make_path

REPO = Path(__file__).resolve().parents[1]
VENV = REPO / ".venv"
EXPORTS = {"PATH", "AMENT_PREFIX_PATH", "WMR_ROOT", "WMR_VENV"}


def clean_env() -> dict[str, str]:
    """This environment as before any `source tools/venv.sh` (./run-tests sourced it)."""
    env = {k: v for k, v in os.environ.items() if k not in EXPORTS}
    env["PATH"] = ":".join(p for p in os.environ["PATH"].split(":")
                           if p and Path(p) != VENV / "bin")
    return env


def bash(script: str, cwd: Path = REPO) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", "-c", script], cwd=cwd, capture_output=True, text=True,
                          env=clean_env(), timeout=120)


# --- 1. sourcing changes nothing but the exports ------------------------------------------

# Everything of a shell's state that a sourced script could leave behind, one item a line:
# options, shopt options, traps, umask, cwd, functions, variables (bash's own changing ones
# left out). Variables are printed by declare -p, so exported ones show as "declare -x".
SNAPSHOT = r"""
snap() {
  set -o; shopt; trap -p; umask; pwd; declare -F
  for __snap_v in $(compgen -v); do
    case $__snap_v in
      BASH*|_|__snap_v|PIPESTATUS|RANDOM|SRANDOM|SECONDS|LINENO|EPOCH*|FUNCNAME|COLUMNS|LINES)
        ;;
      *) declare -p "$__snap_v" ;;
    esac
  done
}
"""


def changed_lines(before: str, after: str) -> set[str]:
    return set(before.splitlines()) ^ set(after.splitlines())


def exported_names(lines: set[str]) -> set[str]:
    return {line.split()[2].split("=", 1)[0] for line in lines if line.startswith("declare -")}


@pytest.mark.parametrize("options", ["set +e +u", "set -u", "set +e; set -o noclobber"])
def test_sourcing_changes_only_the_exported_variables(tmp_path, options):
    proc = bash(f"""{SNAPSHOT}
        {options}
        snap > {tmp_path}/before
        source tools/venv.sh
        echo "status $?"
        false
        echo alive
        snap > {tmp_path}/after""")
    assert "status 0" in proc.stdout and "alive" in proc.stdout, proc.stderr
    changed = changed_lines((tmp_path / "before").read_text(), (tmp_path / "after").read_text())
    assert all(line.startswith("declare -x ") for line in changed), sorted(changed)
    assert exported_names(changed) == EXPORTS


def test_sourced_exports_point_at_the_venv():
    proc = bash('PATH=/usr/bin:/bin; unset AMENT_PREFIX_PATH; source tools/venv.sh; '
                'printf "%s\\n" "$PATH" "$AMENT_PREFIX_PATH" "$WMR_ROOT" "$WMR_VENV"')
    path, ament, root, venv = proc.stdout.splitlines()
    assert path == f"{VENV}/bin:/usr/bin:/bin"
    built = VENV / "ros_interfaces"  # tf2_msgs, nav2_msgs built there (tools/build_interfaces.sh)
    assert ament == str(VENV) + (f":{built}" if (built / "share").is_dir() else "")
    assert (root, venv) == (str(REPO), str(VENV))


def test_sourcing_twice_adds_nothing():
    proc = bash('source tools/venv.sh; a="$PATH|$AMENT_PREFIX_PATH"; source tools/venv.sh; '
                '[ "$a" = "$PATH|$AMENT_PREFIX_PATH" ] && echo same')
    assert proc.stdout.strip() == "same", proc.stdout + proc.stderr


@pytest.fixture
def repo_without_venv(tmp_path) -> Path:
    """The set-up scripts and the launchers in a copy of the repository that has no .venv."""
    root = tmp_path / "repo"
    for name in ("wmr", "run-tests", "requirements.txt", "setup.py"):
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / name, root / name)
    shutil.copytree(REPO / "tools", root / "tools")
    return root


def test_a_failed_set_up_returns_1_with_one_line_and_keeps_the_shell(repo_without_venv,
                                                                   tmp_path):
    proc = bash(f"""{SNAPSHOT}
        export WMR_PYTHON=/nonexistent/python3.11
        snap > {tmp_path}/before
        source tools/venv.sh
        echo "status $?"
        snap > {tmp_path}/after""", cwd=repo_without_venv)
    assert "status 1" in proc.stdout
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and lines[0].startswith(
        "wmr: error: /nonexistent/python3.11 not found"), proc.stderr
    # no option set, nothing exported, the shell still runs
    changed = changed_lines((tmp_path / "before").read_text(), (tmp_path / "after").read_text())
    assert changed == set()
    assert not (repo_without_venv / ".venv").exists()


@pytest.mark.parametrize("launcher", ["./wmr", "./run-tests"])
def test_a_failed_set_up_fails_the_launchers(repo_without_venv, launcher):
    env = {**clean_env(), "WMR_PYTHON": "/nonexistent/python3.11"}
    proc = subprocess.run([launcher, "--help"], cwd=repo_without_venv, capture_output=True,
                          text=True, env=env, timeout=60)
    assert proc.returncode == 1
    assert proc.stdout == ""  # neither ruff nor pytest nor wmr ran
    assert proc.stderr.startswith("wmr: error: /nonexistent/python3.11 not found")
    assert len(proc.stderr.splitlines()) == 1, proc.stderr


# --- 2. the editable install is in the venv's ament index --------------------------------

@pytest.fixture
def venv_ament_prefix_path(monkeypatch) -> str:
    """AMENT_PREFIX_PATH as `source tools/venv.sh` exports it, set in this process."""
    proc = bash('source tools/venv.sh && printf %s "$AMENT_PREFIX_PATH"')
    assert proc.returncode == 0, proc.stderr
    monkeypatch.setenv("AMENT_PREFIX_PATH", proc.stdout)
    return proc.stdout


def test_the_package_is_found_under_the_venv_prefix(venv_ament_prefix_path):
    from ament_index_python.packages import get_package_prefix, get_package_share_directory

    assert Path(get_package_prefix("wmr_control")) == VENV
    share = Path(get_package_share_directory("wmr_control"))
    assert share == VENV / "share" / "wmr_control"
    for name in ("package.xml", "config/robot.yaml", "config/wmr_control.yaml",
                 "launch/wmr_sim.launch.py"):
        # the repository's file itself: an edit shows without a new set-up
        assert (share / name).resolve() == (REPO / name).resolve(), name
        assert (share / name).read_bytes() == (REPO / name).read_bytes()


@pytest.mark.parametrize("name", EXECUTABLES)
def test_ros2_run_finds_the_executables(venv_ament_prefix_path, name):
    from ament_index_python.packages import get_package_prefix

    # ros2run (and launch_ros) look for <prefix>/lib/<package>/<executable>
    exe = Path(get_package_prefix("wmr_control")) / "lib" / "wmr_control" / name
    assert exe.is_file() and os.access(exe, os.X_OK)


def test_an_executable_from_lib_runs(venv_ament_prefix_path):
    proc = subprocess.run([str(VENV / "lib" / "wmr_control" / "wmr"), "params"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and "ros__parameters" in proc.stdout, proc.stderr


def stamp(root: Path) -> str:
    data = (root / "requirements.txt").read_bytes() + (root / "setup.py").read_bytes()
    return hashlib.sha256(data).hexdigest()[:16]


@pytest.fixture
def installed_copy(tmp_path) -> Path:
    """A copy of the repository whose .venv looks installed (stamp, console scripts in bin),
    so that sourcing venv.sh there only does the ament registration."""
    root = tmp_path / "repo"
    for name in ("requirements.txt", "setup.py", "package.xml"):
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO / name, root / name)
    for folder in ("tools", "config", "launch", "resource"):
        shutil.copytree(REPO / folder, root / folder,
                        ignore=shutil.ignore_patterns("__pycache__"))
    bindir = root / ".venv" / "bin"
    bindir.mkdir(parents=True)
    # a tf2_msgs and a nav2_msgs on its Python path (as on a ROS install), so the set-up
    # builds none
    stubs = root / "stub"
    for module, cls in (("tf2_msgs/msg.py", "TFMessage"), ("nav2_msgs/action.py", "FollowPath")):
        (stubs / module).parent.mkdir(parents=True)
        (stubs / module).parent.joinpath("__init__.py").write_text("")
        (stubs / module).write_text(f"class {cls}:\n    pass\n")
    (bindir / "python").write_text(
        f'#!/bin/sh\nPYTHONPATH={stubs} exec {sys.executable} "$@"\n')
    (bindir / "python").chmod(0o755)
    for name in EXECUTABLES:
        (bindir / name).write_text(f"#!/bin/sh\necho {name}\n")
        (bindir / name).chmod(0o755)
    (root / ".venv" / ".wmr-stamp").write_text(stamp(root) + "\n")
    return root


def source_in(root: Path) -> None:
    proc = bash("source tools/venv.sh", cwd=root)
    assert proc.returncode == 0, proc.stderr


def test_registration_follows_new_and_removed_files(installed_copy):
    root = installed_copy
    share = root / ".venv" / "share" / "wmr_control"
    source_in(root)
    assert (root / ".venv/share/ament_index/resource_index/packages/wmr_control").is_file()
    assert (share / "config" / "robot.yaml").read_bytes() == (
        root / "config" / "robot.yaml").read_bytes()
    assert sorted(p.name for p in (root / ".venv/lib/wmr_control").iterdir()) == sorted(
        EXECUTABLES)
    out = subprocess.run([str(root / ".venv/lib/wmr_control/sim_plant")], capture_output=True,
                         text=True, timeout=10).stdout
    assert out == "sim_plant\n"

    (root / "config" / "robot.yaml").write_text("# edited\n")  # an edit shows at once
    assert (share / "config" / "robot.yaml").read_text() == "# edited\n"

    (root / "config" / "extra.yaml").write_text("a: 1\n")
    (root / "launch" / "other.launch.py").write_text("")
    (root / "launch" / "wmr_sim.launch.py").unlink()
    source_in(root)
    assert (share / "config" / "extra.yaml").read_text() == "a: 1\n"
    assert (share / "launch" / "other.launch.py").is_file()
    assert not os.path.lexists(share / "launch" / "wmr_sim.launch.py")


def test_registration_is_redone_when_the_stamp_changes(installed_copy):
    root = installed_copy
    source_in(root)
    target = root / ".venv" / "lib" / "wmr_control" / "record"
    target.unlink()  # unnoticed while nothing it depends on changes (cheap check only)
    source_in(root)
    assert not os.path.lexists(target)
    with open(root / "requirements.txt", "a") as f:
        f.write("# changed\n")
    (root / ".venv" / ".wmr-stamp").write_text(stamp(root) + "\n")  # as after a reinstall
    source_in(root)
    assert target.is_file() and os.access(target, os.X_OK)


def test_registration_refuses_a_missing_console_script(installed_copy):
    root = installed_copy
    (root / ".venv" / "bin" / "carrot").unlink()
    proc = bash("source tools/venv.sh; echo status $?", cwd=root)
    assert proc.stdout.strip() == "status 1"
    assert proc.stderr.startswith("wmr: error: cannot register wmr_control")
    assert "bin/carrot" in proc.stderr


# --- 3. the launch arguments win ---------------------------------------------------------

SHARE = "/opt/share/wmr_control"
DEFAULTS = [f"{SHARE}/config/robot.yaml", f"{SHARE}/config/wmr_control.yaml"]


@pytest.fixture
def params_file(tmp_path) -> str:
    path = tmp_path / "mine.yaml"
    path.write_text("/**:\n  ros__parameters:\n    lockstep: false\n")
    return str(path)


def test_launch_arguments_come_after_every_file(params_file):
    args = {"trajectory": "mixed", "lockstep": "true", "params_file": params_file}
    got = {name: launch_plan.node_parameters(name, args, SHARE) for name in launch_plan.NODES}
    files = DEFAULTS + [params_file]
    mixed = make_path("mixed").sample(0.0)  # the robot on the start, heading along it
    start = {"initial.x": 0.0, "initial.y": 0.0,
             "initial.theta": pytest.approx(math.atan2(mixed.vy, mixed.vx), abs=1e-4)}
    assert got == {
        "sim_plant": files + [{"lockstep": True, **start}],  # owns the clock: no use_sim_time
        "carrot": files + [{"lockstep": True, "use_sim_time": True, "trajectory": "mixed"}],
        "fbl_controller": files + [{"lockstep": True, "use_sim_time": True}],
        "pid_controller": files + [{"lockstep": True, "use_sim_time": True}],
        "markers": files + [{"use_sim_time": True}],  # watches the loop: no lockstep of its own
    }


def test_the_launch_puts_the_robot_on_the_paths_start_unless_the_params_file_does(tmp_path):
    """The lemniscate starts at 45 deg: sim_plant's default heading 0 would start it 45 deg off
    (a jolt); a params_file placing the robot keeps its place."""
    got = launch_plan.node_parameters("sim_plant", {"trajectory": "lemniscate"}, SHARE)[-1]
    assert got["initial.theta"] == pytest.approx(math.pi / 4, abs=1e-4)
    mine = tmp_path / "placed.yaml"
    mine.write_text("sim_plant:\n  ros__parameters:\n    initial.x: 1.0\n")
    got = launch_plan.node_parameters("sim_plant", {"trajectory": "lemniscate",
                                                    "params_file": str(mine)}, SHARE)[-1]
    assert "initial.theta" not in got


def test_without_arguments_the_files_decide_but_lockstep_is_off():
    for name in launch_plan.CONTROL_NODES:
        assert launch_plan.node_parameters(name, {}, SHARE) == DEFAULTS + [{"lockstep": False}]
    assert launch_plan.node_parameters("markers", {}, SHARE) == DEFAULTS + [{}]


def test_plan_gives_every_node_its_namespace():
    plans = launch_plan.plan({"namespace": "robot1", "lockstep": "False"}, SHARE)
    assert [(p.name, p.namespace) for p in plans] == [
        (n, "robot1") for n in ("sim_plant", "carrot", "fbl_controller", "pid_controller",
                                "markers")]
    assert all(p.parameters[-1] == {"lockstep": False} for p in plans
               if p.name in launch_plan.CONTROL_NODES)


def test_base_mode_starts_the_base_instead_of_the_tracking_graph(params_file):
    plans = launch_plan.plan({"base": "true", "lockstep": "true", "params_file": params_file},
                             SHARE)
    files = DEFAULTS + [params_file]
    assert {p.name: p.parameters for p in plans} == {
        "sim_plant": files + [{"lockstep": True}],
        "pid_controller": files + [{"lockstep": True, "use_sim_time": True}],
        "diff_drive": files + [{"lockstep": True, "use_sim_time": True}],
        "markers": files + [{"use_sim_time": True}],
    }
    assert [p.name for p in launch_plan.plan({"base": "false"}, SHARE)] == list(
        launch_plan.NODES)
    with pytest.raises(launch_plan.LaunchArgumentError, match="base: expected true or false"):
        launch_plan.plan({"base": "yes please"}, SHARE)


def test_launch_file_in_base_mode(monkeypatch):
    _, nodes = launched_nodes(monkeypatch, {"base": "true"})
    assert sorted(nodes) == sorted(launch_plan.BASE_NODES)
    assert nodes["diff_drive"]["executable"] == "diff_drive"


def test_launch_file_with_foxglove(monkeypatch):
    declared, nodes = launched_nodes(monkeypatch, {"foxglove": "true",
                                                   "foxglove_address": "0.0.0.0"})
    assert (declared["foxglove"], declared["foxglove_port"]) == ("false", "")
    assert sorted(nodes) == sorted([*launch_plan.NODES, "foxglove_bridge"])
    bridge = nodes["foxglove_bridge"]
    assert (bridge["package"], bridge["executable"]) == ("wmr_control", "foxglove_bridge")
    assert bridge["parameters"][-1] == {"address": "0.0.0.0"}  # the port: the files' 8765


def test_foxglove_adds_the_live_view_on_its_port():
    plans = {p.name: p for p in launch_plan.plan(
        {"foxglove": "true", "foxglove_port": "9001", "lockstep": "true",
         "namespace": "robot1"}, SHARE)}
    assert list(plans) == [*launch_plan.NODES, "foxglove_bridge"]
    bridge = plans["foxglove_bridge"]
    assert bridge.parameters == DEFAULTS + [{"use_sim_time": True, "port": 9001}]
    assert (bridge.namespace, bridge.remappings) == ("robot1", (("/clock", "/robot1/clock"),))
    base = [p.name for p in launch_plan.plan({"base": "true", "foxglove": "1"}, SHARE)]
    assert base == [*launch_plan.BASE_NODES, "foxglove_bridge"]
    assert "foxglove_bridge" not in [p.name for p in launch_plan.plan({}, SHARE)]


@pytest.mark.parametrize(("args", "words"), [
    ({"foxglove": "true", "foxglove_port": "65536"}, "foxglove_port: port must be an integer"),
    ({"foxglove_port": "-1"}, "foxglove_port: port must be an integer in 0..65535"),
    ({"foxglove_address": "a b"}, "foxglove_address: address must be a host name"),
    ({"foxglove": "on"}, "foxglove: expected true or false"),
    ({"lockstep": "maybe"}, "lockstep: expected true or false, got 'maybe'"),
    ({"trajectory": "zigzag"}, "trajectory: unknown trajectory 'zigzag'"),
    ({"params_file": "/nonexistent/mine.yaml"}, "params_file: no such file"),
    ({"trajectroy": "mixed"}, "unknown launch argument(s): trajectroy"),
    ({"namespace": "robot-1", "lockstep": "true"}, "launch argument namespace:"),
    ({"namespace": "robot1//x"}, "launch argument namespace:"),
])
def test_bad_launch_arguments_are_refused_by_name(args, words):
    with pytest.raises(launch_plan.LaunchArgumentError) as err:
        launch_plan.plan(args, SHARE)
    assert words in str(err.value)


def launch_ros_command_line(name: str, namespace: str, parameters: list, tmp: Path,
                            ) -> list[str]:
    """The --ros-args launch_ros 0.26 gives a Node (actions/node.py, _perform_substitutions):
    each file as --params-file, each dict written as a file keyed by the node's full name."""
    args = ["--ros-args"]
    for i, source in enumerate(parameters):
        if isinstance(source, dict):
            path = tmp / f"launch_params_{i}.yaml"
            full = f"/{namespace}/{name}" if namespace else f"/{name}"
            path.write_text(yaml.safe_dump({full: {"ros__parameters": source}}))
            source = str(path)
        args += ["--params-file", source]
    return args


@pytest.mark.parametrize("key", ["/carrot", "carrot", "/**"])
def test_launch_arguments_win_in_rcl(context, tmp_path, key):
    """The plan's order, applied by rcl itself, against a params_file that says otherwise
    (keyed the way ros2 param dump writes it, by node name, or for every node)."""
    from rclpy.node import Node

    mine = tmp_path / "mine.yaml"
    mine.write_text(yaml.safe_dump({key: {"ros__parameters": {
        "trajectory": "circle", "lockstep": False, "use_sim_time": False, "rate": 123.0}}}))
    args = {"trajectory": "mixed", "lockstep": "true", "params_file": str(mine)}
    plan = {p.name: p for p in launch_plan.plan(args, str(REPO))}["carrot"]
    node = Node("carrot", context=context, automatically_declare_parameters_from_overrides=True,
                cli_args=launch_ros_command_line("carrot", "", plan.parameters, tmp_path))
    try:
        got = {n: node.get_parameter(n).value
               for n in ("trajectory", "lockstep", "use_sim_time", "rate", "speed")}
    finally:
        node.destroy_node()
    # The launch arguments win. The rest of the user's file wins over the package defaults
    # when keyed by the node; a '/**' entry does not beat wmr_control.yaml's 'carrot' entry
    # (rcl applies entries in the order their keys first appeared: robot.yaml's '/**' first).
    rate = 200.0 if key == "/**" else 123.0
    assert got == {"trajectory": "mixed", "lockstep": True, "use_sim_time": True,
                   "rate": rate, "speed": 0.5}


class Sub:
    """Stand-in for a launch substitution: resolved by perform(context)."""

    def __init__(self, fn):
        self.fn = fn

    def perform(self, context):
        return self.fn(context)


def fake_launch_modules() -> dict[str, types.ModuleType]:
    """Just enough of launch and launch_ros for a launch file to build its description."""
    mods = {name: types.ModuleType(name) for name in (
        "launch", "launch.actions", "launch.substitutions", "launch_ros", "launch_ros.actions",
        "launch_ros.substitutions", "launch_ros.parameter_descriptions")}

    class LaunchDescription:
        def __init__(self, entities=()):
            self.entities = list(entities)

    class Action:
        def __init__(self, *args, **kwargs):
            self.args, self.kwargs = args, kwargs

    class DeclareLaunchArgument(Action):
        pass

    class OpaqueFunction(Action):
        pass

    class Node(Action):
        pass

    def launch_configuration(name):
        return Sub(lambda ctx: ctx.launch_configurations[name])

    def path_join(parts):
        return Sub(lambda ctx: "/".join(p.perform(ctx) if isinstance(p, Sub) else p
                                        for p in parts))

    def parameter_value(value, value_type=str):
        return Sub(lambda ctx: yaml.safe_load(value.perform(ctx)))

    mods["launch"].LaunchDescription = LaunchDescription
    mods["launch.actions"].DeclareLaunchArgument = DeclareLaunchArgument
    mods["launch.actions"].OpaqueFunction = OpaqueFunction
    mods["launch.substitutions"].LaunchConfiguration = launch_configuration
    mods["launch.substitutions"].PathJoinSubstitution = path_join
    mods["launch_ros.actions"].Node = Node
    mods["launch_ros.substitutions"].FindPackageShare = lambda pkg: Sub(lambda ctx: SHARE)
    mods["launch_ros.parameter_descriptions"].ParameterValue = parameter_value
    return mods


def resolve(value, context):
    if isinstance(value, Sub):
        return resolve(value.perform(context), context)
    if isinstance(value, dict):
        return {k: resolve(v, context) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [resolve(v, context) for v in value]
    return value


def launched_nodes(monkeypatch, given: dict[str, str]) -> tuple[dict, dict]:
    """Load launch/wmr_sim.launch.py on the fakes, run it with the launch arguments ``given``:
    the declared arguments' defaults, and each started node's resolved Node(...) kwargs."""
    for name, module in fake_launch_modules().items():
        monkeypatch.setitem(sys.modules, name, module)
    monkeypatch.setattr(sys, "dont_write_bytecode", True)
    spec = importlib.util.spec_from_file_location("wmr_sim_launch",
                                                  REPO / "launch" / "wmr_sim.launch.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    description = module.generate_launch_description()
    declared = {e.args[0]: e.kwargs.get("default_value") for e in description.entities
                if type(e).__name__ == "DeclareLaunchArgument"}
    context = types.SimpleNamespace(launch_configurations={**declared, **given})
    declared = {k: resolve(v, context) for k, v in declared.items()}
    context.launch_configurations = {**declared, **given}
    nodes = []
    for entity in description.entities:
        if type(entity).__name__ == "OpaqueFunction":
            nodes += entity.kwargs["function"](context)
        elif type(entity).__name__ == "Node":
            nodes.append(entity)
    return declared, {n.kwargs["name"]: resolve(n.kwargs, context) for n in nodes}


def test_launch_file_applies_the_launch_arguments_last(monkeypatch, params_file):
    declared, nodes = launched_nodes(monkeypatch, {"trajectory": "mixed", "lockstep": "true",
                                                   "params_file": params_file})
    assert sorted(nodes) == sorted(launch_plan.NODES)
    carrot = nodes["carrot"]
    assert (carrot["package"], carrot["executable"]) == ("wmr_control", "carrot")
    assert carrot["parameters"] == DEFAULTS + [params_file, {
        "lockstep": True, "use_sim_time": True, "trajectory": "mixed"}]
    assert nodes["sim_plant"]["parameters"][-1] == {
        "lockstep": True, **launch_plan.start_on_path(
            launch_plan.check_arguments({"trajectory": "mixed"}), SHARE)}  # on the start
    assert declared == {a.name: a.default for a in launch_plan.ARGUMENTS}


def test_launch_file_builds_its_nodes_through_the_plan(monkeypatch):
    calls = []
    real = launch_plan.plan

    def spy(args, share):
        calls.append((dict(args), share))
        return real(args, share)

    monkeypatch.setattr(launch_plan, "plan", spy)
    _, nodes = launched_nodes(monkeypatch, {"namespace": "robot1", "lockstep": "true"})
    assert len(calls) == 1 and calls[0][1] == SHARE
    expected = {p.name: p for p in real(calls[0][0], SHARE)}
    assert {name: (kw["namespace"], kw["parameters"], kw["remappings"])
            for name, kw in nodes.items()} == {
        name: (p.namespace, p.parameters, [list(r) for r in p.remappings])
        for name, p in expected.items()}


@pytest.mark.parametrize(("args", "clock"), [
    ({"namespace": "robot1", "lockstep": "true"}, "/robot1/clock"),
    ({"namespace": "/robot1", "lockstep": "true"}, "/robot1/clock"),
    ({"namespace": "robot1"}, None),  # the wall clock: nothing to keep apart
    ({"lockstep": "true"}, None),  # one graph: /clock
])
def test_a_namespaced_lockstep_launch_keeps_its_own_clock(monkeypatch, args, clock):
    """Two robots launched in one domain in lockstep each follow their own plant's clock, as
    two namespaced bringups do (test_namespaces)."""
    _, nodes = launched_nodes(monkeypatch, args)
    assert {name: kw["remappings"] for name, kw in nodes.items()} == {
        name: [["/clock", clock]] if clock else [] for name in launch_plan.NODES}
