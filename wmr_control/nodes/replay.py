"""``replay``: publish a bag's messages again with their recorded spacing (no rosbag2 needed).

    wmr replay BAG [--rate X] [--start-offset S] [--loop] [--topics T ...]
                   [--remap FROM:=TO ...] [--clock]
    wmr replay BAG --check-fbl [--lockstep]

Messages go out as recorded (serialized bytes, the recorded QoS), at bag time divided by
``--rate``; ``--clock`` also publishes /clock from bag time so ``use_sim_time`` nodes follow.
``--check-fbl`` is a regression test for the outer loop: it replays ``odom`` and ``carrot`` into
an ``fbl_controller`` (the parameters the bag was recorded with, when it has them) and compares
the ``wheel_speed_ref`` it computes with the recorded one, stamp by stamp.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import rclpy
import yaml
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from ..bag import (
    PARAMETERS_KEY,
    BagError,
    QosSpec,
    custom_data,
    raw_messages,
    run_topics,
    topic_qos,
    typestore,
)
from ..controllers import CONTROLLERS
from ..validation import wheel_pair
from .common import DATA_QOS, StopRequest, stamp_of, to_ns
from .fbl_controller import FblController
from .record import message_class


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
        remaps[src] = dst
    return remaps


class Player(Node):
    """Publishes the messages of a bag; :meth:`play` paces them while spinning an executor."""

    def __init__(self, bag: str, topics: Sequence[str] | None = None,
                 remap: Mapping[str, str] | None = None, clock: bool = False,
                 **kwargs: Any) -> None:
        super().__init__("replay", **kwargs)
        self.bag = bag
        self.topics = list(topics) if topics else None
        qos = topic_qos(bag)  # also checks that the bag opens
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

    def _publisher(self, topic: str, msgtype: str) -> Any:
        pub = self._publishers_by_topic.get(topic)
        if pub is None:
            pub = self.create_publisher(message_class(msgtype), self.remap.get(topic, topic),
                                        qos_profile(self._qos.get(topic, [])))
            self._publishers_by_topic[topic] = pub
        return pub

    def messages(self, start_offset: float = 0.0) -> Iterator[tuple[str, str, int, bytes]]:
        first = None
        for item in raw_messages(self.bag, self.topics):
            if first is None:
                first = item[2]
            if item[2] - first >= start_offset * 1e9:
                yield item

    def publish(self, topic: str, msgtype: str, t_ns: int, raw: bytes) -> None:
        if self.clock_pub is not None:
            self.clock_pub.publish(Clock(clock=stamp_of(t_ns)))
        self._publisher(topic, msgtype).publish(raw)
        self.published += 1

    def play(self, executor: Any, rate: float = 1.0, start_offset: float = 0.0,
             loop: bool = False, stop: Callable[[], bool] = lambda: False) -> None:
        """Publish every message at its recorded time (divided by ``rate``), spinning
        ``executor`` while waiting; ``loop`` starts over at the end."""
        if not rate > 0:
            raise BagError(f"--rate must be positive, got {rate}")
        self._wait_for_subscribers(executor, stop)
        while True:
            t0_bag = wall0 = None
            for topic, msgtype, t_ns, raw in self.messages(start_offset):
                if t0_bag is None:
                    t0_bag, wall0 = t_ns, time.monotonic()
                due = wall0 + (t_ns - t0_bag) * 1e-9 / rate
                while (left := due - time.monotonic()) > 0 and not stop():
                    executor.spin_once(timeout_sec=min(left, 0.05))
                if stop():
                    return
                self.publish(topic, msgtype, t_ns, raw)
                executor.spin_once(timeout_sec=0)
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


def recorded_parameters(bag: str) -> dict[str, Any]:
    text = custom_data(bag).get(PARAMETERS_KEY)
    return dict(yaml.safe_load(text)) if text else {}


def check_fbl(bag: str, lockstep: bool, values: Mapping[str, Any] | None = None,
              timeout: float = 1.0) -> FblCheck:
    """Replay ``odom`` and ``carrot`` into a fresh ``fbl_controller`` and compare its
    ``wheel_speed_ref`` with the recorded one at every recorded stamp.

    Each odometry sample is published after the carrot samples recorded before it and then
    answered before the next (lockstep pacing), so the check is exact and as fast as the
    controller."""
    topics = run_topics(bag)
    values = {**recorded_parameters(bag), **(values or {})}
    # the bag's stamps are its own time, not this process's clock: no stamp check
    overrides = [Parameter("lockstep", value=lockstep), Parameter("stamp_tolerance", value=0.0)]
    for key, value in values.items():
        head, _, leaf = key.partition(".")
        if key == "controller":
            overrides.append(Parameter(key, value=str(value)))
        elif head == "fbl":
            overrides.append(Parameter(leaf, value=float(value)))
        elif head in ("chassis", "motor", *CONTROLLERS):
            overrides.append(Parameter(key, value=float(value)))
    recorded: dict[int, tuple[float, float]] = {}
    store = typestore()
    for _, msgtype, _, raw in raw_messages(bag, [topics["wheel_speed_ref"]]):
        msg = store.deserialize_cdr(raw, msgtype)
        values, problem = wheel_pair(msg.name, msg.velocity, "velocity")
        if problem is None:
            recorded[msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec] = values
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    ns = "/wmr_check_fbl"  # away from a graph that may be running
    nodes: list[Node] = []
    try:
        fbl = FblController(context=context, namespace=ns, parameter_overrides=overrides)
        player = Player(bag, topics=[topics["odom"], topics["carrot"]], context=context,
                        namespace=ns,
                        remap={topics["odom"]: f"{ns}/odom", topics["carrot"]: f"{ns}/carrot"})
        listener = rclpy.create_node("check_listener", context=context, namespace=ns)
        nodes = [fbl, player, listener]
        computed: dict[int, tuple[float, float]] = {}

        def on_ref(msg: JointState) -> None:
            values, problem = wheel_pair(msg.name, msg.velocity, "velocity")
            if problem is None:
                computed[to_ns(msg.header.stamp)] = values

        listener.create_subscription(JointState, f"{ns}/wheel_speed_ref", on_ref, DATA_QOS)
        executor = EventsExecutor(context=context)
        for node in nodes:
            executor.add_node(node)
        kinds = {topics["odom"]: "odom", topics["carrot"]: "carrot"}
        published: dict[int, set[str]] = {}
        with StopRequest() as stop:
            player._wait_for_subscribers(executor, lambda: stop.signal is not None)
            for topic, msgtype, _, raw in player.messages():
                player.publish(topic, msgtype, 0, raw)
                stamp = _stamp_of_raw(store, raw, msgtype)
                seen = published.setdefault(stamp, set())
                seen.add(kinds[topic])
                # the sample that lets the controller answer: the pair (lockstep), or the odom
                answerable = seen == {"odom", "carrot"} if lockstep else kinds[topic] == "odom"
                end = time.monotonic() + timeout
                while (answerable and stamp in recorded and stamp not in computed
                       and time.monotonic() < end and stop.signal is None):
                    executor.spin_once(timeout_sec=0.01)
                executor.spin_once(timeout_sec=0)
                if stop.signal is not None:
                    break
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
    common = [s for s in recorded if s in computed]
    error = max((max(abs(computed[s][0] - recorded[s][0]), abs(computed[s][1] - recorded[s][1]))
                 for s in common), default=float("inf"))
    return FblCheck(len(common), len(recorded) - len(common), error)


def _stamp_of_raw(store: Any, raw: bytes, msgtype: str) -> int:
    msg = store.deserialize_cdr(raw, msgtype)
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


# main() --------------------------------------------------------------------------------------

def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", help="rosbag2 directory")
    p.add_argument("--rate", type=float, default=1.0, help="speed factor (2 = twice as fast)")
    p.add_argument("--start-offset", type=float, default=0.0, metavar="S",
                   help="skip the first S seconds of the bag")
    p.add_argument("--loop", action="store_true", help="start over at the end")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="replay only these topics")
    p.add_argument("--remap", nargs="+", default=[], metavar="FROM:=TO",
                   help="publish a topic under another name")
    p.add_argument("--clock", action="store_true", help="publish /clock from bag time")
    p.add_argument("--check-fbl", action="store_true",
                   help="regression-test fbl_controller against the recorded references")
    p.add_argument("--lockstep", action="store_true",
                   help="with --check-fbl: the bag was recorded in lockstep")
    p.add_argument("--tolerance", type=float, default=1e-6, metavar="RAD_S",
                   help="with --check-fbl: largest accepted difference")


def run(options: argparse.Namespace, ros_args: list[str] | None = None) -> int:
    if options.check_fbl:
        result = check_fbl(options.bag, options.lockstep)
        verdict = "PASS" if result.passed(options.tolerance) else "FAIL"
        print(f"{verdict}: {result.compared} wheel_speed_ref samples compared, "
              f"{result.missing} not reproduced, largest difference "
              f"{result.max_error:.3g} rad/s (tolerance {options.tolerance:g})")
        return 0 if verdict == "PASS" else 1
    rclpy.init(args=ros_args, signal_handler_options=SignalHandlerOptions.NO)
    player = None
    try:
        player = Player(options.bag, options.topics, parse_remaps(options.remap),
                        options.clock)
        executor = EventsExecutor()
        executor.add_node(player)
        with StopRequest() as stop:
            player.play(executor, options.rate, options.start_offset, options.loop,
                        lambda: stop.signal is not None)
        print(f"replayed {player.published} messages from {options.bag}")
        return 0
    finally:
        if player is not None:
            player.destroy_node()
        rclpy.try_shutdown()


def main(args: list[str] | None = None) -> int:
    argv = list(sys.argv if args is None else args)
    p = argparse.ArgumentParser(prog="replay", description=__doc__.splitlines()[0])
    add_arguments(p)
    options = p.parse_args(remove_ros_args(argv)[1:])
    try:
        return run(options, argv)
    except BagError as exc:
        print(f"replay: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
