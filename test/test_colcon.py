"""The package builds with colcon as an ament_python package (the ROS-workspace way)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest
from ros_helpers import EXECUTABLES


@pytest.fixture
def workspace(colcon_install):
    return colcon_install


@pytest.mark.parametrize("name", EXECUTABLES)
def test_executables_are_in_lib(workspace, name):
    exe = workspace / "wmr_control" / "lib" / "wmr_control" / name
    assert exe.is_file() and os.access(exe, os.X_OK)


def test_installed_wmr_runs_from_the_install(workspace):
    exe = workspace / "wmr_control" / "lib" / "wmr_control" / "wmr"
    site = next((workspace / "wmr_control" / "lib").glob("python3*/site-packages"))
    env = {**os.environ, "PYTHONPATH": str(site)}
    proc = subprocess.run([str(exe), "params"], capture_output=True, text=True, env=env,
                          timeout=60)
    assert proc.returncode == 0 and "ros__parameters" in proc.stdout


def test_resource_index_and_share(workspace):
    prefix = workspace / "wmr_control"
    assert (prefix / "share" / "ament_index" / "resource_index" / "packages"
            / "wmr_control").is_file()
    assert (prefix / "share" / "wmr_control" / "package.xml").is_file()
    assert (prefix / "share" / "wmr_control" / "config" / "robot.yaml").is_file()


def test_installed_share_is_found_through_the_ament_index(workspace):
    from ament_index_python.packages import get_package_share_directory

    os.environ["AMENT_PREFIX_PATH"] = f"{workspace / 'wmr_control'}:" + os.environ.get(
        "AMENT_PREFIX_PATH", "")
    try:
        share = Path(get_package_share_directory("wmr_control"))
    finally:
        os.environ["AMENT_PREFIX_PATH"] = os.environ["AMENT_PREFIX_PATH"].split(":", 1)[1]
    assert share == workspace / "wmr_control" / "share" / "wmr_control"


def test_colcon_build_leaves_a_warm_cache(workspace):
    """The build compiled the blocks beside the installed sources (setup.py's install step
    runs ``wmr_control.sim.warm``): the first ``ros2 run wmr_control sim_plant`` loads them
    instead of compiling, and a Ctrl-C is not kept waiting by a compile."""
    site = next((workspace / "wmr_control" / "lib").glob("python3*/site-packages"))
    index = (site / "wmr_control").rglob("__pycache__/*.nbi")  # <module>.<block>-<line>.pyXY
    cached = {p.name.split(".")[1].rsplit("-", 1)[0] for p in index}
    assert {"plant_advance", "fbl_kernel", "pid_step", "fbl_dynamic_loop"} <= cached
    env = {**os.environ, "PYTHONPATH": str(site), "NUMBA_DEBUG_CACHE": "1"}
    code = ("from wmr_control.sim.warm import warm_cache; warm_cache()\n"
            "import wmr_control; print(wmr_control.__file__)")
    # run in the install (python -c puts the working directory first: the repository's own
    # package, compiled ahead of time, would be the one imported)
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env, timeout=120, cwd=site)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.splitlines()[-1] == str(site / "wmr_control" / "__init__.py")
    assert "data loaded" in proc.stdout and "data saved" not in proc.stdout  # loaded, none built
