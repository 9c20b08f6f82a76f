"""``carrot``: the moving reference point C_p (paper Section III-B) as a ROS node.

Publishes ``carrot`` (nav_msgs/Odometry in ``odom``: position, heading of travel and velocity,
``child_frame_id = odom`` so the twist is in ``odom`` too) at ``rate``, and the whole geometric
path on ``path`` (nav_msgs/Path, transient local, for RViz). A nav_msgs/Path received on
``plan`` replaces the trajectory: the carrot then runs along it at ``speed`` (a planner can
drive the robot, the paper's future work). In lockstep it answers every ``/clock`` tick.
"""

from __future__ import annotations

from types import SimpleNamespace

from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMsg
from rclpy.node import Node
from rosgraph_msgs.msg import Clock

from ..node_params import CarrotTiming
from ..params import ParameterError
from ..paths import PATHS, CarrotPoint, Path, path_from_points
from .common import (
    DATA_QOS,
    LATCHED_QOS,
    Extra,
    ParamBinding,
    carrot_msg,
    frame_name,
    one_of,
    run_node,
    to_ns,
    yaw_quaternion,
)

GROUPS = {"timing": CarrotTiming, **PATHS}
EXTRAS = {
    "trajectory": Extra("lemniscate", f"reference path: {', '.join(PATHS)}", one_of(*PATHS)),
    "frame": Extra("odom", "frame of the carrot and the path", frame_name),
    "lockstep": Extra(False, "publish once per /clock tick instead of on a timer; read at start",
                      read_only=True),
}
PATH_SPACING = 0.02  # m between the poses of the published nav_msgs/Path
MAX_PATH_POSES = 20000


class Carrot(Node):
    """Publishes the carrot point of the chosen (or received) path at the node's time."""

    def __init__(self, **kwargs) -> None:
        super().__init__("carrot", **kwargs)
        self.params = ParamBinding(self, GROUPS, EXTRAS, on_apply=self._reconfigure)
        s = self.params.settings
        self.path: Path = self._configured_path(s)
        self.origin_ns: int | None = None  # ROS time of path time 0 (before start_time)
        self.carrot_pub = self.create_publisher(Odometry, "carrot", DATA_QOS)
        self.path_pub = self.create_publisher(PathMsg, "path", LATCHED_QOS)
        self.create_subscription(PathMsg, "plan", self._on_plan, DATA_QOS)
        self.timer = None
        if s.lockstep:
            self.create_subscription(Clock, "/clock", self._on_clock, DATA_QOS)
        else:
            self._start_timer()
        self._publish_path()

    def _configured_path(self, s: SimpleNamespace) -> Path:
        return getattr(s, s.trajectory)

    def _start_timer(self) -> None:
        if self.timer is not None:
            self.destroy_timer(self.timer)
        self.timer = self.create_timer(1.0 / self.params.settings.timing.rate, self._on_timer)

    def _reconfigure(self, s: SimpleNamespace) -> None:
        path = self._configured_path(s)
        if path != self.path:
            self.path = path
            self.origin_ns = None  # restart the new path now
            self._publish_path()
        if not s.lockstep:
            self._start_timer()

    # Data flow --------------------------------------------------------------------------------

    def sample(self, now_ns: int) -> CarrotPoint:
        """The carrot at ROS time ``now_ns``: path time counts from the origin + start_time."""
        if self.origin_ns is None:
            # In simulated time the path starts at time 0; in wall time when the node starts.
            self.origin_ns = 0 if self.get_parameter("use_sim_time").value else now_ns
        tau = (now_ns - self.origin_ns) * 1e-9 - self.params.settings.timing.start_time
        if tau < 0.0:
            start = self.path.sample(0.0)
            return CarrotPoint(now_ns * 1e-9, start.x, start.y, 0.0, 0.0)
        return self.path.sample(tau)._replace(t=now_ns * 1e-9)

    def _emit(self, stamp) -> None:
        self.carrot_pub.publish(carrot_msg(stamp, self.params.settings.frame,
                                           self.sample(to_ns(stamp))))

    def _on_timer(self) -> None:
        self._emit(self.get_clock().now().to_msg())

    def _on_clock(self, msg: Clock) -> None:
        self._emit(msg.clock)

    def _on_plan(self, msg: PathMsg) -> None:
        points = [(p.pose.position.x, p.pose.position.y) for p in msg.poses]
        try:
            self.path = path_from_points(points, self.params.settings.timing.speed)
        except ParameterError as exc:
            self.get_logger().warn(f"plan rejected: {exc}")
            return
        self.origin_ns = to_ns(self.get_clock().now().to_msg())
        self.get_logger().info(f"following a plan of {len(points)} poses "
                               f"({self.path.duration:.1f} s at "
                               f"{self.params.settings.timing.speed:g} m/s)")
        self._publish_path()

    def _publish_path(self) -> None:
        duration = getattr(self.path, "duration", None) or self.path.default_duration
        line = self.path.polyline(duration, PATH_SPACING)
        step = max(1, len(line) // MAX_PATH_POSES)
        msg = PathMsg()
        msg.header.frame_id = self.params.settings.frame
        msg.header.stamp = self.get_clock().now().to_msg()
        for x, y in line[::step]:
            pose = PoseStamped()
            pose.header = msg.header
            pose.pose.position.x, pose.pose.position.y = float(x), float(y)
            pose.pose.orientation = yaw_quaternion(0.0)
            msg.poses.append(pose)
        self.path_pub.publish(msg)


def main(args: list[str] | None = None) -> int:
    return run_node(Carrot, args)


if __name__ == "__main__":
    raise SystemExit(main())
