"""Settings of the ROS nodes that the batch loop does not have (rates, start pose, carrot).

Plain parameter groups like those of ``base/spec.py``: the nodes declare them as ROS parameters
and validate through them, so the rules live here, next to the core, not in the node glue.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from wmr_control.base.spec import ParamGroup, non_negative, param, positive, ratio
from wmr_control.paths.reference import MAX_EXTENT, MAX_SPEED, MIN_SPEED


@dataclass(frozen=True)
class PlantRates(ParamGroup):
    """``sim_plant`` timing."""

    prefix = ""

    physics_rate: float = positive(200.0, "Hz", "plant integration rate (1 / step)",
                                   "matches the batch default sim.physics_dt = 5 ms",
                                   minimum=1.0, maximum=1e5, bounds="1 Hz to 100 kHz")
    publish_rate: float = positive(200.0, "Hz", "odom and joint_states rate; in lockstep, "
                                   "the rate of steps that wait for an answer",
                                   "matches pid.period = 5 ms", minimum=1.0, maximum=1e4,
                                   bounds="1 Hz to 10 kHz, at most physics_rate (checked)")
    real_time_factor: float = positive(1.0, "1", "simulated seconds per wall second when "
                                       "sim_plant publishes /clock (not in lockstep)",
                                       "real time", minimum=1e-3, maximum=1e3,
                                       bounds="1/1000 to 1000 x real time")

    def check_consistency(self) -> None:
        ratio(1.0 / self.publish_rate, 1.0 / self.physics_rate, "1 / publish_rate",
              "1 / physics_rate")


@dataclass(frozen=True)
class StartPose(ParamGroup):
    """Where ``sim_plant`` puts the robot at start (in ``odom``)."""

    prefix = "initial"

    x: float = param(0.0, "m", "initial x", "the paths start at the origin",
                     minimum=-MAX_EXTENT, maximum=MAX_EXTENT, bounds="within 1000 km")
    y: float = param(0.0, "m", "initial y", "the paths start at the origin",
                     minimum=-MAX_EXTENT, maximum=MAX_EXTENT, bounds="within 1000 km")
    theta: float = param(0.0, "rad", "initial heading", "along +x", minimum=-2 * math.pi,
                         maximum=2 * math.pi, bounds="one turn either way")


@dataclass(frozen=True)
class CarrotTiming(ParamGroup):
    """``carrot`` publishing and the speed it follows a received plan at."""

    prefix = ""

    rate: float = positive(200.0, "Hz", "carrot publishing rate", "as fbl rate", minimum=1.0,
                           maximum=1e4, bounds="1 Hz to 10 kHz")
    start_time: float = non_negative(0.0, "s", "path time 0 is this long after the start "
                                     "(ROS time 0 in simulated time)", "start at once",
                                     maximum=1e6, bounds="at most 1e6 s (12 days)")
    speed: float = positive(0.5, "m/s", "carrot speed along a nav_msgs/Path received on 'plan'",
                            "design value", minimum=MIN_SPEED, maximum=MAX_SPEED,
                            bounds="as the paths' speeds: 1 mm/s to 10 m/s")
