"""Shared fixtures. ROS tests (later) run on an isolated DDS domain, localhost only."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from wmr_control.model.robot import RobotParams

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(10 + os.getpid() % 90))


@pytest.fixture
def context():
    """A fresh rclpy context for one test (nodes take ``context=context``)."""
    import rclpy

    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.try_shutdown(context=ctx)


@pytest.fixture
def robot() -> RobotParams:
    return RobotParams()


@pytest.fixture
def ideal_motor_robot() -> RobotParams:
    """No Coulomb friction, stiction, dead zone or current limit: the linear motor of Fig. 2."""
    return RobotParams().replace({"motor.coulomb_friction": 0.0, "motor.stiction_torque": 0.0,
                                  "motor.dead_zone": 0.0, "motor.current_limit": 0.0})


REPO = Path(__file__).resolve().parents[1]
SKIP = shutil.ignore_patterns(".venv", ".git", "build", "install", "log", "__pycache__",
                              "*.egg-info", ".pytest_cache", ".ruff_cache", ".hypothesis")


@pytest.fixture(scope="session")
def colcon_install(tmp_path_factory) -> Path:
    """The package built by colcon into a temporary workspace; its install/ folder."""
    colcon = shutil.which("colcon") or str(Path(sys.executable).with_name("colcon"))
    if not Path(colcon).exists():
        pytest.fail("colcon is not installed (requirements.txt brings colcon-common-extensions)")
    ws = tmp_path_factory.mktemp("ws")
    shutil.copytree(REPO, ws / "src" / "wmr_control", ignore=SKIP)
    proc = subprocess.run([colcon, "build", "--event-handlers", "console_direct-"], cwd=ws,
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return ws / "install"
