"""``replay``: publish a bag's messages again with their recorded spacing (no rosbag2 needed).

    wmr replay BAG [--rate X] [--start-offset S] [--loop] [--topics T ...]
                   [--remap FROM:=TO ...] [--clock]
    wmr replay BAG --check-fbl [--lockstep]

Messages go out as recorded (serialized bytes, the recorded QoS), at bag time divided by
``--rate``; ``--clock`` also publishes /clock from bag time so ``use_sim_time`` nodes follow.
Messages that do not deserialize are not published: they are counted, and a bag with any ends
the replay with one line and exit status 2.
``--check-fbl`` is a regression test for the outer loop: it replays ``odom`` and ``carrot`` into
an ``fbl_controller`` (the parameters the bag was recorded with, when it has them) and compares
the ``wheel_speed_ref`` it computes with the recorded one, stamp by stamp.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import rclpy
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from ..bag import (
    BagError,
    MessageStream,
    OneLineParser,
    QosSpec,
    bag_span,
    finite_number,
    recorded_parameters,
    run_topics,
    topic_qos,
)
from ..params import ParameterError
from ..routing import GRAPH_ROUTES
from ..validation import wheel_pair
from .common import DATA_QOS, StopRequest, stamp_of, to_ns
from .fbl_controller import FblController
from .record import check_topic_name, message_class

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
        values, problem = wheel_pair(msg.name, msg.velocity, "velocity")
        if problem is None:
            recorded[msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec] = values
        else:
            invalid += 1
    if (damage := refs.damage()) is not None:
        raise BagError(f"{damage}: no verdict")
    if invalid:
        raise BagError(f"{bag}: {invalid} recorded {topics['wheel_speed_ref']} messages lack "
                       "the two wheel velocities: the bag is damaged, no verdict")
    context = rclpy.Context()
    rclpy.init(context=context, signal_handler_options=SignalHandlerOptions.NO)
    ns = "/wmr_check_fbl"  # away from a graph that may be running
    nodes: list[Node] = []
    player = None
    try:
        # the recorded frames carry the recorded graph's namespace as prefix, not ours
        recorded_ns = topics["odom"].rsplit("/", 1)[0].strip("/")
        fbl = FblController(context=context, namespace=ns, parameter_overrides=[
            *overrides, Parameter("tf_frame_prefix", value=recorded_ns)])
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
            for topic, msgtype, _, raw, msg in player.messages():
                player.publish(topic, msgtype, 0, raw)
                stamp = to_ns(msg.header.stamp)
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
    except ParameterError as exc:
        raise BagError(f"{bag}: the recorded parameters are refused: {exc}") from None
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
    if player is not None and player.undecodable:
        raise BagError(f"{player.stream.damage() if player.stream else bag}: no verdict")
    common = [s for s in recorded if s in computed]
    error = max((max(abs(computed[s][0] - recorded[s][0]), abs(computed[s][1] - recorded[s][1]))
                 for s in common), default=float("inf"))
    return FblCheck(len(common), len(recorded) - len(common), error)


# main() --------------------------------------------------------------------------------------

def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", help="rosbag2 directory")
    p.add_argument("--rate", type=finite_number(MIN_RATE), metavar="X",
                   help=f"speed factor (2 = twice as fast; at least {MIN_RATE:g}; default 1)")
    p.add_argument("--start-offset", type=finite_number(0.0), metavar="S",
                   help="skip the first S seconds of the bag (within its span)")
    p.add_argument("--loop", action="store_true", help="start over at the end")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="replay only these topics")
    p.add_argument("--remap", nargs="+", metavar="FROM:=TO",
                   help="publish a topic under another name")
    p.add_argument("--clock", action="store_true", help="publish /clock from bag time")
    p.add_argument("--check-fbl", action="store_true",
                   help="regression-test fbl_controller against the recorded references")
    p.add_argument("--lockstep", action="store_true",
                   help="with --check-fbl: the bag was recorded in lockstep")
    p.add_argument("--tolerance", type=finite_number(0.0), metavar="RAD_S",
                   help="with --check-fbl: largest accepted difference (default 1e-6)")


def check_options(options: argparse.Namespace) -> None:
    """Options that do nothing in the chosen mode are refused, not ignored."""
    playing = {"--rate": options.rate is not None, "--start-offset":
               options.start_offset is not None, "--loop": options.loop,
               "--topics": options.topics is not None, "--remap": options.remap is not None,
               "--clock": options.clock}
    checking = {"--lockstep": options.lockstep, "--tolerance": options.tolerance is not None}
    given = [k for k, v in (playing if options.check_fbl else checking).items() if v]
    if given:
        where = "with --check-fbl" if options.check_fbl else "without --check-fbl"
        raise BagError(f"{', '.join(given)} {'has' if len(given) == 1 else 'have'} no effect "
                       f"{where}")


def run(options: argparse.Namespace, ros_args: list[str] | None = None) -> int:
    check_options(options)
    if options.check_fbl:
        tolerance = 1e-6 if options.tolerance is None else options.tolerance
        result = check_fbl(options.bag, options.lockstep)
        verdict = "PASS" if result.passed(tolerance) else "FAIL"
        print(f"{verdict}: {result.compared} wheel_speed_ref samples compared, "
              f"{result.missing} not reproduced, largest difference "
              f"{result.max_error:.3g} rad/s (tolerance {tolerance:g})")
        return 0 if verdict == "PASS" else 1
    rate = 1.0 if options.rate is None else options.rate
    offset = options.start_offset or 0.0
    rclpy.init(args=ros_args, signal_handler_options=SignalHandlerOptions.NO)
    player = None
    try:
        player = Player(options.bag, options.topics, parse_remaps(options.remap or []),
                        options.clock)
        player.check_start_offset(offset)
        span = (player.end_ns - player.start_ns) * 1e-9 - offset
        player.get_logger().info(f"replaying {span:.6g} s of {options.bag} at x{rate:g}: "
                                 f"{span / rate:.6g} s{' per pass' if options.loop else ''}")
        executor = EventsExecutor()
        executor.add_node(player)
        with StopRequest() as stop:
            player.play(executor, rate, offset, options.loop, lambda: stop.signal is not None)
        print(f"replayed {player.published} messages from {options.bag}")
        return 0
    finally:
        if player is not None:
            player.destroy_node()
        rclpy.try_shutdown()


def main(args: list[str] | None = None) -> int:
    argv = list(sys.argv if args is None else args)
    prog = argv[0] if argv and argv[0].startswith("wmr ") else "replay"
    p = OneLineParser(prog=prog, description=__doc__.splitlines()[0])
    add_arguments(p)
    options = p.parse_args(remove_ros_args(argv)[1:])
    try:
        return run(options, argv)
    except BagError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
