"""Settings of the ROS nodes that the batch loop does not have (rates, start pose, carrot).

Plain parameter groups like those of ``params.py``: the nodes declare them as ROS parameters
and validate through them, so the rules live here, next to the core, not in the node glue.
"""

from __future__ import annotations

from dataclasses import dataclass

from .loop import ratio
from .params import ParamGroup, non_negative, param, positive


@dataclass(frozen=True)
class PlantRates(ParamGroup):
    """``sim_plant`` timing."""

    prefix = ""

    physics_rate: float = positive(200.0, "Hz", "plant integration rate (1 / step)",
                                   "matches the batch default sim.physics_dt = 5 ms",
                                   maximum=1e5)
    publish_rate: float = positive(200.0, "Hz", "odom and joint_states rate; in lockstep, "
                                   "the rate of steps that wait for an answer",
                                   "matches pid.period = 5 ms", maximum=1e4)
    real_time_factor: float = positive(1.0, "1", "simulated seconds per wall second when "
                                       "sim_plant publishes /clock (not in lockstep)",
                                       "real time", maximum=1e4)

    def check_consistency(self) -> None:
        ratio(1.0 / self.publish_rate, 1.0 / self.physics_rate, "1 / publish_rate",
              "1 / physics_rate")


@dataclass(frozen=True)
class StartPose(ParamGroup):
    """Where ``sim_plant`` puts the robot at start (in ``odom``)."""

    prefix = "initial"

    x: float = param(0.0, "m", "initial x", "the paths start at the origin")
    y: float = param(0.0, "m", "initial y", "the paths start at the origin")
    theta: float = param(0.0, "rad", "initial heading", "along +x")


@dataclass(frozen=True)
class CarrotTiming(ParamGroup):
    """``carrot`` publishing and the speed it follows a received plan at."""

    prefix = ""

    rate: float = positive(200.0, "Hz", "carrot publishing rate", "as fbl rate", maximum=1e4)
    start_time: float = non_negative(0.0, "s", "path time 0 is this long after the start "
                                     "(ROS time 0 in simulated time)", "start at once")
    speed: float = positive(0.5, "m/s", "carrot speed along a nav_msgs/Path received on 'plan'",
                            "design value", maximum=10.0)
