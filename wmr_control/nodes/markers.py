"""``markers``: the run as RViz / Foxglove markers (visualization_msgs/MarkerArray on
``markers``, in ``odom_frame``, at ``rate`` Hz): the robot's footprint at its pose, the carrot,
the robot -> carrot segment, a trail of recent poses, and a text with ``e_l`` and ``e_theta``.
When its clock goes back (a restarted simulation, a replayed bag) it forgets the old run and
publishes a DELETEALL marker, so RViz does not join the new trail to the old one.

A presentation node: it only listens to ``odom``, ``carrot`` and ``tracking_error``, so the
control loop never waits for it (run it in its own process, or leave it out).
"""

from __future__ import annotations

import math

from geometry_msgs.msg import Point, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.node import Node
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from wmr_control.base.numerics import finite
from wmr_control.base.stop import as_process
from wmr_control.graph.health import WARN, Problem
from wmr_control.graph.validation import ClockWatch, frame_problem
from wmr_control.model.plant import Pose
from wmr_control.model.visual import MarkerParams, Trail, footprint
from wmr_control.nodes.diagnostics import Diagnostics, dropped_values
from wmr_control.nodes.inputs import InputGuard, odometry_problem
from wmr_control.nodes.messages import DATA_QOS, pose_of
from wmr_control.nodes.parameters import (
    ROBOT_GROUPS,
    TF_FRAME_PREFIX,
    Extra,
    ParamBinding,
    frame_name,
    tf_frame,
)
from wmr_control.nodes.spin import run_node

GROUPS = {"chassis": ROBOT_GROUPS["chassis"], "markers": MarkerParams}
EXTRAS = {
    "odom_frame": Extra("odom", "frame of odom, carrot and the markers (REP-105)", frame_name),
    "tf_frame_prefix": TF_FRAME_PREFIX,
}
COLORS = {"footprint": (0.2, 0.4, 1.0), "carrot": (1.0, 0.5, 0.0), "segment": (0.6, 0.6, 0.6),
          "trail": (0.1, 0.8, 0.2), "errors": (1.0, 1.0, 1.0)}


class Markers(Node):
    """Subscribes to the graph's signals; publishes what they look like."""

    def __init__(self, **kwargs) -> None:
        super().__init__("markers", **kwargs)
        self.params = ParamBinding(self, GROUPS, EXTRAS, on_apply=self._reconfigure)
        s = self.params.settings
        self.guard = InputGuard(self)
        self.clock_watch = ClockWatch()
        self.pose: Pose | None = None
        self.carrot: tuple[float, float] | None = None
        self.errors: tuple[float, float] | None = None  # e_l [m], e_theta [rad]
        self.trail = Trail(int(s.markers.trail_length), s.markers.trail_spacing)
        self.pub = self.create_publisher(MarkerArray, "markers", DATA_QOS)
        self.create_subscription(Odometry, "odom", self._on_odom, DATA_QOS)
        self.create_subscription(Odometry, "carrot", self._on_carrot, DATA_QOS)
        self.create_subscription(Vector3Stamped, "tracking_error", self._on_errors, DATA_QOS)
        self.timer = self.create_timer(1.0 / s.markers.rate, self.publish)
        self.health = Diagnostics(self, "markers", self._health, s.markers.rate,
                                  rate_name="markers")

    def _health(self, now_ns: int) -> tuple[list[Problem | None], dict[str, object]]:
        problems = [Problem(WARN, "no odom yet: nothing to show") if self.pose is None
                    else self.health.rate_check()]
        return problems, {"carrot seen": self.carrot is not None,
                          "tracking_error seen": self.errors is not None,
                          **dropped_values(self.guard)}

    def _reconfigure(self, s) -> None:
        self.trail = Trail(int(s.markers.trail_length), s.markers.trail_spacing)
        self.destroy_timer(self.timer)
        self.timer = self.create_timer(1.0 / s.markers.rate, self.publish)
        self.health.rate.configured = s.markers.rate

    def _valid(self, topic: str, msg: Odometry) -> bool:
        frame = tf_frame(self, self.params.settings.odom_frame)
        return self.guard.accept(topic, odometry_problem(msg),
                                 frame_problem(msg.header.frame_id, frame))

    def _clock_went_back(self) -> bool:
        """Forget the run and clear RViz's markers once the node's clock has gone back."""
        if not self.clock_watch.went_back(self.get_clock().now().nanoseconds):
            return False
        self.get_logger().info("clock went back: markers cleared, a new trail starts")
        self.pose = self.carrot = self.errors = None
        self.trail.clear()
        clear = Marker(action=Marker.DELETEALL)
        clear.header.frame_id = tf_frame(self, self.params.settings.odom_frame)
        self.pub.publish(MarkerArray(markers=[clear]))
        return True

    def _on_odom(self, msg: Odometry) -> None:
        self._clock_went_back()
        if self._valid("odom", msg):
            self.pose = pose_of(msg)
            self.trail.add(self.pose.x, self.pose.y)

    def _on_carrot(self, msg: Odometry) -> None:
        if self._valid("carrot", msg):
            p = msg.pose.pose.position
            self.carrot = (p.x, p.y)

    def _on_errors(self, msg: Vector3Stamped) -> None:
        if self.guard.accept("tracking_error", None if finite(msg.vector.x, msg.vector.y)
                             else "not finite"):
            self.errors = (msg.vector.x, msg.vector.y)

    def publish(self) -> None:
        if self._clock_went_back() or self.pose is None:
            return
        self.pub.publish(MarkerArray(markers=self.markers()))
        self.health.rate.count += 1

    def markers(self) -> list[Marker]:
        """The markers of the current state (pose known)."""
        pose = self.pose
        assert pose is not None
        out = [self._marker("footprint", Marker.LINE_STRIP, 0.02,
                            footprint(self.params.settings.chassis, pose)),
               self._marker("trail", Marker.LINE_STRIP, 0.01, list(self.trail.points))]
        if self.carrot is not None:
            sphere = self._marker("carrot", Marker.SPHERE, 0.08, [])
            sphere.pose.position.x, sphere.pose.position.y = self.carrot
            sphere.scale.y = sphere.scale.z = 0.08
            out += [sphere, self._marker("segment", Marker.LINE_LIST, 0.01,
                                         [(pose.x, pose.y), self.carrot])]
        if self.errors is not None:
            text = self._marker("errors", Marker.TEXT_VIEW_FACING, 0.1, [])
            text.pose.position.x, text.pose.position.y = pose.x, pose.y
            text.pose.position.z = 0.5
            e_l, e_theta = self.errors
            text.text = f"e_l = {1e3 * e_l:+.1f} mm, e_theta = {math.degrees(e_theta):+.2f} deg"
            out.append(text)
        return out

    def _marker(self, name: str, kind: int, width: float,
                points: list[tuple[float, float]]) -> Marker:
        m = Marker()
        m.header.frame_id = tf_frame(self, self.params.settings.odom_frame)
        m.header.stamp = self.get_clock().now().to_msg()
        m.ns, m.id, m.type, m.action = name, 0, kind, Marker.ADD
        m.pose.orientation.w = 1.0
        m.scale.x = width
        r, g, b = COLORS[name]
        m.color = ColorRGBA(r=r, g=g, b=b, a=1.0)
        m.points = [Point(x=float(x), y=float(y), z=0.0) for x, y in points]
        return m


def main(args: list[str] | None = None) -> int:
    return run_node(Markers, args)


if __name__ == "__main__":
    raise SystemExit(as_process(main))
