"""Publishers of another type on a topic a node subscribes to (no ROS).

DDS matches a publisher with a subscription only when the topic's name *and* type agree, so a
``geometry_msgs/msg/Twist`` publisher on a ``cmd_vel`` that a node takes as
``geometry_msgs/msg/TwistStamped`` reaches nothing, and neither side says so (Nav2 and
teleop_twist_keyboard publish Twist by default; diff_drive_controller takes TwistStamped since
Jazzy). The nodes compare their subscriptions with the graph's publishers (``rclpy``'s
``get_publishers_info_by_topic``) at every diagnostics period: each mismatch is warned about
once per (topic, type) and is a WARN on ``/diagnostics`` while it lasts.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from wmr_control.graph.health import WARN, Problem

TWIST, TWIST_STAMPED = "geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped"

#: (topic's last name, the type taken, the type published) -> what to do about it
HINTS: dict[tuple[str, str, str], str] = {
    ("cmd_vel", TWIST_STAMPED, TWIST): "set use_stamped_cmd_vel:=false (or publish "
                                       "TwistStamped: teleop_twist_keyboard's stamped:=true, "
                                       "Nav2's enable_stamped_cmd_vel: true)",
    ("cmd_vel", TWIST, TWIST_STAMPED): "set use_stamped_cmd_vel:=true",
}


@dataclass(frozen=True)
class Mismatch:
    """Publishers of ``theirs`` on ``topic``, which this node takes as ``ours``."""

    topic: str  # fully qualified
    theirs: str
    ours: str
    publishers: tuple[str, ...]  # the publishing nodes' full names

    @property
    def key(self) -> tuple[str, str]:
        return self.topic, self.theirs

    def message(self) -> str:
        who = ", ".join(self.publishers)
        hint = HINTS.get((self.topic.rsplit("/", 1)[-1], self.ours, self.theirs))
        return (f"{self.topic.lstrip('/')} has a publisher of {self.theirs}"
                f"{f' ({who})' if who else ''}, this node takes {self.ours}: its messages "
                f"never arrive{f'; {hint}' if hint else ''}")


def mismatches(subscribed: Mapping[str, Iterable[str]],
               publishers: Mapping[str, Iterable[tuple[str, str]]]) -> list[Mismatch]:
    """Each (topic, type) published on a subscribed topic in another type than every one it
    is taken as. ``subscribed``: topic -> the types the node takes it as; ``publishers``:
    topic -> (node, type) of each publisher."""
    out = []
    for topic, ours in sorted(subscribed.items()):
        ours = sorted(set(ours))
        by_type: dict[str, list[str]] = {}
        for node, msgtype in publishers.get(topic, ()):
            if msgtype not in ours:
                by_type.setdefault(msgtype, []).append(node)
        out += [Mismatch(topic, theirs, ours[0], tuple(sorted(set(nodes))))
                for theirs, nodes in sorted(by_type.items())]
    return out


class TypeWatch:
    """The mismatches of the latest look, and which ones were told already (once each)."""

    def __init__(self) -> None:
        self.current: list[Mismatch] = []
        self._told: set[tuple[str, str]] = set()

    def update(self, found: list[Mismatch]) -> list[Mismatch]:
        """Keep ``found`` as the current mismatches; return those never told before."""
        self.current = found
        new = [m for m in found if m.key not in self._told]
        self._told.update(m.key for m in new)
        return new

    def problems(self) -> list[Problem]:
        return [Problem(WARN, m.message()) for m in self.current]
