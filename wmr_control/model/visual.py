"""What the markers show, in numbers (no ROS): the robot's footprint at its pose and a bounded
trail of recent poses."""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from wmr_control.base.spec import ParamGroup, param, positive
from wmr_control.model.plant import Pose
from wmr_control.model.robot import ChassisParams


def footprint(chassis: ChassisParams, pose: Pose) -> list[tuple[float, float]]:
    """Corners of the chassis (``length`` x ``track_width``, front ``front_distance`` ahead of
    the axle) in the pose's frame, closed (first corner repeated)."""
    rear, front = chassis.front_distance - chassis.length, chassis.front_distance
    half = chassis.track_width / 2
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    corners = [(front, half), (rear, half), (rear, -half), (front, -half), (front, half)]
    return [(pose.x + c * x - s * y, pose.y + s * x + c * y) for x, y in corners]


class Trail:
    """The last ``length`` poses at least ``spacing`` metres apart."""

    def __init__(self, length: int = 500, spacing: float = 0.02) -> None:
        self.points: deque[tuple[float, float]] = deque(maxlen=length)
        self.spacing = spacing

    def add(self, x: float, y: float) -> None:
        if not self.points or math.hypot(x - self.points[-1][0],
                                         y - self.points[-1][1]) >= self.spacing:
            self.points.append((x, y))

    def clear(self) -> None:
        self.points.clear()


@dataclass(frozen=True)
class MarkerParams(ParamGroup):
    """``markers`` node: how often and how much it shows."""

    prefix = ""

    rate: float = positive(5.0, "Hz", "marker publishing rate", "a few Hz: a display, not a "
                           "control signal", maximum=100.0)
    trail_length: float = param(500.0, "poses", "poses kept in the trail", "10 s at 0.5 m/s",
                                minimum=2.0, maximum=100000.0, integer=True)
    trail_spacing: float = positive(0.01, "m", "distance between trail poses", "design value",
                                    maximum=10.0)
