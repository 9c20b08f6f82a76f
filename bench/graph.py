#!/usr/bin/env python3
"""Benchmark the ROS graph: real-time latency and CPU as four processes, lockstep throughput.

* Real time, four processes (sim_plant, carrot, fbl_controller, pid_controller): latency from
  an ``odom`` stamp to the ``motor_voltage`` it causes (the controllers stamp their output with
  the stamp of the feedback sample that caused it), p50 / p99 / max, deadlines missed (a voltage
  later than one publish period, or a sample never answered), CPU per node. With
  ``--foxglove``, the same measured four times in one run: without a view, with
  ``foxglove_bridge`` serving and no client, with a client subscribed to every topic, and with
  a slow client (subscribed to everything, reading nothing).
* Lockstep throughput, simulated seconds per wall second: the four nodes in one process
  (``wmr bringup --lockstep``) and as four processes, and the rclpy floor of that graph
  measured in the same run (:func:`lockstep_floor`: the same hops, no computation), also like
  for like: every subscriber taking serialized messages as bringup's do (the nodes reading the
  view of the fields they read, the monitor the bytes: the stricter floor). The floor and
  bringup runs alternate ``--repeat`` times (the shared machine's load changes from run to
  run): each run's ratio is printed, then the medians.

Run: .venv/bin/python bench/graph.py [--seconds 20] [--lockstep-seconds 60] [--repeat 3]
[--lockstep-only] [--foxglove]
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import rclpy
from builtin_interfaces.msg import Time
from geometry_msgs.msg import TransformStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from processes import ROOT, cpu_seconds, executable
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage

from wmr_control.analysis.series import SIGNAL_TOPICS
from wmr_control.nodes.harness import LiveOptions, run_bringup
from wmr_control.nodes.messages import DATA_QOS, light, to_ns
from wmr_control.nodes.spin import spin_in_slices

NODES = ("sim_plant", "carrot", "fbl_controller", "pid_controller")
VIEWS = {"none": "no view", "bridge": "foxglove_bridge, no client",
         "client": "foxglove_bridge + a client on every topic",
         "slow": "foxglove_bridge + a slow client (reads nothing)"}




def start_graph(extra: dict[str, list[str]]) -> dict[str, subprocess.Popen]:
    procs = {}
    for name in NODES:
        args = [executable(name), "--ros-args", *extra.get(name, [])]
        procs[name] = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                       text=True, start_new_session=True)
    return procs


def stop_graph(procs: dict[str, subprocess.Popen]) -> None:
    for p in procs.values():
        p.send_signal(signal.SIGINT)
    for name, p in procs.items():
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()
            print(f"warning: {name} did not stop on SIGINT", file=sys.stderr)


def free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


def watch(view: str, url: str) -> subprocess.Popen:
    """A Foxglove client in a process of its own (``bench/live_client.py``: nothing of it in
    this process's measurements), subscribed to every advertised topic: one that reads all
    (``client``), or one that reads nothing after subscribing (``slow``)."""
    proc = subprocess.Popen([sys.executable, str(ROOT / "bench" / "live_client.py"), url,
                             "read" if view == "client" else "slow"],
                            stdout=subprocess.PIPE, text=True, start_new_session=True)
    assert proc.stdout is not None and proc.stdout.readline().strip() == "subscribed"
    return proc


def unwatch(proc: subprocess.Popen) -> int:
    """Stop the client; the messages it received."""
    proc.send_signal(signal.SIGTERM)
    out, _ = proc.communicate(timeout=30)
    return int(out.split()[-1]) if out.split() else 0


def real_time(seconds: float, publish_rate: float, view: str = "none") -> dict[str, float]:
    """One real-time measurement (printed); its p50, p99 [ms] and missed share [%]."""
    procs = start_graph({"sim_plant": ["-p", f"publish_rate:={publish_rate}"]})
    url = None
    if view != "none":
        port = free_port()
        url = f"ws://127.0.0.1:{port}"
        procs["foxglove_bridge"] = subprocess.Popen(
            [executable("foxglove_bridge"), "--ros-args", "-p", f"port:={port}"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("bench_listener", context=context)
    odom_stamps: list[int] = []
    latencies: dict[int, float] = {}
    client = None
    received = 0

    def on_odom(msg: Odometry) -> None:
        odom_stamps.append(to_ns(msg.header.stamp))

    def on_voltage(msg: JointState) -> None:
        stamp = to_ns(msg.header.stamp)
        now = node.get_clock().now().nanoseconds
        latencies.setdefault(stamp, (now - stamp) * 1e-9)

    node.create_subscription(Odometry, "odom", on_odom, DATA_QOS)
    node.create_subscription(JointState, "motor_voltage", on_voltage, DATA_QOS)
    executor = EventsExecutor(context=context)
    executor.add_node(node)
    try:
        warm_end = time.monotonic() + 30.0
        while not latencies and time.monotonic() < warm_end:  # discovery and start-up
            executor.spin_once(timeout_sec=0.1)
        if view in ("client", "slow"):
            client = watch(view, url)
            procs["client"] = client
        time.sleep(1.0)  # let the graph settle before measuring
        odom_stamps.clear()
        latencies.clear()
        cpu0 = {n: cpu_seconds(p.pid) for n, p in procs.items()}
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            executor.spin_once(timeout_sec=0.05)
        wall = time.monotonic() - t0
        cpu = {n: (cpu_seconds(p.pid) - cpu0[n]) / wall for n, p in procs.items()}
    finally:
        if client is not None:
            procs.pop("client")
            received = unwatch(client)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        stop_graph(procs)
    period = 1.0 / publish_rate
    samples = sorted(set(odom_stamps))[:-5]  # the last few may still be in flight
    answered = np.array([latencies[s] for s in samples if s in latencies])
    unanswered = sum(1 for s in samples if s not in latencies)
    late = int(np.sum(answered > period))
    print(f"real time, 4 processes, {publish_rate:g} Hz, {wall:.1f} s, "
          f"{len(samples)} odom samples, {VIEWS[view]}:")
    print(f"  odom stamp -> motor_voltage latency  p50 {np.percentile(answered, 50) * 1e3:.2f} ms"
          f"  p99 {np.percentile(answered, 99) * 1e3:.2f} ms  max {answered.max() * 1e3:.2f} ms")
    print(f"  missed deadlines ({period * 1e3:g} ms): {late} late + {unanswered} unanswered = "
          f"{100 * (late + unanswered) / max(len(samples), 1):.2f} %")
    print("  CPU per node: " + ", ".join(f"{n} {100 * c:.0f} %" for n, c in cpu.items()))
    if view == "client":
        print(f"  the client received {received} messages over its connection (about "
              f"{wall + 1.0:.0f} s)", flush=True)
    return {"p50": float(np.percentile(answered, 50)) * 1e3,
            "p99": float(np.percentile(answered, 99)) * 1e3,
            "missed": 100 * (late + unanswered) / max(len(samples), 1)}


def lockstep_one_process(seconds: float, view: bool = False) -> float:
    """Simulated s per wall s of ``wmr bringup --lockstep``; ``view``: with ``--foxglove``
    and a client subscribed to every topic."""
    clients: list[subprocess.Popen] = []

    def ready(bridge: Any) -> None:
        clients.append(watch("client", bridge.view.url))

    live = LiveOptions(port=0, ready=ready) if view else None
    try:
        result = run_bringup("lemniscate", seconds, lockstep=True, live=live)
    finally:
        for client in clients:
            unwatch(client)
    return result.sim_time / result.wall_time


def lockstep_four_processes(seconds: float) -> float:
    follower = ["-p", "lockstep:=true", "-p", "use_sim_time:=true"]
    procs = start_graph({"sim_plant": ["-p", "lockstep:=true"], "carrot": follower,
                         "fbl_controller": follower, "pid_controller": follower})
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("bench_clock", context=context)
    seen: list[tuple[float, int]] = []
    node.create_subscription(Clock, "/clock",
                             lambda m: seen.append((time.monotonic(), to_ns(m.clock))), 10)
    executor = EventsExecutor(context=context)
    executor.add_node(node)
    try:
        end = time.monotonic() + 30.0 + 10 * seconds
        # measure from 1 s of simulated time on (all four discovered and answering)
        while time.monotonic() < end and (not seen or seen[-1][1] < (seconds + 1) * 1e9):
            executor.spin_once(timeout_sec=0.1)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        stop_graph(procs)
    start = next((w, s) for w, s in seen if s >= 1e9)
    wall, sim = seen[-1][0] - start[0], (seen[-1][1] - start[1]) * 1e-9
    return sim / wall


# The rclpy floor of the lockstep graph -------------------------------------------------------

def _floor_messages() -> dict[str, Any]:
    """One message of each kind the graph sends, filled as the nodes fill them (two wheel
    joints, covariances), built once: the floor does no computation."""
    names = ["wheel_right_joint", "wheel_left_joint"]
    odom = Odometry()
    odom.header.frame_id, odom.child_frame_id = "odom", "base_link"
    odom.pose.covariance = [1e-12] * 36
    odom.twist.covariance = [1e-12] * 36
    carrot = Odometry()
    carrot.header.frame_id, carrot.child_frame_id = "odom", "carrot"
    joints = JointState(name=names, position=[0.0, 0.0], velocity=[0.0, 0.0],
                        effort=[0.0, 0.0])
    ref = JointState(name=names, velocity=[0.0, 0.0])
    volts = JointState(name=names, effort=[0.0, 0.0])
    error = Vector3Stamped()
    error.header.frame_id = "base_link"
    tf = TFMessage(transforms=[TransformStamped()])
    tf.transforms[0].header.frame_id, tf.transforms[0].child_frame_id = "odom", "base_link"
    return {"odom": odom, "carrot": carrot, "joints": joints, "ref": ref, "volts": volts,
            "error": error, "tf": tf, "clock": Clock()}


def lockstep_floor(seconds: float, rate: float = 200.0, raw_monitor: bool = False,
                   raw_nodes: bool = False) -> float:
    """Simulated seconds per wall second of the lockstep graph's hops alone: the same nodes
    (a plant, a carrot, the two controllers and the monitor) in one process on an
    EventsExecutor spun as bringup spins it, the same topics, message types, QoS and /clock
    time sources, each block answering a step as soon as both its inputs of that stamp are in,
    and no computation. ``raw_monitor``: the monitor takes the serialized messages (as
    bringup's does) instead of rclpy messages. ``raw_nodes``: so do the plant, the carrot and
    the controllers, each reading what bringup's read of them (``nodes.messages.light``: the
    view of the fields), as bringup's nodes take their inputs."""
    context = rclpy.Context()
    rclpy.init(context=context)
    m = _floor_messages()
    period_ns = int(round(1e9 / rate))
    sim_time = [Parameter("use_sim_time", value=True)]
    plant = rclpy.create_node("sim_plant", context=context)
    carrot = rclpy.create_node("carrot", context=context, parameter_overrides=sim_time)
    fbl = rclpy.create_node("fbl_controller", context=context, parameter_overrides=sim_time)
    pid = rclpy.create_node("pid_controller", context=context, parameter_overrides=sim_time)
    monitor = rclpy.create_node("wmr_monitor", context=context)
    nodes = [plant, carrot, fbl, pid, monitor]
    clock_pub = plant.create_publisher(Clock, "/clock", QoSProfile(depth=10))
    odom_pub = plant.create_publisher(Odometry, "odom", DATA_QOS)
    joint_pub = plant.create_publisher(JointState, "joint_states", DATA_QOS)
    tf_pub = plant.create_publisher(TFMessage, "/tf", QoSProfile(depth=100))
    carrot_pub = carrot.create_publisher(Odometry, "carrot", DATA_QOS)
    ref_pub = fbl.create_publisher(JointState, "wheel_speed_ref", DATA_QOS)
    error_pub = fbl.create_publisher(Vector3Stamped, "tracking_error", DATA_QOS)
    volt_pub = pid.create_publisher(JointState, "motor_voltage", DATA_QOS)
    state = {"ns": 0, "fbl": [None, None], "pid": [None, None]}

    def stamp(ns: int) -> Time:
        return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)

    def publish_step() -> None:
        t = stamp(state["ns"])
        m["clock"].clock = t
        clock_pub.publish(m["clock"])
        for key, pub in (("odom", odom_pub), ("joints", joint_pub)):
            m[key].header.stamp = t
            pub.publish(m[key])
        m["tf"].transforms[0].header.stamp = t
        tf_pub.publish(m["tf"])

    goal = int(seconds * 1e9)
    done = Future()

    def on_voltage(msg: JointState) -> None:
        if to_ns(msg.header.stamp) == state["ns"] and not done.done():
            state["ns"] += period_ns
            publish_step()
            if state["ns"] >= goal:
                done.set_result(None)

    def on_clock(msg: Clock) -> None:
        m["carrot"].header.stamp = msg.clock
        carrot_pub.publish(m["carrot"])

    def gate(name: str, slot: int, answer: Callable[[Time], None]) -> Callable[[Any], None]:
        def offer(msg: Any) -> None:
            seen = state[name]
            seen[slot] = to_ns(msg.header.stamp)
            if seen[0] == seen[1]:
                seen[0] = seen[1] = None
                answer(msg.header.stamp)
        return offer

    def fbl_answer(t: Time) -> None:
        m["ref"].header.stamp = m["error"].header.stamp = t
        ref_pub.publish(m["ref"])
        error_pub.publish(m["error"])

    def pid_answer(t: Time) -> None:
        m["volts"].header.stamp = t
        volt_pub.publish(m["volts"])

    def take(msg_type: type, topic: str, callback: Callable[[Any], None]) -> Callable[[Any], None]:
        return light(msg_type, topic, callback, lambda *_: None) if raw_nodes else callback

    def subscribe(node: Any, msg_type: type, topic: str, callback: Callable[[Any], None]) -> None:
        node.create_subscription(msg_type, topic, take(msg_type, topic, callback), DATA_QOS,
                                 raw=raw_nodes)

    subscribe(plant, JointState, "motor_voltage", on_voltage)
    carrot.create_subscription(Clock, "/clock", on_clock, DATA_QOS)
    subscribe(carrot, Odometry, "odom", lambda msg: None)
    subscribe(fbl, Odometry, "odom", gate("fbl", 0, fbl_answer))
    subscribe(fbl, Odometry, "carrot", gate("fbl", 1, fbl_answer))
    subscribe(pid, JointState, "joint_states", gate("pid", 0, pid_answer))
    subscribe(pid, JointState, "wheel_speed_ref", gate("pid", 1, pid_answer))
    types = {"odom": Odometry, "carrot": Odometry, "tracking_error": Vector3Stamped}
    for topic in SIGNAL_TOPICS:
        monitor.create_subscription(types.get(topic, JointState), topic, lambda msg: None,
                                    DATA_QOS, raw=raw_monitor)
    executor = EventsExecutor(context=context)
    for node in nodes:
        executor.add_node(node)
    try:
        expected = {"/odom": 3, "/joint_states": 2, "/carrot": 2, "/wheel_speed_ref": 2,
                    "/motor_voltage": 2, "/tracking_error": 1, "/clock": 4}
        end = time.monotonic() + 15.0
        while time.monotonic() < end and not all(plant.count_subscribers(t) >= n
                                                 for t, n in expected.items()):
            executor.spin_once(timeout_sec=0.02)
        start = time.monotonic()
        publish_step()
        spin_in_slices(executor, plant, done,
                       lambda: time.monotonic() < start + 30.0 + 10 * seconds)
        wall = time.monotonic() - start
    finally:
        executor.shutdown()
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
    return state["ns"] * 1e-9 / wall


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="real-time measurement")
    parser.add_argument("--publish-rate", type=float, default=200.0)
    parser.add_argument("--lockstep-seconds", type=float, default=60.0,
                        help="simulated seconds per lockstep measurement")
    parser.add_argument("--lockstep-only", action="store_true",
                        help="the floor and the one-process lockstep run only")
    parser.add_argument("--foxglove", action="store_true",
                        help="the real-time latency without a view, with foxglove_bridge, with "
                        "a client on every topic and with a slow client; then stop")
    parser.add_argument("--repeat", type=int, default=3,
                        help="pairs of floor and one-process runs, alternated (the machine's "
                        "load changes between runs: each pair's ratio, then the median)")
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(30 + os.getpid() % 60))
    if args.foxglove:  # the views interleaved, --repeat rounds: the machine's load drifts
        stats: dict[str, list[dict[str, float]]] = {view: [] for view in VIEWS}
        for _ in range(max(args.repeat, 1)):
            for view in VIEWS:
                stats[view].append(real_time(args.seconds, args.publish_rate, view))
        print(f"real time, medians of {max(args.repeat, 1)} interleaved rounds:")
        for view, runs in stats.items():
            p50, p99, missed = (float(np.median([r[k] for r in runs]))
                                for k in ("p50", "p99", "missed"))
            rounds = ", ".join(f"{r['p99']:.1f}" for r in runs)
            print(f"  {VIEWS[view]:48s} p50 {p50:.2f} ms  p99 {p99:.2f} ms  missed {missed:.2f} % "
                  f"(p99 of each round: {rounds})")
        pairs = [(lockstep_one_process(args.lockstep_seconds),
                  lockstep_one_process(args.lockstep_seconds, view=True))
                 for _ in range(max(args.repeat, 1))]
        for k, (plain, viewed) in enumerate(pairs, 1):
            print(f"  lockstep run {k}: {plain:.2f} simulated s per wall s, with --foxglove and "
                  f"a client {viewed:.2f}")
        print(f"lockstep (lemniscate, {args.lockstep_seconds:g} s simulated), medians of "
              f"{len(pairs)}: {np.median([p[0] for p in pairs]):.2f} without a view, "
              f"{np.median([p[1] for p in pairs]):.2f} with --foxglove and a client")
        return 0
    if not args.lockstep_only:
        real_time(args.seconds, args.publish_rate)
    print(f"lockstep throughput (lemniscate, {args.lockstep_seconds:g} s simulated), "
          "simulated s per wall s; load average "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}:")
    runs = []
    for k in range(max(args.repeat, 1)):
        floor = lockstep_floor(args.lockstep_seconds)
        raw = lockstep_floor(args.lockstep_seconds, raw_monitor=True)
        same = lockstep_floor(args.lockstep_seconds, raw_monitor=True, raw_nodes=True)
        one = lockstep_one_process(args.lockstep_seconds)
        runs.append((floor, raw, same, one, one / floor, one / raw, one / same))
        print(f"  run {k + 1}: rclpy floor {floor:.2f}, with the monitor on serialized messages "
              f"{raw:.2f}, like for like (every subscriber on serialized messages, as bringup's) "
              f"{same:.2f}; wmr bringup --lockstep {one:.2f} = {100 * one / floor:.0f} %, "
              f"{100 * one / raw:.0f} %, {100 * one / same:.0f} % of them", flush=True)
    floor, raw, same, one, ratio, raw_ratio, same_ratio = (
        float(np.median([r[i] for r in runs])) for i in range(7))
    print(f"  rclpy floor (same hops and message types, no computation, one process, "
          f"EventsExecutor, 200 Hz): {floor:.1f}; with the monitor on serialized messages: "
          f"{raw:.1f}; like for like (the nodes and the monitor on serialized messages, as "
          f"bringup's): {same:.1f} (medians of {len(runs)})")
    print(f"  one process (wmr bringup --lockstep): {one:.1f}; median ratio "
          f"{100 * ratio:.0f} % of the floor, {100 * raw_ratio:.0f} % with the monitor on "
          f"serialized messages, {100 * same_ratio:.0f} % of the like-for-like floor; load "
          f"average now "
          f"{' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    if not args.lockstep_only:
        four = lockstep_four_processes(args.lockstep_seconds)
        print(f"  four processes: {four:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
