"""Following a planner's path to its end, as Nav2's controller server does (no ROS): the path
checked, the goal checker (``nav2_controller::SimpleGoalChecker``), the progress checker
(``nav2_controller::SimpleProgressChecker``) and the distance left along the path.

A path arrives as poses (x, y, yaw). :func:`checked_points` refuses an empty or non-finite one
(Nav2's ``INVALID_PATH``) and drops repeated poses; a path of one distinct pose starts at the
robot. The carrot then runs along it (``paths.reference.Waypoints``, constant speed).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from wmr_control.base.spec import ParameterError, ParamGroup, positive

REPEATED_M = 1e-9  # consecutive poses closer than this are one pose


@dataclass(frozen=True)
class FollowPathParams(ParamGroup):
    """``follow_path``'s goal and progress checkers, Nav2's defaults and meanings."""

    prefix = "follow_path"

    xy_goal_tolerance: float = positive(
        0.25, "m", "largest distance from the path's last pose for success",
        "Nav2 SimpleGoalChecker xy_goal_tolerance", minimum=1e-4, maximum=100.0,
        bounds="0.1 mm to 100 m")
    yaw_goal_tolerance: float = positive(
        0.25, "rad", "largest heading error from the path's last pose for success",
        "Nav2 SimpleGoalChecker yaw_goal_tolerance", minimum=1e-4, maximum=math.pi,
        bounds="0.1 mrad to pi")
    required_movement_radius: float = positive(
        0.5, "m", "how far the robot must move within movement_time_allowance",
        "Nav2 SimpleProgressChecker required_movement_radius", minimum=1e-4, maximum=100.0,
        bounds="0.1 mm to 100 m")
    movement_time_allowance: float = positive(
        10.0, "s", "patience: time allowed to move required_movement_radius",
        "Nav2 SimpleProgressChecker movement_time_allowance", minimum=0.01, maximum=3600.0,
        bounds="10 ms to 1 h")
    odom_timeout: float = positive(
        0.5, "s", "odom older than this: the robot cannot be controlled (abort)",
        "design value: 100 odom periods at 200 Hz", minimum=0.001, maximum=60.0,
        bounds="1 ms to 60 s")
    feedback_period: float = positive(
        0.05, "s", "time between feedback messages", "Nav2 controller_frequency 20 Hz",
        minimum=0.001, maximum=10.0, bounds="1 ms to 10 s")


def checked_points(poses: Sequence[tuple[float, float, float]],
                   robot: tuple[float, float] | None) -> list[tuple[float, float]]:
    """The path's distinct (x, y) points, from its poses; ParameterError for an empty path or
    a non-finite pose. A path of one distinct point runs from the robot (when known and not
    already there) to it."""
    if not poses:
        raise ParameterError("the path is empty")
    points: list[tuple[float, float]] = []
    for k, (x, y, yaw) in enumerate(poses):
        if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(yaw)):
            raise ParameterError(f"pose {k} is not finite ({x}, {y}, {yaw})")
        if points and math.hypot(x - points[-1][0], y - points[-1][1]) <= REPEATED_M:
            continue
        points.append((float(x), float(y)))
    if len(points) == 1 and robot is not None and math.hypot(
            points[0][0] - robot[0], points[0][1] - robot[1]) > REPEATED_M:
        points.insert(0, (float(robot[0]), float(robot[1])))
    return points


def angle_between(a: float, b: float) -> float:
    """|a - b| wrapped to [0, pi]."""
    return abs(math.remainder(a - b, math.tau))


class GoalChecker:
    """``SimpleGoalChecker``: the robot within ``xy_goal_tolerance`` of the goal's position
    and ``yaw_goal_tolerance`` of its heading; stateful, as Nav2's default: once the position
    has been within tolerance, only the heading is checked after."""

    def __init__(self, params: FollowPathParams) -> None:
        self.params = params
        self.xy_reached = False

    def reset(self) -> None:
        self.xy_reached = False

    def reached(self, pose: tuple[float, float, float], goal: tuple[float, float, float]
                ) -> bool:
        if not self.xy_reached:
            if math.hypot(pose[0] - goal[0], pose[1] - goal[1]) > self.params.xy_goal_tolerance:
                return False
            self.xy_reached = True
        return angle_between(pose[2], goal[2]) <= self.params.yaw_goal_tolerance


class ProgressChecker:
    """``SimpleProgressChecker``: the robot must move ``required_movement_radius`` from where
    it was last seen moving within ``movement_time_allowance``; times in seconds."""

    def __init__(self, params: FollowPathParams) -> None:
        self.params = params
        self.baseline: tuple[float, float, float] | None = None  # (x, y, t)

    def reset(self) -> None:
        self.baseline = None

    def check(self, x: float, y: float, t: float) -> bool:
        """False once the robot has not moved far enough in time (no progress)."""
        if self.baseline is None or math.hypot(x - self.baseline[0], y - self.baseline[1]
                                               ) > self.params.required_movement_radius:
            self.baseline = (x, y, t)
            return True
        return t - self.baseline[2] <= self.params.movement_time_allowance
