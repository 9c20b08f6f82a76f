"""Finding the graph's topics as their publishers appear, for the nodes that take every topic
serialized (``record``, ``foxglove_bridge``): each topic's type, its publishers' offered QoS,
and a subscription QoS compatible with all of them; and, for every node, the publishers of
its subscribed topics with their types (``graph/topic_types.py`` compares them)."""

from __future__ import annotations

import importlib
from collections.abc import Collection, Sequence
from typing import Any

from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def message_class(msgtype: str) -> type:
    """``nav_msgs/msg/Odometry`` -> the Python message class."""
    package, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def type_name(cls: type) -> str:
    """The Python message class -> ``geometry_msgs/msg/TwistStamped`` (:func:`message_class`'s
    inverse)."""
    package, kind = cls.__module__.split(".")[:2]
    return f"{package}/{kind}/{cls.__name__}"


def subscribed_types(node: Node) -> dict[str, set[str]]:
    """Each topic ``node`` subscribes to (fully qualified) -> the types it takes it as."""
    out: dict[str, set[str]] = {}
    for sub in node.subscriptions:
        out.setdefault(sub.topic_name, set()).add(type_name(sub.msg_type))
    return out


def publisher_types(node: Node, topics: Collection[str]) -> dict[str, list[tuple[str, str]]]:
    """Each of ``topics`` -> (node's full name, type) of each of its publishers in the graph."""
    def full(info: Any) -> str:
        return f"{info.node_namespace.rstrip('/')}/{info.node_name}"

    return {topic: [(full(i), i.topic_type) for i in node.get_publishers_info_by_topic(topic)]
            for topic in topics}


def new_publishers(node: Node, wanted: Collection[str], taken: Collection[str]
                   ) -> list[tuple[str, str, list[Any]]]:
    """``(topic, type, publisher infos)`` of each wanted topic (fully qualified) not yet taken
    that has a publisher now."""
    found = []
    for topic, types in node.get_topic_names_and_types():
        if topic not in wanted or topic in taken:
            continue
        infos = node.get_publishers_info_by_topic(topic)
        if infos:
            found.append((topic, types[0], infos))
    return found


def latched(infos: Sequence[Any]) -> bool:
    """Every publisher offers transient local (a latched topic: the path, the robot model)."""
    return bool(infos) and all(
        i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)


def subscription_qos(infos: Sequence[Any], depth: int, best_effort: bool = False) -> QoSProfile:
    """Compatible with every publisher: reliable where all offer it (unless ``best_effort``:
    a reader that must never make a publisher resend), transient local where all offer it (a
    latched topic's last message is received too, reliably where offered)."""
    keep = latched(infos)
    reliable = (keep or not best_effort) and all(
        i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if keep else DurabilityPolicy.VOLATILE)
