"""A path from the robot's pose to a goal pose that a differential-drive robot following the
carrot can drive (no ROS): RViz's 2D Goal Pose.

The path is a cubic Hermite curve leaving the robot along its heading and arriving along the
goal's heading (both tangents as long as the distance between them, so the curve bends once
and its end direction is the goal's), sampled into a constant-speed waypoint path: the robot
reaches the goal's position, arriving with the goal's heading.
"""

from __future__ import annotations

import math

import numpy as np

from .params import ParameterError
from .paths import Waypoints, path_from_points
from .plant import Pose

GOAL_SAMPLES = 60  # waypoints along the curve
MIN_GOAL_DISTANCE = 1e-3  # m: a goal closer than this is where the robot is


def goal_path(start: Pose, goal: Pose, speed: float, samples: int = GOAL_SAMPLES) -> Waypoints:
    """Waypoints from ``start`` to ``goal`` (Hermite curve), run at ``speed``."""
    distance = math.hypot(goal.x - start.x, goal.y - start.y)
    if distance < MIN_GOAL_DISTANCE:
        raise ParameterError(f"goal is {distance:.3g} m from the robot: nothing to drive")
    s = np.linspace(0.0, 1.0, samples)
    h00, h10 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s
    h01, h11 = -2 * s**3 + 3 * s**2, s**3 - s**2
    m0 = distance * np.array([math.cos(start.theta), math.sin(start.theta)])
    m1 = distance * np.array([math.cos(goal.theta), math.sin(goal.theta)])
    p0, p1 = np.array([start.x, start.y]), np.array([goal.x, goal.y])
    points = (np.outer(h00, p0) + np.outer(h10, m0) + np.outer(h01, p1) + np.outer(h11, m1))
    keep = np.r_[True, np.hypot(*np.diff(points, axis=0).T) > 1e-9]  # consecutive points differ
    return path_from_points(points[keep], speed)
