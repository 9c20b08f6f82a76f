"""``record``: a rosbag2 recorder for the graph, for where only the venv exists (no rosbag2).

    wmr record [-o DIR] [--storage {mcap,sqlite3}] [--overwrite] [TOPIC ...] [--ros-args ...]

Subscribes serialized (``raw=True``) to each topic once a publisher of it appears (default:
everything the graph publishes, plus /clock when present) and writes each message as it comes,
stamped with the node's clock (simulated time with ``use_sim_time``). The bag is what Jazzy's
``ros2 bag record`` writes: metadata version 9, the publishers' offered QoS and the type
description hash per topic. Ctrl-C or SIGTERM closes the bag: everything received is in it.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Mapping, Sequence
from datetime import datetime
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.utilities import remove_ros_args

from ..bag import CLOCK_TOPIC, GRAPH_TOPICS, STORAGES, BagError, BagRecorder, QosSpec
from .common import run_node

DISCOVERY_PERIOD_S = 0.2  # wall time between looks for new topics
QUEUE_DEPTH = 1000  # subscription history: room for bursts while the executor is busy


def message_class(msgtype: str) -> type:
    """``nav_msgs/msg/Odometry`` -> the Python message class."""
    package, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def qos_spec(profile: QoSProfile) -> QosSpec:
    return QosSpec(
        reliability=profile.reliability.name.lower(), durability=profile.durability.name.lower(),
        history=profile.history.name.lower(), depth=profile.depth,
        liveliness=profile.liveliness.name.lower(), deadline_ns=profile.deadline.nanoseconds,
        lifespan_ns=profile.lifespan.nanoseconds,
        liveliness_lease_ns=profile.liveliness_lease_duration.nanoseconds)


def type_hash_text(info: Any) -> str | None:
    h = info.topic_type_hash
    return f"RIHS{h.version:02d}_{bytes(h.value).hex()}" if h.version > 0 else None


class Recorder(Node):
    """Writes the chosen topics into a new bag while it spins."""

    drain_on_stop = True  # run_node keeps spinning briefly after a stop: nothing is left behind

    def __init__(self, output: str, topics: Sequence[str] | None = None, storage: str = "mcap",
                 overwrite: bool = False, custom_data: Mapping[str, str] | None = None,
                 **kwargs: Any) -> None:
        super().__init__("record", **kwargs)
        self.bag = BagRecorder(output, storage, overwrite, custom_data)
        names = list(topics) if topics else [*GRAPH_TOPICS, CLOCK_TOPIC]
        self.wanted = {self.resolve_topic_name(t) for t in names}
        self._subscriptions_by_topic: dict[str, Any] = {}
        self.create_timer(DISCOVERY_PERIOD_S, self.discover,
                          clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.discover()
        self.get_logger().info(f"recording into {self.bag.path} ({storage})")

    def discover(self) -> None:
        """Subscribe to every wanted topic that has a publisher now."""
        for topic, types in self.get_topic_names_and_types():
            if topic not in self.wanted or topic in self._subscriptions_by_topic:
                continue
            infos = self.get_publishers_info_by_topic(topic)
            if not infos:
                continue
            msgtype = types[0]
            try:
                cls = message_class(msgtype)
                self.bag.add_topic(topic, msgtype, [qos_spec(i.qos_profile) for i in infos],
                                   type_hash_text(infos[0]))
            except (BagError, ImportError, AttributeError, ValueError) as exc:
                self.get_logger().warn(f"not recording {topic}: {exc}")
                self.wanted.discard(topic)
                continue
            self._subscriptions_by_topic[topic] = self.create_subscription(
                cls, topic, self._writer_for(topic), self._subscription_qos(infos), raw=True)
            self.get_logger().info(f"recording {topic} ({msgtype})")

    @staticmethod
    def _subscription_qos(infos: Sequence[Any]) -> QoSProfile:
        """Compatible with every publisher; transient local when all offer it (a latched
        path is recorded too)."""
        reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
        latched = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
        return QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=QUEUE_DEPTH,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)

    def _writer_for(self, topic: str):
        clock = self.get_clock()

        def write(data: bytes) -> None:
            if not self.bag.closed:
                self.bag.write(topic, clock.now().nanoseconds, data)

        return write

    def shutdown(self) -> None:
        self.close()

    def close(self) -> None:
        """Finish the bag (metadata written): it opens from here on."""
        if not self.bag.closed:
            self.bag.close()
            total = sum(self.bag.counts.values())
            self.get_logger().info(f"closed {self.bag.path}: {total} messages")

    def destroy_node(self) -> None:
        self.close()
        super().destroy_node()


def default_bag_name() -> str:
    return datetime.now().strftime("rosbag2_%Y_%m_%d-%H_%M_%S")


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="record", description=__doc__.splitlines()[0])
    p.add_argument("topics", nargs="*", metavar="TOPIC",
                   help=f"topics to record (default: {' '.join(GRAPH_TOPICS)} {CLOCK_TOPIC})")
    p.add_argument("-o", "--output", help="bag directory (default: rosbag2_<date>-<time>)")
    p.add_argument("-s", "--storage", choices=sorted(STORAGES), default="mcap")
    p.add_argument("--overwrite", action="store_true", help="replace an existing bag")
    return p


def main(args: list[str] | None = None) -> int:
    argv = list(sys.argv if args is None else args)
    options = parser().parse_args(remove_ros_args(argv)[1:])
    output = options.output or default_bag_name()
    try:
        return run_node(lambda: Recorder(output, options.topics or None, options.storage,
                                         options.overwrite), argv)
    except BagError as exc:
        print(f"record: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
