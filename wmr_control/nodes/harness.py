"""The graph in one process, for ``wmr bringup``: the four nodes (one executor), plus a monitor
that turns the messages it receives into the run's time series; and the simulated diff-drive
base (sim_plant, pid_controller, diff_drive) driven on cmd_vel. With a live view
(``--foxglove``) the Foxglove bridge and the markers run beside the graph, on an executor and a
thread of their own, so the control loop never waits for them.

Keys are those of ``wmr simulate`` (``chassis.mass``, ``fbl.k_l``, ``pid.kp``,
``lemniscate.size``, ``initial.x``, ``sim.physics_dt``) and go to the nodes that own them, so a
lockstep bringup and a batch run of the same keys compute the same thing.
"""

from __future__ import annotations

import functools
import math
import threading
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np
import rclpy
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.experimental import EventsExecutor
from rclpy.lifecycle import TransitionCallbackReturn
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState

from wmr_control.analysis.series import SIGNAL_TOPICS, SeriesBuilder
from wmr_control.base.spec import ParameterError
from wmr_control.base.stop import StopRequest
from wmr_control.base.wheels import LEFT_JOINT, RIGHT_JOINT
from wmr_control.control.pid import check_lockstep_period
from wmr_control.graph.launch_plan import clock_topic, feedback_remappings
from wmr_control.graph.routing import BASE_ROUTES, GRAPH_ROUTES, Route, known_patterns, route_keys
from wmr_control.graph.validation import wheel_values
from wmr_control.model.plant import yaw_from_quaternion
from wmr_control.model.robot import RobotParams
from wmr_control.nodes.carrot import Carrot, ManagedCarrot
from wmr_control.nodes.diff_drive import DiffDrive, ManagedDiffDrive
from wmr_control.nodes.fbl_controller import FblController, ManagedFblController
from wmr_control.nodes.foxglove_bridge import FoxgloveBridge
from wmr_control.nodes.markers import Markers
from wmr_control.nodes.messages import DATA_QOS, light_reader, pose_of, read_message, to_ns
from wmr_control.nodes.pid_controller import ManagedPidController, PidController
from wmr_control.nodes.record import Recorder
from wmr_control.nodes.sim_plant import ManagedSimPlant, SimPlant
from wmr_control.nodes.spin import SPIN_SLICE_S, spin_in_slices
from wmr_control.paths.reference import make_path
from wmr_control.sim import FEEDBACKS
from wmr_control.sim.config import loop_config
from wmr_control.storage.bag import BagError
from wmr_control.storage.live_view import DEFAULT_PORT, LOCALHOST

N = TypeVar("N", bound=Node)
MONITOR_DRAIN_S = 0.3  # wall seconds to let the last messages reach the monitor


def node_overrides(trajectory: str, values: Mapping[str, Any], lockstep: bool,
                   sim_clock: bool, real_time_factor: float = 1.0,
                   controller: str = "fbl", feedback: str = "truth", surface: str = ""
                   ) -> dict[str, list[Parameter]]:
    """Parameter overrides per node name from ``wmr simulate`` keys (validated first).

    Only what the keys name is overridden (plus the mode flags, the start pose on the path,
    for ``feedback`` ``wheel_odom`` sim_plant's wheel odometry, and sim_plant's ``surface``
    where one is given), so a ``--params-file`` given as ROS arguments keeps the rest.
    """
    config = loop_config(values)  # raises ParameterError for a bad key or value
    path = make_path(trajectory, route_keys(values, {"path": Route(kept=(trajectory,))})["path"])
    routed = route_keys(values, GRAPH_ROUTES)  # what each node declares of the keys
    start = config.initial.resolve(path)
    rates: dict[str, Any] = {}
    if "sim.physics_dt" in values:
        rates["physics_rate"] = 1.0 / config.sim.physics_dt
    if "pid.period" in values:
        rates["publish_rate"] = 1.0 / config.pid.period
    per_node: dict[str, dict[str, Any]] = {
        "sim_plant": {**routed["sim_plant"], **rates, "initial.x": start.x,
                      "initial.y": start.y, "initial.theta": start.theta, "lockstep": lockstep,
                      "publish_clock": sim_clock or lockstep,
                      "real_time_factor": real_time_factor,
                      **({"publish_wheel_odom": True} if feedback == "wheel_odom" else {}),
                      **({"surface": surface} if surface else {})},
        "carrot": {"trajectory": trajectory, "lockstep": lockstep, **routed["carrot"],
                   **({"rate": rates["publish_rate"]} if "publish_rate" in rates else {})},
        "fbl_controller": {**routed["fbl_controller"], "lockstep": lockstep,
                           "controller": controller},
        "pid_controller": {**routed["pid_controller"], "lockstep": lockstep},
    }
    return _as_parameters(per_node, sim_clock or lockstep)


def with_remappings(kwargs: Mapping[str, Any], remappings: tuple[tuple[str, str], ...]
                    ) -> dict[str, Any]:
    """Node arguments ``kwargs`` with ``remappings`` (from, to) added to their ROS
    arguments."""
    if not remappings:
        return dict(kwargs)
    args = list(kwargs.get("cli_args") or ["--ros-args"])
    for old, new in remappings:
        args += ["-r", f"{old}:={new}"]
    return {**kwargs, "cli_args": args}


def clock_remap(namespace: str, simulated: bool) -> dict[str, Any]:
    """Node arguments that keep a namespaced graph's simulated time its own: ``/clock`` is a
    global topic, so two graphs in one domain (two robots) would each follow both plants'
    clocks; in a namespace it becomes ``/<namespace>/clock`` for all of the graph's nodes."""
    clock = clock_topic(namespace, simulated)
    return {"cli_args": ["--ros-args", "-r", f"/clock:={clock}"]} if clock else {}


def _as_parameters(per_node: Mapping[str, dict[str, Any]], simulated: bool
                   ) -> dict[str, list[Parameter]]:
    """Each node's values as ROS parameters (integers as doubles: a double parameter takes
    them so, an integer one, a count or a seed, takes a whole double as its integer); on
    simulated time every node but the plant follows ``/clock``."""
    def ros_value(v: Any) -> Any:
        return float(v) if isinstance(v, int) and not isinstance(v, bool) else v

    return {name: [Parameter(k, value=ros_value(v)) for k, v in params.items()]
            + ([Parameter("use_sim_time", value=True)] if simulated and name != "sim_plant"
               else []) for name, params in per_node.items()}


class Monitor(Node):
    """Subscribes to the graph's signals and keeps them for the run's time series.

    It takes the serialized messages and reads the few fields the series needs from them
    (``cdr``, the layout of each topic kept): a full rclpy message per sample was most of the
    monitor's cost. Each message is the sample ``SeriesBuilder.add_message`` makes of it
    (:func:`monitor_sample`)."""

    def __init__(self, robot: RobotParams, **kwargs) -> None:
        super().__init__("wmr_monitor", **kwargs)
        self.builder = SeriesBuilder()
        self.recording = True
        to_amps = 1.0 / (robot.motor.gear_ratio * robot.motor.torque_constant)

        types = {"odom": Odometry, "carrot": Odometry, "tracking_error": Vector3Stamped}
        for topic in SIGNAL_TOPICS:
            msg_type = types.get(topic, JointState)
            self.create_subscription(msg_type, topic,
                                     self._recorder_for(topic, msg_type, to_amps), DATA_QOS,
                                     raw=True)

    def _recorder_for(self, topic: str, msg_type: type, to_amps: float
                      ) -> Callable[[bytes], None]:
        read = light_reader(msg_type)
        sample = monitor_sample(topic, to_amps)
        add = self.builder.add
        kept: list[Any] = [None, None]  # the reader's layout, its numbers' sampler (or None)

        def record(data: bytes) -> None:
            if not self.recording:
                return
            numbers = read.numbers(data)  # a message of the topic's kept layout: no view
            if numbers is not None:
                if kept[0] is not read.layout:
                    kept[:] = read.layout, numbers_sample(topic, to_amps, read.layout.fixed)
                if kept[1] is not None:
                    part = kept[1](numbers)
                    if part is not None:
                        add(part[0], numbers[0] + numbers[1] * 1e-9, part[1])
                    return
            msg = read_message(data, msg_type, rclpy_stamp=False, read=read)
            if msg is None:  # bytes that are no such message are no sample
                return
            part = sample(msg)
            if part is not None:
                stamp = msg.header.stamp
                add(part[0], stamp.sec + stamp.nanosec * 1e-9, part[1])

        return record


def monitor_sample(topic: str, to_amps: float
                   ) -> Callable[[Any], tuple[str, tuple[float, ...]] | None]:
    """What ``SeriesBuilder.add_message`` samples of a message on ``topic`` (one of
    ``SIGNAL_TOPICS``): its part of the series and the values, or None (no sample: the wheels
    not both there, a value not finite); the same values (``analysis.series``' rules; tested
    equal), the wheels' checked on their usual case first (``validation.wheel_values``)."""
    if topic == "odom":
        def pose(msg: Any) -> tuple[str, tuple[float, ...]]:
            p, q = msg.pose.pose.position, msg.pose.pose.orientation
            return "pose", (p.x, p.y, yaw_from_quaternion(q.x, q.y, q.z, q.w))
        return pose
    if topic == "carrot":
        def carrot(msg: Any) -> tuple[str, tuple[float, ...]]:
            p, v = msg.pose.pose.position, msg.twist.twist.linear
            return "carrot", (p.x, p.y, v.x, v.y)
        return carrot
    if topic == "tracking_error":
        def errors(msg: Any) -> tuple[str, tuple[float, ...]]:
            flags = int(round(msg.vector.z))
            return "errors", (msg.vector.x, msg.vector.y, float(flags & 1),
                              float(flags >> 1 & 1))
        return errors
    if topic in ("wheel_speed_ref", "motor_voltage"):
        part, field = (("refs", "velocity") if topic == "wheel_speed_ref"
                       else ("voltage", "effort"))

        def wheels(msg: Any) -> tuple[str, tuple[float, ...]] | None:
            values, problem = wheel_values(msg.name, getattr(msg, field), field)
            return None if problem is not None else (part, values)
        return wheels
    if topic == "joint_states":
        def joints(msg: Any) -> tuple[str, tuple[float, ...]] | None:
            speeds, problem = wheel_values(msg.name, msg.velocity, "velocity")
            if problem is not None:
                return None
            torque, problem = wheel_values(msg.name, msg.effort, "effort")
            if problem is not None:
                return None
            return "wheels", (*speeds, torque[0] * to_amps, torque[1] * to_amps)
        return joints
    raise ValueError(f"{topic!r} is not one of the series' topics")


def numbers_sample(topic: str, to_amps: float, fixed: tuple[tuple, tuple]
                   ) -> Callable[[tuple], tuple[str, tuple[float, ...]] | None] | None:
    """:func:`monitor_sample` on the numbers of a message (``cdr.Reader.numbers``) whose
    layout fixes ``fixed`` (its strings and sequence lengths): the same sample, for the
    layouts the graph publishes; None for any other layout (its views are sampled)."""
    if topic == "odom":  # (sec, nanosec, position x y z, orientation x y z w, twist ...)
        return lambda n: ("pose", (n[2], n[3], yaw_from_quaternion(n[5], n[6], n[7], n[8])))
    if topic == "carrot":
        return lambda n: ("carrot", (n[2], n[3], n[9], n[10]))
    if topic == "tracking_error":  # (sec, nanosec, x, y, z)
        def errors(n: tuple) -> tuple[str, tuple[float, ...]]:
            flags = int(round(n[4]))
            return "errors", (n[2], n[3], float(flags & 1), float(flags >> 1 & 1))
        return errors
    (_, names), counts = fixed  # (sec, nanosec, *position, *velocity, *effort)
    if names not in ((LEFT_JOINT, RIGHT_JOINT), (RIGHT_JOINT, LEFT_JOINT)):
        return None
    left_first = names[0] == LEFT_JOINT
    starts = (2, 2 + counts[0], 2 + counts[0] + counts[1])  # position, velocity, effort
    isfinite = math.isfinite

    def pair(n: tuple, field: int) -> tuple[float, float] | None:
        """(right, left) of a field, as wheel_pair gives them; None where it finds a
        problem (with two names and two values: one not finite)."""
        i = starts[field]
        first, second = n[i], n[i + 1]
        right, left = (second, first) if left_first else (first, second)
        return (right, left) if isfinite(right) and isfinite(left) else None

    if topic in ("wheel_speed_ref", "motor_voltage"):
        part, field = ("refs", 1) if topic == "wheel_speed_ref" else ("voltage", 2)
        if counts[field] != 2:
            return None

        def wheels(n: tuple) -> tuple[str, tuple[float, ...]] | None:
            values = pair(n, field)
            return None if values is None else (part, values)
        return wheels
    if topic == "joint_states" and counts[1] == counts[2] == 2:
        def joints(n: tuple) -> tuple[str, tuple[float, ...]] | None:
            speeds, torque = pair(n, 1), pair(n, 2)
            if speeds is None or torque is None:
                return None
            return "wheels", (*speeds, torque[0] * to_amps, torque[1] * to_amps)
        return joints
    return None


@dataclass(frozen=True)
class LiveOptions:
    """The live view of a graph in this process (``wmr bringup --foxglove``): where it serves,
    and ``ready(bridge)``, called once the graph is connected and before its time starts (the
    command prints the URL; a test connects its clients there)."""

    port: int = DEFAULT_PORT
    address: str = LOCALHOST
    ready: Callable[[FoxgloveBridge], None] | None = None


#: What the live view's two nodes subscribe to before time starts (relative names): the
#: markers node's inputs, and the bridge's latched robot model (its data topics it takes once
#: a client asks for them, and advertises within a discovery period).
LIVE_SUBSCRIBERS = {"odom": 1, "carrot": 1, "tracking_error": 1, "robot_description": 1}
BASE_LIVE_SUBSCRIBERS = {"odom": 1, "robot_description": 1}


def add_live_view(graph: InProcessGraph, live: LiveOptions, values: Mapping[str, Any],
                  subscribers: Mapping[str, int]) -> FoxgloveBridge:
    """The Foxglove bridge and the markers beside ``graph`` (the robot's ``chassis.*`` from
    ``values`` for the footprint), on the graph's time: :meth:`InProcessGraph.connect` waits
    for their ``subscribers`` too, then calls ``live.ready``."""
    sim_time = [Parameter("use_sim_time", value=True)] if graph.simulated else []
    kw = graph.node_kwargs
    bridge = graph.add_beside(FoxgloveBridge(parameter_overrides=[
        Parameter("port", value=live.port), Parameter("address", value=live.address),
        *sim_time], **kw))
    chassis = route_keys(values, {"markers": Route(kept=("chassis",))})["markers"]
    graph.add_beside(Markers(parameter_overrides=[
        *_as_parameters({"markers": chassis}, False)["markers"], *sim_time], **kw))
    graph.extra_subscribers = dict(subscribers)
    if live.ready is not None:
        graph.connected.append(lambda: live.ready(bridge))
    return bridge


@dataclass
class BringupResult:
    series: dict[str, np.ndarray]
    wall_time: float
    sim_time: float
    interrupted: bool = False  # stopped by Ctrl-C / SIGTERM before the end


def run_bringup(trajectory: str, duration: float, values: Mapping[str, Any] | None = None,
                lockstep: bool = True, real_time_factor: float | None = None,
                namespace: str = "", args: list[str] | None = None,
                progress: Callable[[float], None] | None = None,
                record: Mapping[str, Any] | None = None,
                controller: str = "fbl", live: LiveOptions | None = None,
                managed: bool = False, feedback: str = "truth",
                surface: str = "") -> BringupResult:
    """Run the graph in this process until ``duration`` seconds of its time have passed.

    ``real_time_factor`` makes ``sim_plant`` own ``/clock`` at that speed (not lockstep);
    without it and without lockstep the graph runs on the wall clock. ``args`` are ROS
    arguments (e.g. ``["--ros-args", "--params-file", "f.yaml"]``). ``record`` holds the
    :class:`Recorder` arguments (``output``, ``storage``, ``overwrite``, ``custom_data``) to
    record the run; ``live`` serves it to Foxglove. Time starts only once every node (and the
    recorder, the live view) is connected. ``managed``: the nodes' lifecycle variants, brought
    up (configured, then activated) as Nav2's lifecycle manager does. ``feedback``: the
    pose carrot and fbl_controller take (``sim.FEEDBACKS``: ``truth``, sim_plant's ``odom``;
    ``wheel_odom``, sim_plant's wheel odometry, closes the loop on it; the monitor, the
    recorder and the live view keep the truth on ``odom``). ``surface``: sim_plant's friction
    patches (``model.contact.parse_surface``'s syntax).
    """
    if feedback not in FEEDBACKS:
        raise ValueError(f"feedback must be one of {', '.join(FEEDBACKS)}, got {feedback!r}")
    values = dict(values or {})
    sim_clock = real_time_factor is not None
    overrides = node_overrides(trajectory, values, lockstep, sim_clock, real_time_factor or 1.0,
                               controller, feedback, surface)
    robot = loop_config(values).robot
    simulated = lockstep or sim_clock
    with InProcessGraph(args, namespace, simulated) as graph:
        kw = graph.node_kwargs
        # the view first: a port it cannot take ends the run before any node has started
        if live is not None:
            add_live_view(graph, live, values, LIVE_SUBSCRIBERS)
        nodes = [graph.add(cls(parameter_overrides=overrides[name], **with_remappings(
            kw, feedback_remappings(name, feedback)))) for name, cls in (
            ("sim_plant", _variant(SimPlant, managed, held=True)),
            ("carrot", _variant(Carrot, managed)),
            ("fbl_controller", _variant(FblController, managed)),
            ("pid_controller", _variant(PidController, managed)))]
        plant, pid = nodes[0], nodes[3]
        if managed:
            bring_up(nodes)
        if lockstep:
            check_lockstep_period(pid.get_parameter("period").value,
                                  plant.get_parameter("publish_rate").value)
        monitor = graph.add(Monitor(robot, **kw))  # keys rows by message stamps: no /clock
        recorder = None
        if record is not None:
            recorder = graph.add(Recorder(**record, parameter_overrides=[
                Parameter("use_sim_time", value=simulated)], **kw))
        extra = 1 if record is not None else 0
        expected = {"odom": 2, "joint_states": 2, "carrot": 2, "wheel_speed_ref": 2,
                    "motor_voltage": 2, "tracking_error": 1}
        if feedback != "truth":  # the truth to the monitor, the pose to carrot and fbl
            expected.update({"odom": 1, feedback: 2})
        topics = {t: n + extra for t, n in expected.items()}
        if simulated:  # the time sources of the three followers, and the lockstep carrot
            topics["/clock"] = 3 + (1 if lockstep else 0) + extra + (2 if live else 0)
        graph.connect(plant, topics, "graph")

        def stop_recording() -> None:
            monitor.recording = False

        with graph.running(plant, pid, drain_s=MONITOR_DRAIN_S, drained=stop_recording):
            if graph.stop.signal is None:
                plant.release()
                _spin(graph.executor, graph.context, plant, duration, simulated, graph.stop,
                      progress)
        if recorder is not None and recorder.failure is not None:
            raise BagError(recorder.failure)  # a full disk stopped the run: one line, exit 2
        series = monitor.builder.series()
        if not simulated and len(series["t"]):
            series["t"] = series["t"] - series["t"][0]  # wall-clock stamps: time since start
        keep = series["t"] <= duration + 1e-9
        return BringupResult({k: v[keep] for k, v in series.items()}, graph.wall,
                             plant.sim_time, graph.stop.signal is not None)


CONNECT_TIMEOUT_S = 15.0
LOOPBACK_MAP_FRAME = "map"  # REP-105's fixed frame, RViz's and Nav2's default


MANAGED: dict[type[Node], type[Node]] = {
    SimPlant: ManagedSimPlant, Carrot: ManagedCarrot, FblController: ManagedFblController,
    PidController: ManagedPidController, DiffDrive: ManagedDiffDrive}


def _variant(plain: type[Node], managed_variant: bool, **fixed: Any) -> Callable[..., Node]:
    """The node class (its managed variant with ``managed_variant``), with ``fixed`` keyword
    arguments."""
    cls = MANAGED[plain] if managed_variant else plain
    return functools.partial(cls, **fixed) if fixed else cls


def bring_up(nodes: list[Node]) -> None:
    """Configure every managed node, then activate every one (Nav2's lifecycle manager's
    order); a failed transition is a ParameterError naming the node (its log says why)."""
    for transition in ("configure", "activate"):
        for node in nodes:
            if getattr(node, f"trigger_{transition}")() != TransitionCallbackReturn.SUCCESS:
                raise ParameterError(f"{node.get_name()}: {transition} failed (its log says "
                                     "why)")


class InProcessGraph:
    """Nodes on one events executor in this process, in a context of their own and with no
    rclpy signal handlers: a stop request (Ctrl-C, SIGTERM, SIGHUP) is a flag checked between
    spin slices, from the first node on, and the context stays valid for the last 0 V command.
    ``wmr bringup`` and its base mode both run through it: :meth:`connect` (every topic has its
    publisher and subscribers), :meth:`running` (then the plant held, the last messages
    drained, 0 V, the executor shut down), and the nodes destroyed at the end."""

    def __init__(self, args: list[str] | None, namespace: str, simulated: bool) -> None:
        self.args, self.namespace, self.simulated = args, namespace, simulated
        self.context = rclpy.Context()
        self.stop = StopRequest()
        self.nodes: list[Node] = []
        self.beside: list[Node] = []  # the nodes that only watch (the live view)
        self.executor: Any = None
        self._watchers: Watchers | None = None
        self.extra_subscribers: dict[str, int] = {}  # the watchers' own, added in connect
        self.connected: list[Callable[[], None]] = []  # called once connect has waited
        self.wall = 0.0  # wall seconds the graph ran (from the plant's release)

    def __enter__(self) -> InProcessGraph:
        self.stop.__enter__()
        try:
            rclpy.init(args=self.args, context=self.context,
                       signal_handler_options=SignalHandlerOptions.NO)
        except BaseException:
            self.stop.__exit__()
            raise
        return self

    def __exit__(self, *exc: Any) -> None:
        try:
            self._stop_watchers()
            for node in self.nodes:
                node.destroy_node()
            rclpy.try_shutdown(context=self.context)
        finally:
            self.stop.__exit__()

    @property
    def node_kwargs(self) -> dict[str, Any]:
        """What every node of the graph is built with: the context, namespace, clock remap."""
        return {"context": self.context, "namespace": self.namespace,
                **clock_remap(self.namespace, self.simulated)}

    def add(self, node: N) -> N:
        self.nodes.append(node)
        return node

    def add_beside(self, node: N) -> N:
        """A node that only watches the graph: spun on its own executor and thread."""
        self.beside.append(self.add(node))
        return node

    def _stop_watchers(self) -> None:
        if self._watchers is not None:
            self._watchers.stop()
            self._watchers = None

    def connect(self, plant: Node, topics: Mapping[str, int], what: str) -> None:
        """Put the nodes on the executor and spin until each of ``topics`` (relative names)
        has a publisher and that many subscribers (or a stop request)."""
        self.executor = EventsExecutor(context=self.context)
        for node in self.nodes:
            if node not in self.beside:
                self.executor.add_node(node)
        if self.beside:
            self._watchers = Watchers(self.context, self.beside)
        topics = {t: topics.get(t, 0) + self.extra_subscribers.get(t, 0)
                  for t in {*topics, *self.extra_subscribers}}
        wanted = {plant.resolve_topic_name(t): n for t, n in topics.items()}

        def missing() -> list[str]:
            return [t for t, n in wanted.items()
                    if plant.count_publishers(t) < 1 or plant.count_subscribers(t) < n]

        end = time.monotonic() + CONNECT_TIMEOUT_S
        while missing() and self.stop.signal is None:
            if time.monotonic() > end:
                raise RuntimeError(f"the {what} did not connect in {CONNECT_TIMEOUT_S:g} s "
                                   f"({', '.join(missing())})")
            self.executor.spin_once(timeout_sec=0.02)
        self.executor.spin_once(timeout_sec=SPIN_SLICE_S)
        for call in self.connected:
            call()

    @contextmanager
    def running(self, plant: SimPlant, pid: PidController, drain_s: float = 0.0,
                drained: Callable[[], None] | None = None) -> Iterator[None]:
        """The graph's run (the caller releases the plant and spins); after it, whatever
        ended it: the plant held, ``drain_s`` wall seconds for the last messages, then
        ``drained()``, 0 V to the motors, the executor shut down."""
        start = time.monotonic()
        try:
            yield
        finally:
            self.wall = time.monotonic() - start
            plant.hold()
            drain_end = time.monotonic() + drain_s
            while drain_s and self.context.ok() and time.monotonic() < drain_end:
                self.executor.spin_once(timeout_sec=0.02)
            if drained is not None:
                drained()
            pid.shutdown()  # 0 V to the motors
            self.executor.spin_once(timeout_sec=0.02)
            self.executor.shutdown()
            self._stop_watchers()


class Watchers:
    """Nodes spun beside the graph (an events executor on a thread of their own) until
    :meth:`stop`: their callbacks never sit in the control loop's queue."""

    def __init__(self, context: rclpy.Context, nodes: list[Node]) -> None:
        self.context, self.nodes = context, nodes
        self.executor = EventsExecutor(context=context)
        for node in nodes:
            self.executor.add_node(node)
        self._done = threading.Event()
        self.failure: BaseException | None = None
        self._thread = threading.Thread(target=self._spin, name="wmr-watchers", daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        try:
            while not self._done.is_set() and self.context.ok():
                self.executor.spin_once(timeout_sec=SPIN_SLICE_S)
        except Exception as exc:  # a watcher's callback failed: the graph runs on without it
            self.failure = exc
            self.nodes[0].get_logger().error(f"the live view stopped: {exc!r}")

    def stop(self) -> None:
        """End the thread, then let go of the nodes (before they are destroyed)."""
        self._done.set()
        self._thread.join()
        for node in self.nodes:
            self.executor.remove_node(node)
        self.executor.shutdown()


def _spin(executor, context, plant: SimPlant, duration: float | None, simulated: bool,
          stop: StopRequest, progress: Callable[[float], None] | None = None) -> None:
    """Spin until ``duration`` of graph time (simulated, or wall) has passed (None: never), or
    a stop."""
    start = time.monotonic()
    reported = 0
    if duration is None:
        duration, progress = math.inf, None
    if plant.lockstep and math.isfinite(duration):
        # The plant holds time itself at the end; between wall-clock slices (a stop request,
        # progress) the executor runs on in C++ instead of returning after every callback.
        end = plant.hold_at(duration)

        def carry_on() -> bool:
            nonlocal reported
            while (progress is not None and reported < 9  # 100 %: the run's own summary
                   and plant.sim_time >= (reported + 1) * duration / 10):
                reported += 1
                progress(reported / 10)
            return context.ok() and stop.signal is None

        spin_in_slices(executor, plant, end, carry_on)
        return
    while context.ok() and stop.signal is None:
        now = plant.sim_time if simulated else time.monotonic() - start
        if now >= duration - 1e-9:  # the state at `duration` is out; its answer drains after
            return
        if progress is not None and now >= (reported + 1) * duration / 10:
            reported += 1
            progress(reported / 10)
        executor.spin_once(timeout_sec=SPIN_SLICE_S)


# wmr bringup --base ---------------------------------------------------------------------------

BASE_NODES = ("sim_plant", "pid_controller", "diff_drive")


def base_overrides(values: Mapping[str, Any], lockstep: bool, sim_clock: bool,
                   real_time_factor: float = 1.0, loopback: bool = False
                   ) -> dict[str, list[Parameter]]:
    """Parameter overrides per node of the base from ``--set`` keys; ValueError names an
    unknown key (the values are validated by the nodes themselves). ``loopback``: sim_plant
    broadcasts ``map -> odom`` (its ``map_frame``), as ``nav2_loopback_sim``."""
    per_node: dict[str, dict[str, Any]] = {
        "sim_plant": {"lockstep": lockstep, "publish_clock": sim_clock or lockstep,
                      "real_time_factor": real_time_factor,
                      **({"map_frame": LOOPBACK_MAP_FRAME} if loopback else {})},
        "pid_controller": {"lockstep": lockstep}, "diff_drive": {"lockstep": lockstep}}
    known = ", ".join(known_patterns(BASE_ROUTES))
    routed = route_keys(values, BASE_ROUTES, unknown=lambda key: ValueError(
        f"unknown parameter {key!r} for --base (keys: {known})"))
    for node, params in routed.items():
        per_node[node].update(params)
    return _as_parameters(per_node, sim_clock or lockstep)


class PoseMonitor(Node):
    """Keeps the truth (``odom``) and the wheel odometry (``wheel_odom``) by stamp."""

    def __init__(self, **kwargs) -> None:
        super().__init__("wmr_base_monitor", **kwargs)
        self.poses: dict[str, dict[int, tuple[float, float, float]]] = {"odom": {},
                                                                       "wheel_odom": {}}
        for topic in self.poses:
            self.create_subscription(Odometry, topic, self._keeper(topic), DATA_QOS)

    def _keeper(self, topic: str) -> Callable[[Odometry], None]:
        store = self.poses[topic]

        def keep(msg: Odometry) -> None:
            p = pose_of(msg)
            store[to_ns(msg.header.stamp)] = (p.x, p.y, p.theta)

        return keep


@dataclass
class BaseResult:
    truth: np.ndarray  # (n, 3) odom poses at the stamps wheel_odom has too
    wheel_odom: np.ndarray  # (n, 3)
    wall_time: float
    sim_time: float
    interrupted: bool


def run_base(duration: float | None, values: Mapping[str, Any] | None = None,
             lockstep: bool = False, real_time_factor: float | None = None, namespace: str = "",
             args: list[str] | None = None,
             started: Callable[[], None] | None = None,
             live: LiveOptions | None = None, managed: bool = False,
             loopback: bool = False) -> BaseResult:
    """sim_plant + pid_controller + diff_drive in this process until ``duration`` seconds of
    graph time have passed (None: until a stop request), driven on ``cmd_vel`` from outside
    (``managed``: as :func:`run_bringup`'s). ``loopback``: what Nav2's controller server needs
    of a simulator (``nav2_loopback_sim``'s interface, our dynamic plant behind it): ``map ->
    odom`` on /tf_static (an ``initialpose`` in ``map`` moves it), ``odom -> base_link`` on
    /tf, ``/clock`` (simulated time at ``real_time_factor``, default 1) and cmd_vel."""
    if loopback and real_time_factor is None and not lockstep:
        real_time_factor = 1.0
    sim_clock = real_time_factor is not None
    overrides = base_overrides(dict(values or {}), lockstep, sim_clock, real_time_factor or 1.0,
                               loopback)
    simulated = lockstep or sim_clock
    with InProcessGraph(args, namespace, simulated) as graph:
        kw = graph.node_kwargs
        if live is not None:
            add_live_view(graph, live, dict(values or {}), BASE_LIVE_SUBSCRIBERS)
        nodes = [graph.add(cls(parameter_overrides=overrides[name], **kw)) for name, cls in (
            ("sim_plant", _variant(SimPlant, managed, held=True)),
            ("pid_controller", _variant(PidController, managed)),
            ("diff_drive", _variant(DiffDrive, managed)))]
        plant, pid = nodes[0], nodes[1]
        if managed:
            bring_up(nodes)
        if lockstep:
            check_lockstep_period(pid.get_parameter("period").value,
                                  plant.get_parameter("publish_rate").value)
        monitor = graph.add(PoseMonitor(**kw))
        graph.connect(plant, {"joint_states": 2, "motor_voltage": 1, "odom": 1}, "base")
        with graph.running(plant, pid):
            if graph.stop.signal is None:
                plant.release()
                if started is not None:
                    started()
                _spin(graph.executor, graph.context, plant, duration, simulated, graph.stop)
        truth, odom = monitor.poses["odom"], monitor.poses["wheel_odom"]
        common = sorted(set(truth) & set(odom))
        return BaseResult(np.array([truth[k] for k in common]).reshape(-1, 3),
                          np.array([odom[k] for k in common]).reshape(-1, 3), graph.wall,
                          plant.sim_time, graph.stop.signal is not None)
