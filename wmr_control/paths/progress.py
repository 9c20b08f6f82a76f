"""How far along its path the carrot is, and whether the robot has arrived (no ROS)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from wmr_control.base.spec import ParamGroup, positive


@dataclass(frozen=True)
class GoalTolerance(ParamGroup):
    """When ``carrot`` says ``goal_reached``: the path is done, the robot is near its end and
    at rest (Nav2's goal checker's meaning)."""

    prefix = "goal"

    xy_tolerance: float = positive(0.1, "m", "largest distance from the path's end",
                                   "twice fbl rho: the robot stops rho behind the carrot",
                                   minimum=1e-4, maximum=100.0, bounds="0.1 mm to 100 m")
    stopped_speed: float = positive(0.01, "m/s", "largest |v| of a robot at rest",
                                    "Nav2 stopped_goal_checker: 0.25 m/s, tighter here",
                                    minimum=1e-6, maximum=10.0, bounds="1 um/s to 10 m/s")
    stopped_turn_rate: float = positive(0.05, "rad/s", "largest |omega| of a robot at rest",
                                        "Nav2 stopped_goal_checker: 0.25 rad/s, tighter here",
                                        minimum=1e-6, maximum=10.0,
                                        bounds="1 urad/s to 10 rad/s")


def progress(tau: float, duration: float) -> float:
    """Share of the path done at path time ``tau`` (0 before it starts, 1 at its end)."""
    if not duration > 0 or not math.isfinite(duration):
        return 0.0
    return min(max(tau / duration, 0.0), 1.0)


def goal_reached(tol: GoalTolerance, done: float, end: tuple[float, float],
                 pose: tuple[float, float], v: float, omega: float) -> bool:
    """The path is done (``done`` = 1), the robot within ``xy_tolerance`` of its ``end`` and
    at rest."""
    return (done >= 1.0 and math.hypot(pose[0] - end[0], pose[1] - end[1]) <= tol.xy_tolerance
            and abs(v) <= tol.stopped_speed and abs(omega) <= tol.stopped_turn_rate)
