#!/usr/bin/env python3
"""Benchmark the ROS graph: real-time latency and CPU as four processes, lockstep throughput.

* Real time, four processes (sim_plant, carrot, fbl_controller, pid_controller): latency from
  an ``odom`` stamp to the ``motor_voltage`` it causes (the controllers stamp their output with
  the stamp of the feedback sample that caused it), p50 / p99 / max, deadlines missed (a voltage
  later than one publish period, or a sample never answered), CPU per node.
* Lockstep throughput, simulated seconds per wall second: the four nodes in one process
  (``wmr bringup --lockstep``) and as four processes.

Run: .venv/bin/python bench/graph.py [--seconds 20] [--lockstep-seconds 60]
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from nav_msgs.msg import Odometry
from rclpy.experimental import EventsExecutor
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from wmr_control.nodes.bringup import run_bringup
from wmr_control.nodes.common import DATA_QOS, to_ns

NODES = ("sim_plant", "carrot", "fbl_controller", "pid_controller")
CLK_TCK = os.sysconf("SC_CLK_TCK")


def executable(name: str) -> str:
    return shutil.which(name) or str(Path(sys.executable).with_name(name))


def cpu_seconds(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / CLK_TCK  # utime + stime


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


def real_time(seconds: float, publish_rate: float) -> None:
    procs = start_graph({"sim_plant": ["-p", f"publish_rate:={publish_rate}"]})
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("bench_listener", context=context)
    odom_stamps: list[int] = []
    latencies: dict[int, float] = {}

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
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        stop_graph(procs)
    period = 1.0 / publish_rate
    samples = sorted(set(odom_stamps))[:-5]  # the last few may still be in flight
    answered = np.array([latencies[s] for s in samples if s in latencies])
    unanswered = sum(1 for s in samples if s not in latencies)
    late = int(np.sum(answered > period))
    print(f"real time, 4 processes, {publish_rate:g} Hz, {wall:.1f} s, "
          f"{len(samples)} odom samples:")
    print(f"  odom stamp -> motor_voltage latency  p50 {np.percentile(answered, 50) * 1e3:.2f} ms"
          f"  p99 {np.percentile(answered, 99) * 1e3:.2f} ms  max {answered.max() * 1e3:.2f} ms")
    print(f"  missed deadlines ({period * 1e3:g} ms): {late} late + {unanswered} unanswered = "
          f"{100 * (late + unanswered) / max(len(samples), 1):.2f} %")
    print("  CPU per node: " + ", ".join(f"{n} {100 * c:.0f} %" for n, c in cpu.items()))


def lockstep_one_process(seconds: float) -> float:
    result = run_bringup("lemniscate", seconds, lockstep=True)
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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="real-time measurement")
    parser.add_argument("--publish-rate", type=float, default=200.0)
    parser.add_argument("--lockstep-seconds", type=float, default=60.0,
                        help="simulated seconds per lockstep measurement")
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(30 + os.getpid() % 60))
    real_time(args.seconds, args.publish_rate)
    one = lockstep_one_process(args.lockstep_seconds)
    four = lockstep_four_processes(args.lockstep_seconds)
    print(f"lockstep throughput (lemniscate, {args.lockstep_seconds:g} s simulated): "
          f"one process {one:.1f} s/s, four processes {four:.1f} s/s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
