"""What a node does with an input before it trusts it: count and log what is refused
(:class:`InputGuard`), hold commands to zero when they stop being trustworthy
(:class:`CommandGuard`), and the message-level checks of poses and odometry."""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

from nav_msgs.msg import Odometry
from rclpy.node import Node

from wmr_control.graph.health import ERROR, Problem
from wmr_control.graph.validation import all_finite, command_problem, pose_problem

# Inputs --------------------------------------------------------------------------------------

class InputGuard:
    """Drops refused samples with a throttled warning that names the topic and the reason, and
    counts them (``dropped``)."""

    def __init__(self, node: Node) -> None:
        self._node = node
        self.dropped: dict[str, int] = {}

    def reject(self, topic: str, reason: str) -> None:
        self.dropped[topic] = self.dropped.get(topic, 0) + 1
        self._node.get_logger().warn(f"{topic}: dropped ({reason}); "
                                     f"{self.dropped[topic]} so far", throttle_duration_sec=2.0)

    def accept(self, topic: str, *problems: str | None) -> bool:
        """True when no check found a problem; else the first problem is reported."""
        for problem in problems:
            if problem is not None:
                self.reject(topic, problem)
                return False
        return True


class CommandGuard:
    """The last line before an actuator: a command about to go out that is not finite or is
    beyond its bound (:func:`validation.command_problem`) is never published; the node sends
    zero instead and resets, this logs an error, and :meth:`problem` reports ERROR on
    ``/diagnostics`` at the next report (with the count and the last reason)."""

    def __init__(self, node: Node) -> None:
        self._node = node
        self.refused = 0
        self.last: str | None = None
        self._unreported = False

    def allows(self, values: Sequence[float], bound: float) -> bool:
        problem = command_problem(values, bound)
        if problem is None:
            return True
        self.refused += 1
        self.last = problem
        self._unreported = True
        self._node.get_logger().error(f"{problem}: not sent; zero sent instead and the "
                                      f"controller reset ({self.refused} so far)",
                                      throttle_duration_sec=2.0)
        return False

    def problem(self) -> Problem | None:
        """ERROR once after each refusal (until the next report)."""
        if not self._unreported:
            return None
        self._unreported = False
        return Problem(ERROR, f"refused {self.refused} commands (last: {self.last})")


def pose_msg_problem(pose: Any) -> str | None:
    """Why a geometry_msgs/Pose cannot be used as a planar pose, or None."""
    p, q = pose.position, pose.orientation
    return pose_problem(p.x, p.y, q.x, q.y, q.z, q.w)


def odometry_problem(msg: Odometry) -> str | None:
    """Why a nav_msgs/Odometry (robot or carrot) cannot be used, or None."""
    v = msg.twist.twist
    if not all_finite(v.linear.x, v.linear.y, v.angular.z):
        return "twist is not finite"
    return pose_msg_problem(msg.pose.pose)


def clock_ns(clock: Any) -> int:
    """``clock.now().nanoseconds`` (an rclpy Clock: the same reading of the same rcl clock),
    without the rclpy Time built around it: a lockstep step reads its nodes' clocks eight
    times."""
    handle = clock.handle
    with handle:
        return handle.get_now().nanoseconds


def node_time_ns(node: Node) -> int:
    """The node's clock now [ns] (``node.get_clock().now().nanoseconds``)."""
    return clock_ns(node.get_clock())


def arrival_ns(node: Node, clock_now_ns: int | None = None) -> int:
    """When a message arrives, for watchdogs: the node's clock in simulated time, else the
    steady clock (a stepped system clock can neither make an old input fresh nor a fresh one
    stale). ``clock_now_ns``: the node's clock as the callback handling the message read it
    (:func:`node_time_ns`; simulated time moves only between callbacks)."""
    clock = node.get_clock()
    if getattr(clock, "ros_time_is_active", False):
        return clock_ns(clock) if clock_now_ns is None else clock_now_ns
    return time.monotonic_ns()
