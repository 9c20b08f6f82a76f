"""Planar rigid transforms between frames (REP-105's ``map`` -> ``odom`` -> ``base_link``),
no ROS: what tf2 would compute for a robot on a plane."""

from __future__ import annotations

import math
from typing import NamedTuple


class Transform2D(NamedTuple):
    """The pose of a child frame in its parent: translation [m] and rotation [rad] about z.
    ``apply`` maps coordinates in the child frame to the parent frame."""

    x: float = 0.0
    y: float = 0.0
    yaw: float = 0.0

    def apply(self, x: float, y: float, yaw: float = 0.0) -> tuple[float, float, float]:
        """A pose in the child frame, in the parent frame."""
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return (self.x + c * x - s * y, self.y + s * x + c * y,
                math.remainder(self.yaw + yaw, math.tau))

    def compose(self, other: Transform2D) -> Transform2D:
        """``self`` then ``other``: parent <- self.child = other.parent <- other.child."""
        return Transform2D(*self.apply(other.x, other.y, other.yaw))

    def inverse(self) -> Transform2D:
        c, s = math.cos(self.yaw), math.sin(self.yaw)
        return Transform2D(-c * self.x - s * self.y, s * self.x - c * self.y,
                           math.remainder(-self.yaw, math.tau))


def map_to_odom(pose_in_map: tuple[float, float, float],
                pose_in_odom: tuple[float, float, float]) -> Transform2D:
    """The ``map -> odom`` transform that puts a robot at ``pose_in_odom`` (its odometry) at
    ``pose_in_map``: what ``nav2_loopback_sim`` sets on an ``initialpose`` (the odometry goes
    on; the robot is not moved)."""
    return Transform2D(*pose_in_map).compose(Transform2D(*pose_in_odom).inverse())
