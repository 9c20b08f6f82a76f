"""Wheels that slip on the ROS side: sim_plant's ``surface``, its odom twist from the chassis
and its ``wheel_odom``, and the tracking graph closed on wheel odometry
(``--feedback wheel_odom``). Everything in lockstep: deterministic, no sleeps."""

import pytest

from wmr_control.model.contact import parse_surface
from wmr_control.model.plant import DynamicPlant
from wmr_control.model.robot import RobotParams

SLIP = RobotParams().replace({"contact.model": 1})
STEP = 0.005  # sim_plant's default step and publish period [s]


def test_the_wheel_slip_of_the_core_plant():
    """``DynamicPlant.wheel_slip``: 0 when rigid; on ice, the whole surface speed."""
    rigid = DynamicPlant(RobotParams(), STEP)
    ice = DynamicPlant(SLIP, STEP, surface=parse_surface("friction=0"))
    for _ in range(100):
        rigid.step(24.0, 12.0)
        ice.step(24.0, 12.0)
    assert rigid.wheel_slip == (0.0, 0.0)
    r = SLIP.chassis.wheel_radius
    assert ice.wheel_slip == pytest.approx((r * ice.wheel_speeds.right,
                                            r * ice.wheel_speeds.left), abs=1e-12)
