"""Optional sensor noise for the simulated robot's published odometry and wheel speeds."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wmr_control.base.spec import ParamGroup, non_negative, param
from wmr_control.base.wheels import WheelPair


@dataclass(frozen=True)
class NoiseParams(ParamGroup):
    """White Gaussian noise on what ``sim_plant`` publishes (the plant itself is exact)."""

    prefix = "noise"

    position_std: float = non_negative(0.0, "m", "odometry x and y noise (standard deviation)",
                                       "off by default", maximum=10.0, bounds="at most 10 m")
    heading_std: float = non_negative(0.0, "rad", "odometry heading noise", "off by default",
                                      maximum=math.pi, bounds="at most pi")
    wheel_speed_std: float = non_negative(0.0, "rad/s", "joint_states velocity noise",
                                          "off by default", maximum=1e3,
                                          bounds="at most 1000 rad/s")
    seed: float = param(0, "1", "random seed (the same seed gives the same noise)",
                        "default 0", minimum=0, maximum=2**32 - 1, integer=True)


class SensorNoise:
    """Draws the noise of one published sample; reproducible for a given seed."""

    def __init__(self, params: NoiseParams) -> None:
        self.params = params
        self._rng = np.random.default_rng(int(params.seed))

    def pose(self, x: float, y: float, theta: float) -> tuple[float, float, float]:
        p = self.params
        if not (p.position_std or p.heading_std):
            return x, y, theta
        dx, dy, dth = self._rng.normal(0.0, 1.0, 3)
        return x + p.position_std * dx, y + p.position_std * dy, theta + p.heading_std * dth

    def wheel_speeds(self, speeds: WheelPair) -> WheelPair:
        """Wheel speeds [rad/s] with their noise (the left wheel's drawn first)."""
        std = self.params.wheel_speed_std
        if not std:
            return speeds
        dl, dr = self._rng.normal(0.0, std, 2)
        return WheelPair(speeds.right + dr, speeds.left + dl)
