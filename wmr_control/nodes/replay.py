"""``replay``: publish a bag's messages again with their recorded spacing (no rosbag2 needed).

    wmr replay BAG [--rate X] [--start-offset S] [--loop] [--topics T ...]
                   [--remap FROM:=TO ...] [--clock]
    wmr replay BAG --check-fbl [--lockstep]

Messages go out as recorded (serialized bytes, the recorded QoS), at bag time divided by
``--rate``; ``--clock`` also publishes /clock from bag time so ``use_sim_time`` nodes follow.
Messages that do not deserialize are not published: they are counted, and a bag with any ends
the replay with one line and exit status 2.
``--check-fbl`` is a regression test for the outer loop: it feeds ``odom`` and ``carrot``, in bag
time order and on a clock at bag time, to an ``fbl_controller`` (the parameters the bag was
recorded with, when it has them) and compares the ``wheel_speed_ref`` it computes with the
recorded one, stamp by stamp: the verdict depends on the bag's contents alone.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import rclpy
from nav_msgs.msg import Odometry
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
from rclpy.time import Time
from rosgraph_msgs.msg import Clock

from wmr_control.base.spec import ParameterError
from wmr_control.base.stop import StopRequest
from wmr_control.base.wheels import wheel_pair
from wmr_control.graph.routing import GRAPH_ROUTES
from wmr_control.nodes.fbl_controller import FblController
from wmr_control.nodes.messages import stamp_of, to_ns
from wmr_control.nodes.record import check_topic_name
from wmr_control.nodes.topic_discovery import message_class
from wmr_control.storage.bag import (
    BagError,
    MessageStream,
    QosSpec,
    bag_span,
    recorded_parameters,
    run_topics,
    topic_qos,
)

MIN_RATE = 0.01  # slowest --rate: a replay takes at most 100 times the bag's span


def qos_profile(specs: Sequence[QosSpec]) -> QoSProfile:
    """A publisher QoS offering what the recorded publishers offered (depth at least 10)."""
    if not specs:
        return QoSProfile(depth=10)
    q = specs[0]  # discovery does not carry history and depth: those come back "unknown", 0

    def pick(enum: Any, name: str, default: Any) -> Any:
        value = getattr(enum, name.upper(), None)
        return default if value is None or name in ("unknown", "system_default") else value

    return QoSProfile(
        history=pick(HistoryPolicy, q.history, HistoryPolicy.KEEP_LAST), depth=max(q.depth, 10),
        reliability=pick(ReliabilityPolicy, q.reliability, ReliabilityPolicy.RELIABLE),
        durability=pick(DurabilityPolicy, q.durability, DurabilityPolicy.VOLATILE))


def parse_remaps(items: Sequence[str]) -> dict[str, str]:
    remaps = {}
    for item in items:
        src, sep, dst = item.partition(":=")
        if not sep or not src or not dst:
            raise BagError(f"--remap expects FROM:=TO, got {item!r}")
        remaps[check_topic_name(src)] = check_topic_name(dst)
    return remaps


class Player(Node):
    """Publishes the messages of a bag; :meth:`play` paces them while spinning an executor."""

    def __init__(self, bag: str, topics: Sequence[str] | None = None,
                 remap: Mapping[str, str] | None = None, clock: bool = False,
                 **kwargs: Any) -> None:
        super().__init__("replay", **kwargs)
        self.bag = bag
        self.topics = [check_topic_name(t) for t in topics] if topics else None
        qos = topic_qos(bag)  # also checks that the bag opens
        self.start_ns, self.end_ns = bag_span(bag)
        if self.topics:
            missing = [t for t in self.topics if t not in qos]
            if missing:
                raise BagError(f"{bag}: no topic {', '.join(missing)} (it has "
                               f"{', '.join(sorted(qos))})")
        self.remap = dict(remap or {})
        self._publishers_by_topic: dict[str, Any] = {}
        self._qos = qos
        self.clock_pub = self.create_publisher(Clock, "/clock", 10) if clock else None
        self.published = 0
        self.stream: MessageStream | None = None  # the last pass over the bag
        self.undecodable = 0  # over every pass

    def _publisher(self, topic: str, msgtype: str) -> Any:
        pub = self._publishers_by_topic.get(topic)
        if pub is None:
            pub = self.create_publisher(message_class(msgtype), self.remap.get(topic, topic),
                                        qos_profile(self._qos.get(topic, [])))
            self._publishers_by_topic[topic] = pub
        return pub

    def check_start_offset(self, start_offset: float) -> None:
        span = (self.end_ns - self.start_ns) * 1e-9
        if not (math.isfinite(start_offset) and 0 <= start_offset <= span):
            raise BagError(f"--start-offset {start_offset:g} s is outside the bag "
                           f"{self.bag} (it spans {span:.6g} s)")

    def messages(self, start_offset: float = 0.0
                 ) -> Iterator[tuple[str, str, int, bytes, Any]]:
        """``(topic, type, bag time, raw, message)`` from ``start_offset`` seconds after the
        bag's first message on; undecodable ones are counted (``stream``) and left out."""
        self.check_start_offset(start_offset)
        self.stream = stream = MessageStream(self.bag, self.topics)
        first = self.start_ns
        try:
            for item in stream:
                if item[2] - first >= start_offset * 1e9:
                    yield item
        finally:
            self.undecodable += sum(stream.undecodable.values())

    def publish(self, topic: str, msgtype: str, t_ns: int, raw: bytes) -> None:
        if self.clock_pub is not None:
            self.clock_pub.publish(Clock(clock=stamp_of(t_ns)))
        self._publisher(topic, msgtype).publish(raw)
        self.published += 1

    def play(self, executor: Any, rate: float = 1.0, start_offset: float = 0.0,
             loop: bool = False, stop: Callable[[], bool] = lambda: False) -> None:
        """Publish every message at its recorded time (divided by ``rate``), spinning
        ``executor`` while waiting; ``loop`` starts over at the end."""
        if not (math.isfinite(rate) and rate >= MIN_RATE):
            raise BagError(f"--rate must be finite and at least {MIN_RATE:g}, got {rate:g}")
        self.check_start_offset(start_offset)
        self._wait_for_subscribers(executor, stop)
        while True:
            t0_bag = wall0 = None
            for topic, msgtype, t_ns, raw, _ in self.messages(start_offset):
                if t0_bag is None:
                    t0_bag, wall0 = t_ns, time.monotonic()
                due = wall0 + (t_ns - t0_bag) * 1e-9 / rate
                while (left := due - time.monotonic()) > 0 and not stop():
                    executor.spin_once(timeout_sec=min(left, 0.05))
                if stop():
                    return
                self.publish(topic, msgtype, t_ns, raw)
                executor.spin_once(timeout_sec=0)
            if self.stream is not None and (damage := self.stream.damage()) is not None:
                raise BagError(f"{damage}; those were not published ({self.published} were)")
            if not loop or t0_bag is None:
                return

    def _wait_for_subscribers(self, executor: Any, stop: Callable[[], bool],
                              timeout: float = 2.0) -> None:
        """Give discovery a moment so the first messages are not lost."""
        end = time.monotonic() + timeout
        while time.monotonic() < end and not stop():
            executor.spin_once(timeout_sec=0.05)
            if self.count_graph_subscribers():
                time.sleep(0.2)
                return

    def count_graph_subscribers(self) -> int:
        return sum(self.count_subscribers(self.remap.get(t, t))
                   for t in (self.topics or list(self._qos)))


# The outer-loop regression test --------------------------------------------------------------

@dataclass
class FblCheck:
    compared: int
    missing: int
    max_error: float  # rad/s

    def passed(self, tolerance: float) -> bool:
        return self.compared > 0 and self.missing == 0 and self.max_error <= tolerance


class CheckedFbl(FblController):
    """The controller under test, fed by hand (no transport in between, so nothing depends on
    when or in which order messages would arrive) on a ROS clock the check sets (bag time, for
    the watchdogs); its wheel-speed answers kept by stamp."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.answers: dict[int, tuple[float, float]] = {}
        # as rclpy's TimeSource does for /clock, but with no subscription a graph could feed
        self.get_clock()._set_ros_time_is_active(True)

    def feed(self, t_ns: int, kind: str, msg: Odometry | None = None) -> None:
        """At ``t_ns`` (bag time): an ``odom`` or ``carrot`` message arrives, or (``tick``) the
        watchdog timer runs."""
        self.get_clock().set_ros_time_override(Time(nanoseconds=t_ns))
        if kind == "odom":
            self._on_odom(msg)
        elif kind == "carrot":
            self._on_carrot(msg)
        else:
            self._watchdog()

    def _publish(self, sec: int, nanosec: int, out: Any) -> tuple:
        self.answers[sec * 1_000_000_000 + nanosec] = (out.omega_r_ref, out.omega_l_ref)
        return super()._publish(sec, nanosec, out)


ARRIVAL_ORDER = {"carrot": 0, "odom": 1, "tick": 2}  # at equal bag times (ties)


def check_inputs(odom: Sequence[tuple[int, int, Any]], carrot: Sequence[tuple[int, int, Any]],
                 ref_stamps: Sequence[int], lockstep: bool) -> list[tuple[int, str, Any]]:
    """What the controller is fed, ``(time, kind, message)``, from ``(bag time, stamp,
    message)`` of the recorded inputs: sorted by bag time (the recorder's arrival), ties by
    kind and stamp, so the order is the bag's contents, not the order the bag stores them
    in. In real time, each recorded reference whose stamp is no odom's was the watchdog's
    zero: a watchdog tick at that stamp lets the controller judge it again."""
    events = [(t, ARRIVAL_ORDER[kind], stamp, kind, msg)
              for kind, items in (("odom", odom), ("carrot", carrot)) for t, stamp, msg in items]
    if not lockstep:
        odom_stamps = {stamp for _, stamp, _ in odom}
        events += [(s, ARRIVAL_ORDER["tick"], s, "tick", None)
                   for s in set(ref_stamps) - odom_stamps]
    events.sort(key=lambda e: e[:3])
    return [(t, kind, msg) for t, _, _, kind, msg in events]


def compare_refs(recorded: Mapping[int, tuple[float, float]],
                 computed: Mapping[int, tuple[float, float]]) -> FblCheck:
    """Every recorded reference against the one computed for its stamp."""
    common = [s for s in recorded if s in computed]
    error = max((max(abs(computed[s][0] - recorded[s][0]), abs(computed[s][1] - recorded[s][1]))
                 for s in common), default=float("inf"))
    return FblCheck(len(common), len(recorded) - len(common), error)


def check_fbl(bag: str, lockstep: bool, values: Mapping[str, Any] | None = None) -> FblCheck:
    """Feed the recorded ``odom`` and ``carrot`` to a fresh ``fbl_controller`` and compare its
    ``wheel_speed_ref`` with the recorded one at every recorded stamp.

    The verdict is a function of the bag alone: the inputs go in in bag-time order
    (:func:`check_inputs`) straight to the controller's callbacks, on a clock set to each
    message's bag time (real time: a recorded gap makes an input stale here as it did in the
    run); lockstep pairs by stamps."""
    topics = run_topics(bag)
    values = {**recorded_parameters(bag), **(values or {})}
    # the bag's stamps are its own time, not this process's clock: no stamp check
    overrides = [Parameter("lockstep", value=lockstep), Parameter("stamp_tolerance", value=0.0)]
    route = GRAPH_ROUTES["fbl_controller"]  # the names the recording graph gave it
    for key, value in values.items():
        try:
            if key == "controller":
                overrides.append(Parameter(key, value=str(value)))
            elif (name := route.name_for(key)) is not None:
                overrides.append(Parameter(name, value=float(value)))
        except ValueError:
            raise BagError(f"{bag}: recorded parameter {key}: not a number ({value!r})") from None
    recorded: dict[int, tuple[float, float]] = {}
    refs = MessageStream(bag, [topics["wheel_speed_ref"]])
    invalid = 0
    for _, _, _, _, msg in refs:
        pair, problem = wheel_pair(msg.name, msg.velocity, "velocity")
        if problem is None:
            recorded[msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec] = pair
        else:
            invalid += 1
    if (damage := refs.damage()) is not None:
        raise BagError(f"{damage}: no verdict")
    if invalid:
        raise BagError(f"{bag}: {invalid} recorded {topics['wheel_speed_ref']} messages lack "
                       "the two wheel velocities: the bag is damaged, no verdict")
    inputs = MessageStream(bag, [topics["odom"], topics["carrot"]])
    kinds = {topics["odom"]: "odom", topics["carrot"]: "carrot"}
    received: dict[str, list[tuple[int, int, Any]]] = {"odom": [], "carrot": []}
    for topic, _, t_ns, raw, msg in inputs:
        received[kinds[topic]].append((t_ns, to_ns(msg.header.stamp),
                                       deserialize_message(raw, Odometry)))
    if (damage := inputs.damage()) is not None:
        raise BagError(f"{damage}: no verdict")
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    fbl = None
    try:
        # the recorded frames carry the recorded graph's namespace as prefix, not ours
        recorded_ns = topics["odom"].rsplit("/", 1)[0].strip("/")
        fbl = CheckedFbl(context=context, namespace="/wmr_check_fbl", parameter_overrides=[
            *overrides, Parameter("tf_frame_prefix", value=recorded_ns)])
        with StopRequest() as stop:
            for t_ns, kind, msg in check_inputs(received["odom"], received["carrot"],
                                                list(recorded), lockstep):
                fbl.feed(t_ns, kind, msg)
                if stop.signal is not None:
                    break
        computed = fbl.answers
    except ParameterError as exc:
        raise BagError(f"{bag}: the recorded parameters are refused: {exc}") from None
    finally:
        if fbl is not None:
            fbl.destroy_node()
        rclpy.try_shutdown(context=context)
    return compare_refs(recorded, computed)


def play_bag(bag: str, rate: float, offset: float, loop: bool, topics: Sequence[str] | None,
             remaps: Mapping[str, str], clock: bool, ros_args: list[str] | None = None) -> int:
    """Play ``bag`` (from ``offset`` s, at ``rate``, over and over with ``loop``) until its end
    or a stop request; the number of messages published."""
    rclpy.init(args=ros_args, signal_handler_options=SignalHandlerOptions.NO)
    player = None
    try:
        player = Player(bag, topics, remaps, clock)
        player.check_start_offset(offset)
        span = (player.end_ns - player.start_ns) * 1e-9 - offset
        player.get_logger().info(f"replaying {span:.6g} s of {bag} at x{rate:g}: "
                                 f"{span / rate:.6g} s{' per pass' if loop else ''}")
        executor = EventsExecutor()
        executor.add_node(player)
        with StopRequest() as stop:
            player.play(executor, rate, offset, loop, lambda: stop.signal is not None)
        return player.published
    finally:
        if player is not None:
            player.destroy_node()
        rclpy.try_shutdown()
