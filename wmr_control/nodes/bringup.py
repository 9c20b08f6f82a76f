"""``wmr bringup``: the four nodes in one process (one executor), plus a monitor that turns the
messages it receives into the run's time series and metrics.

Keys are those of ``wmr simulate`` (``chassis.mass``, ``fbl.k_l``, ``pid.kp``,
``lemniscate.size``, ``initial.x``, ``sim.physics_dt``) and go to the nodes that own them, so a
lockstep bringup and a batch run of the same keys compute the same thing.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import rclpy
from geometry_msgs.msg import Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState

from ..controllers import CONTROLLERS
from ..loop import loop_config
from ..params import RobotParams
from ..paths import PATHS, make_path
from ..series import SIGNAL_TOPICS, SeriesBuilder
from .carrot import Carrot
from .common import DATA_QOS, StopRequest
from .fbl_controller import FblController
from .pid_controller import PidController
from .record import Recorder
from .sim_plant import SimPlant

DRAIN_S = 0.3  # wall seconds to let the last messages reach the monitor


def node_overrides(trajectory: str, values: Mapping[str, Any], lockstep: bool,
                   sim_clock: bool, real_time_factor: float = 1.0,
                   controller: str = "fbl") -> dict[str, list[Parameter]]:
    """Parameter overrides per node name from ``wmr simulate`` keys (validated first).

    Only what the keys name is overridden (plus the mode flags and the start pose on the
    path), so a ``--params-file`` given as ROS arguments keeps the rest.
    """
    config = loop_config(values)  # raises ParameterError for a bad key or value
    path = make_path(trajectory, {k: v for k, v in values.items() if k.startswith(trajectory)})
    robot = {k: v for k, v in values.items() if k.split(".", 1)[0] in RobotParams.GROUPS}
    start = config.initial.resolve(path)
    rates: dict[str, Any] = {}
    if "sim.physics_dt" in values:
        rates["physics_rate"] = 1.0 / config.sim.physics_dt
    if "pid.period" in values:
        rates["publish_rate"] = 1.0 / config.pid.period
    per_node: dict[str, dict[str, Any]] = {
        "sim_plant": {**robot, **rates, "initial.x": start.x, "initial.y": start.y,
                      "initial.theta": start.theta, "lockstep": lockstep,
                      "publish_clock": sim_clock or lockstep,
                      "real_time_factor": real_time_factor},
        "carrot": {"trajectory": trajectory, "lockstep": lockstep,
                   **({"rate": rates["publish_rate"]} if "publish_rate" in rates else {}),
                   **{k: v for k, v in values.items() if k.split(".", 1)[0] in PATHS}},
        "fbl_controller": {**robot, "lockstep": lockstep, "controller": controller,
                           **{k.split(".", 1)[1]: v for k, v in values.items()
                              if k.startswith("fbl.")},
                           **{k: v for k, v in values.items()
                              if k.split(".", 1)[0] in CONTROLLERS and not k.startswith("fbl.")}},
        "pid_controller": {**robot, "lockstep": lockstep,
                           **{k.split(".", 1)[1]: v for k, v in values.items()
                              if k.startswith("pid.")}},
    }
    if sim_clock or lockstep:
        for name in ("carrot", "fbl_controller", "pid_controller"):
            per_node[name]["use_sim_time"] = True
    return {name: [Parameter(k, value=_ros_value(v)) for k, v in params.items()]
            for name, params in per_node.items()}


def _ros_value(v: Any) -> Any:
    return float(v) if isinstance(v, int) and not isinstance(v, bool) else v


class Monitor(Node):
    """Subscribes to the graph's signals and keeps them for the run's time series."""

    def __init__(self, robot: RobotParams, **kwargs) -> None:
        super().__init__("wmr_monitor", **kwargs)
        self.builder = SeriesBuilder()
        self.recording = True
        to_amps = 1.0 / (robot.motor.gear_ratio * robot.motor.torque_constant)

        types = {"odom": Odometry, "carrot": Odometry, "tracking_error": Vector3Stamped}
        for topic in SIGNAL_TOPICS:
            self.create_subscription(types.get(topic, JointState), topic,
                                     self._recorder_for(topic, to_amps), DATA_QOS)

    def _recorder_for(self, topic: str, to_amps: float) -> Callable[[Any], None]:
        def record(msg: Any) -> None:
            if self.recording:
                self.builder.add_message(topic, msg, to_amps)

        return record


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
                controller: str = "fbl") -> BringupResult:
    """Run the graph in this process until ``duration`` seconds of its time have passed.

    ``real_time_factor`` makes ``sim_plant`` own ``/clock`` at that speed (not lockstep);
    without it and without lockstep the graph runs on the wall clock. ``args`` are ROS
    arguments (e.g. ``["--ros-args", "--params-file", "f.yaml"]``). ``record`` holds the
    :class:`Recorder` arguments (``output``, ``storage``, ``overwrite``, ``custom_data``) to
    record the run. Time starts only once every node (and the recorder) is connected.
    """
    values = dict(values or {})
    sim_clock = real_time_factor is not None
    overrides = node_overrides(trajectory, values, lockstep, sim_clock, real_time_factor or 1.0,
                               controller)
    robot = loop_config(values).robot
    context = rclpy.Context()
    # No rclpy signal handlers: a stop request (Ctrl-C, SIGTERM, SIGHUP) is a flag checked
    # between spin slices, from the first node on, and the context stays valid for the last
    # 0 V command.
    with StopRequest() as stop:
        rclpy.init(args=args, context=context, signal_handler_options=SignalHandlerOptions.NO)
        return _run(context, stop, trajectory, duration, values, overrides, robot, lockstep,
                    sim_clock, namespace, progress, record)


def _run(context: Any, stop: StopRequest, trajectory: str, duration: float,
         values: Mapping[str, Any], overrides: Mapping[str, list[Parameter]],
         robot: RobotParams, lockstep: bool, sim_clock: bool, namespace: str,
         progress: Callable[[float], None] | None,
         record: Mapping[str, Any] | None) -> BringupResult:
    nodes: list[Node] = []
    try:
        kw = {"context": context, "namespace": namespace}
        plant = SimPlant(held=True, parameter_overrides=overrides["sim_plant"], **kw)
        nodes.append(plant)
        nodes.append(Carrot(parameter_overrides=overrides["carrot"], **kw))
        nodes.append(FblController(parameter_overrides=overrides["fbl_controller"], **kw))
        pid = PidController(parameter_overrides=overrides["pid_controller"], **kw)
        nodes.append(pid)
        monitor = Monitor(robot, **kw)  # keys rows by message stamps: needs no /clock
        nodes.append(monitor)
        simulated = lockstep or sim_clock
        if record is not None:
            nodes.append(Recorder(**record, parameter_overrides=[
                Parameter("use_sim_time", value=simulated)], **kw))
        executor = EventsExecutor(context=context)
        for node in nodes:
            executor.add_node(node)
        _wait_until_connected(executor, plant, simulated, lockstep, record is not None, stop)
        start = time.monotonic()
        try:
            if stop.signal is None:
                plant.release()
                _spin(executor, context, plant, duration, simulated, stop, progress)
        finally:
            wall = time.monotonic() - start
            plant.hold()
            drain_end = time.monotonic() + DRAIN_S
            while context.ok() and time.monotonic() < drain_end:
                executor.spin_once(timeout_sec=0.02)
            monitor.recording = False
            pid.shutdown()  # 0 V to the motors
            executor.spin_once(timeout_sec=0.02)
            executor.shutdown()
        series = monitor.builder.series()
        if not (lockstep or sim_clock) and len(series["t"]):
            series["t"] = series["t"] - series["t"][0]  # wall-clock stamps: time since start
        keep = series["t"] <= duration + 1e-9
        return BringupResult({k: v[keep] for k, v in series.items()}, wall, plant.sim_time,
                             stop.signal is not None)
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)


CONNECT_TIMEOUT_S = 15.0


def _wait_until_connected(executor: Any, plant: SimPlant, simulated: bool, lockstep: bool,
                          recording: bool, stop: StopRequest) -> None:
    """Spin until every topic of the graph has its publisher and all its subscribers (or a
    stop request)."""
    extra = 1 if recording else 0
    expected = {"odom": 2, "joint_states": 2, "carrot": 2, "wheel_speed_ref": 2,
                "motor_voltage": 2, "tracking_error": 1}
    topics = {plant.resolve_topic_name(t): n + extra for t, n in expected.items()}
    if simulated:  # the time sources of the three followers, and the lockstep carrot
        topics["/clock"] = 3 + (1 if lockstep else 0) + extra

    def connected() -> bool:
        return all(plant.count_publishers(t) >= 1 and plant.count_subscribers(t) >= n
                   for t, n in topics.items())

    end = time.monotonic() + CONNECT_TIMEOUT_S
    while not connected() and stop.signal is None:
        if time.monotonic() > end:
            missing = [t for t, n in topics.items() if plant.count_subscribers(t) < n
                       or plant.count_publishers(t) < 1]
            raise RuntimeError(f"the graph did not connect in {CONNECT_TIMEOUT_S:g} s "
                               f"({', '.join(missing)})")
        executor.spin_once(timeout_sec=0.02)
    executor.spin_once(timeout_sec=0.05)


def _spin(executor, context, plant: SimPlant, duration: float, simulated: bool,
          stop: StopRequest, progress: Callable[[float], None] | None) -> None:
    """Spin until ``duration`` of graph time (simulated, or wall) has passed, or a stop."""
    start = time.monotonic()
    reported = 0
    while context.ok() and stop.signal is None:
        now = plant.sim_time if simulated else time.monotonic() - start
        if now >= duration - 1e-9:  # the state at `duration` is out; its answer drains after
            return
        if progress is not None and now >= (reported + 1) * duration / 10:
            reported += 1
            progress(reported / 10)
        executor.spin_once(timeout_sec=0.05)
