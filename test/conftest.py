"""Shared fixtures. ROS tests (later) run on an isolated DDS domain, localhost only."""

import os

import pytest

from wmr_control.params import RobotParams

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))


@pytest.fixture
def robot() -> RobotParams:
    return RobotParams()


@pytest.fixture
def ideal_motor_robot() -> RobotParams:
    """No Coulomb friction, stiction, dead zone or current limit: the linear motor of Fig. 2."""
    return RobotParams().replace({"motor.coulomb_friction": 0.0, "motor.stiction_torque": 0.0,
                                  "motor.dead_zone": 0.0, "motor.current_limit": 0.0})
