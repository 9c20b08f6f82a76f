"""Every block's compiled code loaded up front (no ROS): nodes call :func:`warm_up` as they
are built, so that numba's import and set-up, its disk cache or the first compile (about
0.4 s cached, 10 s uncached) happen before their first sample instead of making it late."""

from __future__ import annotations

from wmr_control.control.fbl import FblParams, fbl_law, limit_wheel_speeds, tracking_errors
from wmr_control.control.pid import PidParams, WheelSpeedPid
from wmr_control.model.plant import DynamicPlant, Pose, arc_step, body_velocity, wrap_angle
from wmr_control.model.robot import RobotParams
from wmr_control.paths.clock import carrot_at
from wmr_control.paths.reference import PATHS, make_path

_warm = False


def warm_up() -> None:
    """Run each block once on throw-away inputs (once per process)."""
    global _warm
    if _warm:
        return
    robot = RobotParams()
    DynamicPlant(robot, 0.005).advance(1.0, -1.0, 0.005)
    body_velocity(robot, 1.0, -1.0)
    WheelSpeedPid(PidParams(), 12.0).update(1.0, -1.0, 0.0, 0.0)
    for name in PATHS:  # each path's own sample kernel (the carrot may follow any)
        make_path(name).sample(0.5)
    carrot = carrot_at(make_path("line"), 0.5, 0.5, 0.0, 1.0)
    pose = Pose(0.0, 0.1, 0.2)
    fbl_law(FblParams(), 0.1, 0.4, pose, carrot)
    tracking_errors(pose, carrot, 0.05)
    limit_wheel_speeds(10.0, -10.0, 8.0)
    _ = carrot.heading, carrot.speed, carrot.curvature
    arc_step(pose, 0.1, 0.1, 0.01)
    wrap_angle(4.0)
    _warm = True
