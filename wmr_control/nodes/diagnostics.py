"""``/diagnostics`` for every node: one status per node (diagnostic_updater's period), its
level the worst of its problems (stale or missing inputs, rates, refused values, a publisher of
another type on a subscribed topic)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from wmr_control.graph.health import Problem, RateMeter, key_values, rate_problem, summary
from wmr_control.graph.topic_types import TypeWatch, mismatches
from wmr_control.nodes.inputs import InputGuard, arrival_ns
from wmr_control.nodes.topic_discovery import publisher_types, subscribed_types

# Health --------------------------------------------------------------------------------------

DIAGNOSTICS_PERIOD_S = 1.0  # diagnostic_updater's default period
DIAGNOSTICS_QOS = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
HealthReport = tuple[list[Problem | None], dict[str, object]]


class Diagnostics:
    """``/diagnostics`` (diagnostic_msgs/DiagnosticArray) once a second, as diagnostic_updater
    publishes it: one status named ``"<node name>: <task>"``, the node's ``hardware_id``, the
    level and message that ``health.summary`` makes of the node's problems, and key/value
    strings. ``report(now_ns)`` returns (problems, values); ``rate`` counts what the node is
    there to do (the caller adds 1 per output: the only cost on the control path), and its
    achieved rate is reported beside the configured one (``configured`` may change).

    The timer runs on the steady clock, so a node whose simulated time stands still still
    says so; rates are measured on ``now_ns`` (default ``arrival_ns``: simulated time when the
    node runs on it), the time base of the configured rates. At every period the publishers of
    each subscribed topic are looked up too: one of another type (whose messages DDS never
    delivers) is a WARN, and a warning in the log once per (topic, type).
    """

    def __init__(self, node: Node, task: str, report: Callable[[int], HealthReport],
                 configured: float, now_ns: Callable[[], int] | None = None,
                 rate_name: str = "output") -> None:
        self._node = node
        self.task = task
        self._report = report
        self._now = now_ns or (lambda: arrival_ns(node))
        self.rate = RateMeter(configured)
        self.rate_name = rate_name
        self.achieved: float | None = None
        ns = node.get_namespace()
        self.hardware_id = "wmr_control" + ("" if ns == "/" else ns)
        self.pub = node.create_publisher(DiagnosticArray, "/diagnostics", DIAGNOSTICS_QOS)
        self.timer = node.create_timer(DIAGNOSTICS_PERIOD_S, self.publish,
                                       clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.last: DiagnosticStatus | None = None
        self.types = TypeWatch()

    def rate_check(self, level_under: int = 1, check: bool = True) -> Problem | None:
        """The rate problem of the last sample (under 90 % of the configured rate)."""
        if not check:
            return None
        return rate_problem(f"{self.rate_name} rate", self.achieved, self.rate.configured,
                            level_under)

    def status(self) -> DiagnosticStatus:
        now = self._now()
        self.achieved = self.rate.sample(now)
        problems, values = self._report(now)
        problems = [*problems, *self.type_problems()]
        for m in self.types.current:  # also there when a worse problem hides the WARN
            values = {**values, f"publisher of another type on {m.topic}": (
                f"{m.theirs} ({', '.join(m.publishers)}), taken as {m.ours}")}
        level, message = summary(problems)
        rates = {f"{self.rate_name} rate achieved [Hz]": (
                     self.achieved if self.achieved is not None else "n/a"),
                 f"{self.rate_name} rate configured [Hz]": float(self.rate.configured)}
        return DiagnosticStatus(
            level=bytes([level]), name=f"{self._node.get_name()}: {self.task}",
            message=message, hardware_id=self.hardware_id,
            values=[KeyValue(key=k, value=v) for k, v in key_values({**rates, **values})])

    def type_problems(self) -> list[Problem]:
        """The subscribed topics that have a publisher of another type (each told once)."""
        subscribed = subscribed_types(self._node)
        found = mismatches(subscribed, publisher_types(self._node, subscribed))
        for mismatch in self.types.update(found):
            self._node.get_logger().warning(mismatch.message())
        return self.types.problems()

    def publish(self) -> None:
        status = self.status()
        msg = DiagnosticArray(status=[status])
        msg.header.stamp = self._node.get_clock().now().to_msg()
        self.pub.publish(msg)
        self.last = status


def watchdog_problem(topic: str, watch: Any, now_ns: int, level: int, doing: str
                     ) -> Problem | None:
    """A problem when ``topic`` never arrived or its watchdog says it is stale."""
    if watch.last_ns is None:
        return Problem(level, f"no {topic} yet")
    if watch.stale(now_ns):
        return Problem(level, f"{topic} is stale: {doing}")
    return None


def dropped_values(guard: InputGuard) -> dict[str, object]:
    return {f"dropped {topic}": n for topic, n in sorted(guard.dropped.items())} or {
        "dropped": 0}
