"""The decisions of tools/build_interfaces.sh, the set-up's build of the ROS interface packages
that have no wheel (tools/interfaces/: tf2_msgs, nav2_msgs), on a stand-in venv: build nothing
where every package imports, only the missing ones where some do, all of them in one colcon
run, once; one line naming what is missing and the log. The real builds' results are tested
in test_tf2_msgs.py and test_nav2_msgs.py."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy
import pytest

REPO = Path(__file__).resolve().parents[1]
PACKAGES = ["nav2_msgs", "tf2_msgs"]  # tools/interfaces/, in the script's (sorted) order

FAKE_PYTHON = r"""#!/bin/bash
# stand-in venv python: logs its calls. A package imports where $SYSTEM/<package> exists (as on
# a ROS install), or where the set-up's .pth is in place and $BUILT/<package> exists.
args="$*"; echo "python ${args//$'\n'/ }" >> "$CALLS"  # one line a call
imports() { [ -e "$SYSTEM/$1" ] || { [ -e "$PTH" ] && [ -e "$BUILT/$1" ]; }; }
case "$2" in
  "# wmr: which packages import"*)
    ok=()
    for full in "${@:3}"; do
      pkg="${full%%.*}"
      if imports "$pkg"; then ok+=("$pkg"); fi
    done
    printf '%s\n' "${ok[@]}" | sort -u | tr '\n' ' '; echo; exit 0 ;;
  "# wmr: load check"*)
    for full in "${@:4}"; do
      imports "${full%%.*}" || { echo "No module named '${full%%.*}'"; exit 1; }
    done
    exit 0 ;;
esac
if [ "$1" = -m ] && [ "$2" = pip ]; then echo "pip (stand-in) ${*:3}"; exit 0; fi
exec "$REAL_PYTHON" "$@"
"""
FAKE_COLCON = r"""#!/bin/bash
# stand-in colcon: $COLCON_RESULT says what it does; it "builds" each --base-paths package
echo "colcon $*" >> "$CALLS"
if [ "$COLCON_RESULT" = fail ]; then
  echo 'CMake Error at share/rosidl_default_generators/cmake/x.cmake:21 (find_package):'
  echo '  Could not find a package configuration file provided by "rosidl_core_generators"'
  exit 1
fi
prefix="$(echo "$*" | sed 's/.*--install-base \([^ ]*\).*/\1/')"
paths="$(echo "$*" | sed 's/.*--base-paths \(.*\) --build-base.*/\1/')"
for dir in $paths; do
  pkg="$(basename "$dir")"
  mkdir -p "$prefix/lib/python3.11/site-packages/$pkg" "$prefix/share/$pkg"
  touch "$BUILT/$pkg"
done
"""
WHEEL_CMAKE = ("set_target_properties(x PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "
               '"${_IMPORT_PREFIX}/include;/opt/python/cp311-cp311/include/python3.11;'
               '/opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include")\n')


class Standin:
    """A copy of the build script and its inputs, and a stand-in venv (python, colcon, one
    wheel CMake file naming the build machine's include dirs)."""

    def __init__(self, tmp_path: Path):
        self.root = tmp_path / "repo"
        (self.root / "tools").mkdir(parents=True)
        shutil.copy2(REPO / "tools" / "build_interfaces.sh", self.root / "tools")
        shutil.copytree(REPO / "tools" / "interfaces", self.root / "tools" / "interfaces")
        shutil.copy2(REPO / "requirements-build.txt", self.root)
        self.venv = self.root / ".venv"
        self.site.mkdir(parents=True)
        (self.venv / ".wmr-stamp").write_text("0123456789abcdef\n")
        self.wheel_cmake = self.venv / "share" / "geometry_msgs" / "cmake" / "gExport.cmake"
        self.wheel_cmake.parent.mkdir(parents=True)
        self.wheel_cmake.write_text(WHEEL_CMAKE)
        for name, text in (("python", FAKE_PYTHON), ("colcon", FAKE_COLCON)):
            (self.venv / "bin").mkdir(exist_ok=True)
            (self.venv / "bin" / name).write_text(text)
            (self.venv / "bin" / name).chmod(0o755)
        self.calls = tmp_path / "calls"
        self.system = tmp_path / "system"  # the packages "a ROS install" has
        self.built = tmp_path / "built"  # the packages the stand-in colcon built
        self.system.mkdir()
        self.built.mkdir()
        self.env = {**os.environ, "CALLS": str(self.calls), "SYSTEM": str(self.system),
                    "BUILT": str(self.built), "PTH": str(self.site / "wmr_ros_interfaces.pth"),
                    "REAL_PYTHON": sys.executable, "COLCON_RESULT": "succeed"}
        self.env.pop("PYTHONPATH", None)

    def called(self) -> list[str]:
        return self.calls.read_text().splitlines() if self.calls.exists() else []

    def colcon_runs(self) -> list[str]:
        return [c for c in self.called() if c.startswith("colcon ")]

    def base_paths(self, colcon: str) -> list[str]:
        paths = colcon.split("--base-paths ", 1)[1].split(" --build-base", 1)[0].split()
        return [Path(p).name for p in paths]

    @property
    def site(self) -> Path:
        return self.venv / "lib" / "python3.11" / "site-packages"

    @property
    def prefix(self) -> Path:
        return self.venv / "ros_interfaces"


@pytest.fixture
def standin(tmp_path) -> Standin:
    return Standin(tmp_path)


def run(standin: Standin, *args: str, **env: str) -> subprocess.CompletedProcess:
    """The script run on the stand-in (its calls logged afresh)."""
    standin.calls.unlink(missing_ok=True)
    return subprocess.run(
        ["bash", str(standin.root / "tools" / "build_interfaces.sh"), *args, str(standin.root),
         str(standin.venv)], capture_output=True, text=True, timeout=60,
        env={**standin.env, **env})


def test_the_packages_are_tf2_msgs_and_nav2_msgs():
    found = sorted(p.parent.name for p in (REPO / "tools" / "interfaces").glob("*/package.xml"))
    assert found == PACKAGES


def test_builds_nothing_where_every_package_imports(standin):
    for pkg in PACKAGES:  # as on a ROS install with both
        (standin.system / pkg).touch()
    proc = run(standin)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert not any(c.startswith("colcon") or " pip " in c for c in standin.called())
    probes = [c for c in standin.called() if "which packages import" in c]
    assert len(probes) == 1  # one process asks for every package
    assert "tf2_msgs.msg.TFMessage" in probes[0] and "nav2_msgs.action.FollowPath" in probes[0]
    assert not standin.prefix.exists()
    assert run(standin, "--check").returncode == 0
    again = run(standin)
    assert again.returncode == 0 and standin.called() == []  # the stamp: not even python
    other_path = run(standin, PYTHONPATH="/elsewhere")  # another Python path: looked at again
    assert other_path.returncode == 0 and len(standin.called()) == 1


def test_builds_all_missing_packages_once_in_one_colcon_run_then_reuses_them(standin):
    assert run(standin, "--check").returncode == 1
    proc = run(standin)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.splitlines()[-1].startswith("wmr: nav2_msgs, tf2_msgs built in ")
    called = standin.called()
    (colcon,) = standin.colcon_runs()
    assert any(c.startswith("python -m pip install") and "requirements-build.txt" in c
               for c in called)
    assert f"--install-base {standin.prefix} " in colcon
    assert standin.base_paths(colcon) == PACKAGES
    assert f"--base-paths {standin.root}/tools/interfaces/nav2_msgs " in colcon
    assert f"-DPython3_EXECUTABLE={standin.venv}/bin/python" in colcon
    # the hooks: Python path (.pth), libraries (a ros_*.libs dir the bootstrapper adds)
    assert (standin.site / "wmr_ros_interfaces.pth").read_text() == (
        f"{standin.prefix}/lib/python3.11/site-packages\n")
    assert os.readlink(standin.site / "ros_wmr_interfaces.libs") == f"{standin.prefix}/lib"
    # the load check was asked about every interface built, from the prefix
    (check,) = [c for c in called if "load check" in c]
    assert check.endswith(f" {standin.prefix} nav2_msgs.action.FollowPath tf2_msgs.msg.TFMessage")
    # the wheel's CMake file now names this interpreter's include dirs
    patched = standin.wheel_cmake.read_text()
    assert "/opt/python" not in patched
    assert f";{sysconfig.get_paths()['include']};{numpy.get_include()}\"" in patched
    # reused: the next set-up does nothing, cheaply, whatever the Python path
    assert run(standin, "--check").returncode == 0
    again = run(standin, PYTHONPATH="/elsewhere")
    assert again.returncode == 0 and again.stderr == "" and standin.called() == []
    # a change to a package is built again (both: one prefix, one run)
    msg = standin.root / "tools" / "interfaces" / "tf2_msgs" / "msg" / "TFMessage.msg"
    msg.write_text(msg.read_text() + "# changed\n")
    assert run(standin).returncode == 0
    (colcon,) = standin.colcon_runs()
    assert standin.base_paths(colcon) == PACKAGES


def test_builds_only_the_package_that_does_not_import(standin):
    (standin.system / "tf2_msgs").touch()  # a ROS install with tf2_msgs but no nav2_msgs
    ros = "/opt/ros/jazzy/lib/python3.11/site-packages"
    proc = run(standin, PYTHONPATH=ros)
    assert proc.returncode == 0, proc.stderr
    assert "wmr: building nav2_msgs into " in proc.stderr
    (colcon,) = standin.colcon_runs()
    assert standin.base_paths(colcon) == ["nav2_msgs"]
    assert "PYTHONPATH" not in colcon  # (colcon runs without the caller's Python path)
    # the prefix holds only what was built: it shadows the system's tf2_msgs nowhere
    assert sorted(p.name for p in (standin.prefix / "share").iterdir()) == ["nav2_msgs"]
    assert sorted(p.name for p in (standin.prefix / "lib/python3.11/site-packages").iterdir()) \
        == ["nav2_msgs"]
    (check,) = [c for c in standin.called() if "load check" in c]
    assert check.endswith(f" {standin.prefix} nav2_msgs.action.FollowPath")
    assert run(standin, "--check", PYTHONPATH=ros).returncode == 0
    # the answer "tf2_msgs imports" came from that Python path: without it, look again, and
    # build both
    assert run(standin, "--check").returncode == 1
    (standin.system / "tf2_msgs").unlink()
    assert run(standin).returncode == 0
    (colcon,) = standin.colcon_runs()
    assert standin.base_paths(colcon) == PACKAGES


def test_a_build_of_earlier_goes_where_the_machine_now_has_every_package(standin):
    assert run(standin).returncode == 0
    assert (standin.prefix / "share" / "tf2_msgs").is_dir()
    for pkg in PACKAGES:
        (standin.system / pkg).touch()
    (standin.root / "requirements-build.txt").write_text("# changed\n")  # a new stamp
    proc = run(standin)
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr
    assert standin.colcon_runs() == []
    # no prefix left for tools/venv.sh to put ahead of the system's packages
    assert not standin.prefix.exists()
    assert not (standin.site / "wmr_ros_interfaces.pth").exists()
    assert not os.path.lexists(standin.site / "ros_wmr_interfaces.libs")


def test_a_failing_build_says_what_is_missing_and_where_the_log_is(standin):
    proc = run(standin, COLCON_RESULT="fail")
    assert proc.returncode == 1
    *progress, last = proc.stderr.splitlines()
    log = standin.venv / "ros_interfaces.build" / "build.log"
    assert last == (f"wmr: error: building nav2_msgs, tf2_msgs failed (CMake package "
                    f"rosidl_core_generators not found); log: {log}")
    assert all(line.startswith("wmr: building nav2_msgs, tf2_msgs") for line in progress)
    assert "rosidl_core_generators" in log.read_text()
    assert not (standin.site / "wmr_ros_interfaces.pth").exists()
    assert run(standin, "--check").returncode == 1  # not marked as built


def test_a_build_that_does_not_load_says_so_in_one_line(standin):
    (standin.venv / "bin" / "colcon").write_text("#!/bin/bash\nexit 0\n")  # builds nothing
    proc = run(standin)
    assert proc.returncode == 1
    last = proc.stderr.splitlines()[-1]
    assert last == (f"wmr: error: nav2_msgs, tf2_msgs built into {standin.prefix} but they do "
                    f"not load (No module named 'nav2_msgs'); log: "
                    f"{standin.venv}/ros_interfaces.build/build.log")
    assert run(standin, "--check").returncode == 1


def test_missing_build_tools_are_named_in_one_line(standin, tmp_path):
    bindir = tmp_path / "bin"  # this machine's commands, less cmake
    bindir.mkdir()
    for tool in Path("/usr/bin").iterdir():
        if tool.name != "cmake":
            (bindir / tool.name).symlink_to(tool)
    (standin.system / "tf2_msgs").touch()
    proc = run(standin, PATH=str(bindir))
    assert proc.returncode == 1
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, proc.stderr
    assert lines[0].startswith(f"wmr: error: no nav2_msgs in {standin.venv}, and building it "
                               "needs cmake (")
    assert lines[0].endswith("or use a ROS 2 Jazzy install that has it)")
    assert not any(c.startswith("colcon") or " pip " in c for c in standin.called())
    assert not (standin.venv / "ros_interfaces.build").exists()
