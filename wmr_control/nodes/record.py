"""``record``: a rosbag2 recorder for the graph, for where only the venv exists (no rosbag2).

    wmr record [-o DIR] [--storage {mcap,sqlite3}] [--overwrite] [TOPIC ...] [--ros-args ...]

Subscribes serialized (``raw=True``) to each topic once a publisher of it appears (default:
everything the graph publishes, plus /clock when present) and writes each message as it comes,
stamped with the node's clock. With ``use_sim_time`` the stamps are the latest ``/clock``
received; messages that come before the first ``/clock`` are held and stamped then (with their
header stamp where they have one, never 0), so a replay keeps the run's timing. The bag is what
Jazzy's ``ros2 bag record`` writes: metadata version 9, the publishers' offered QoS and the type
description hash per topic. Everything received is on disk within half a second (``kill -9``
or a power cut loses at most that; ``wmr reindex`` then rebuilds the metadata); Ctrl-C or
SIGTERM closes the bag with everything received. A full or read-only disk stops the recording
with one line (exit status 2) and the bag closed with what it held. A message equal to the
previous one on its topic, header stamp and bytes (and, stamped 0, bag time), is a re-send (a
lockstep step sent again), not a new sample: it is not written (``storage.bag.Resends``), so
each step is in the bag once.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.validate_topic_name import validate_topic_name
from rosgraph_msgs.msg import Clock as ClockMsg

from wmr_control.base.stop import request_stop
from wmr_control.nodes.topic_discovery import message_class, new_publishers, subscription_qos
from wmr_control.storage.bag import (
    CLOCK_TOPIC,
    GRAPH_TOPICS,
    BagError,
    BagRecorder,
    QosSpec,
    Resends,
    leading_stamp_ns,
)

DISCOVERY_PERIOD_S = 0.2  # wall time between looks for new topics
FLUSH_CHECK_S = 0.1  # wall time between checks that the bag's flush is due
QUEUE_DEPTH = 1000  # subscription history: room for bursts while the executor is busy
PENDING_LIMIT = 100_000  # messages held while waiting for the first /clock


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


def check_topic_name(name: str) -> str:
    """A valid ROS topic name, else :class:`BagError` naming it."""
    try:
        validate_topic_name(name)
    except Exception as exc:  # rclpy's InvalidTopicNameException, with a caret drawing
        reason = str(exc).splitlines()[0].removeprefix("Invalid topic name: ")
        raise BagError(f"invalid topic name {name!r}: {reason.rstrip(':')}") from None
    return name


def clock_stamp_ns(raw: bytes) -> int | None:
    """The time in a serialized rosgraph_msgs/Clock, or None."""
    return leading_stamp_ns("rosgraph_msgs/msg/Clock", raw)


class Recorder(Node):
    """Writes the chosen topics into a new bag while it spins."""

    drain_on_stop = True  # run_node keeps spinning briefly after a stop: nothing is left behind

    def __init__(self, output: str, topics: Sequence[str] | None = None, storage: str = "mcap",
                 overwrite: bool = False, custom_data: Mapping[str, str] | None = None,
                 written: Callable[[int], None] | None = None, **kwargs: Any) -> None:
        """``written(n)``: told the number of messages in the bag so far, ten times a second
        (``wmr record``'s progress)."""
        super().__init__("record", **kwargs)
        names = list(topics) if topics else [*GRAPH_TOPICS, CLOCK_TOPIC]
        wanted = set()
        for t in names:
            try:
                wanted.add(self.resolve_topic_name(check_topic_name(t)))
            except BagError:
                self.destroy_node()
                raise
            except Exception as exc:  # rclpy's RCLError for names it cannot expand
                self.destroy_node()
                raise BagError(f"invalid topic name {t!r}: {str(exc).splitlines()[0]}") from None
        self.wanted = wanted
        try:
            self.bag = BagRecorder(output, storage, overwrite, custom_data)
        except BagError:
            self.destroy_node()
            raise
        self.failure: str | None = None  # why recording stopped early (one line)
        self.sim_time = bool(self.get_parameter("use_sim_time").value)
        self.resends = Resends(self.sim_time)  # re-sent samples are not written
        self.written = written
        self._subscriptions_by_topic: dict[str, Any] = {}
        self.clock_ns: int | None = None  # latest /clock (simulated time only)
        self.pending: list[tuple[str, str, bytes]] = []  # before the first /clock
        self.dropped_pending = 0
        if self.sim_time:
            self.create_subscription(ClockMsg, CLOCK_TOPIC, self._on_clock, QoSProfile(
                depth=10, reliability=ReliabilityPolicy.BEST_EFFORT), raw=True)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(DISCOVERY_PERIOD_S, self.discover, clock=steady)
        self.create_timer(FLUSH_CHECK_S, self._flush_if_due, clock=steady)
        self.discover()
        self.get_logger().info(f"recording into {self.bag.path} ({storage})")

    def discover(self) -> None:
        """Subscribe to every wanted topic that has a publisher now."""
        for topic, msgtype, infos in new_publishers(self, self.wanted,
                                                    self._subscriptions_by_topic):
            try:
                cls = message_class(msgtype)
                self.bag.add_topic(topic, msgtype, [qos_spec(i.qos_profile) for i in infos],
                                   type_hash_text(infos[0]))
            except (BagError, ImportError, AttributeError, ValueError) as exc:
                if self.bag.closed:  # the disk failed
                    self._stop(str(exc))
                    return
                self.get_logger().warn(f"not recording {topic}: {exc}")
                self.wanted.discard(topic)
                continue
            self._subscriptions_by_topic[topic] = self.create_subscription(
                cls, topic, self._writer_for(topic), subscription_qos(infos, QUEUE_DEPTH),
                raw=True)
            self.get_logger().info(f"recording {topic} ({msgtype})")

    def _writer_for(self, topic: str):
        clock = self.get_clock()
        msgtype = self.bag.topic_type(topic)

        def write(data: bytes) -> None:
            if self.bag.closed:
                return
            if not self.sim_time:
                self._write(topic, clock.now().nanoseconds, data)
            elif self.clock_ns is not None:
                self._write(topic, self.clock_ns, data)
            elif len(self.pending) < PENDING_LIMIT:
                self.pending.append((topic, msgtype, data))
            else:
                self.dropped_pending += 1
                self.get_logger().warn(f"no /clock yet (use_sim_time): {self.dropped_pending} "
                                       "messages dropped", throttle_duration_sec=2.0)

        return write

    def _on_clock(self, raw: bytes) -> None:
        stamp = clock_stamp_ns(raw)
        if stamp is None:
            return
        first = self.clock_ns is None
        self.clock_ns = stamp
        if first and self.pending:
            self._write_pending(stamp)

    def _write_pending(self, clock_ns: int | None) -> None:
        """The messages held before the first /clock: at their header stamp (not after
        ``clock_ns``), or at ``clock_ns``; without either they cannot be placed in time."""
        pending, self.pending = self.pending, []
        unplaced = 0
        for topic, msgtype, data in pending:
            stamp = leading_stamp_ns(msgtype, data)
            if stamp is not None and stamp > 0:
                stamp = min(stamp, clock_ns) if clock_ns is not None else stamp
            else:
                stamp = clock_ns
            if stamp is None:
                unplaced += 1
                continue
            self._write(topic, stamp, data)
        if unplaced:
            self.get_logger().warn(f"{unplaced} messages without a header came before any "
                                   "/clock: not recorded")

    def _write(self, topic: str, t_ns: int, data: bytes) -> None:
        if self.bag.closed or self.resends.repeat(topic, self.bag.topic_type(topic), t_ns,
                                                  data):
            return
        try:
            self.bag.write(topic, t_ns, data)
        except BagError as exc:
            self._stop(str(exc))

    def _flush_if_due(self) -> None:
        try:
            self.bag.flush_if_due()
        except BagError as exc:
            self._stop(str(exc))
        if self.written is not None:
            self.written(sum(self.bag.counts.values()))

    def _stop(self, failure: str) -> None:
        """Recording cannot go on (the bag is closed already): stop the process's spin."""
        if self.failure is None:
            self.failure = failure
            request_stop()

    def shutdown(self) -> None:
        self.close()

    def close(self) -> None:
        """Finish the bag (metadata written): it opens from here on."""
        if self.pending:
            self._write_pending(self.clock_ns)
        if not self.bag.closed:
            self.bag.close()
            total = sum(self.bag.counts.values())
            repeats = sum(self.resends.skipped.values())
            self.get_logger().info(f"closed {self.bag.path}: {total} messages" + (
                f" ({repeats} re-sent samples not written again)" if repeats else ""))
            if self.written is not None:
                self.written(total)

    def destroy_node(self) -> None:
        if hasattr(self, "bag"):
            self.close()
        super().destroy_node()

