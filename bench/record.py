#!/usr/bin/env python3
"""Record throughput: the highest message rate `wmr record` keeps without loss, and what a
recorder killed with SIGKILL loses.

Throughput: for JointState and Odometry in turn, a publisher in this process sends numbered
messages at a set rate for a few seconds to a recorder in its own process (`wmr record`, MCAP);
the bag is then read back and every number checked. Prints, per rate, sent / recorded / lost.

SIGKILL: the same publisher sends JointStates at 1 kHz and 10 kHz; right after the last one
the recorder (MCAP, then sqlite3) is killed with SIGKILL, the bag is rebuilt with
`wmr reindex` and read back. Prints, per storage and rate, sent / kept / lost and the loss in
seconds of messages (the claim: at most about one second).

Run: .venv/bin/python bench/record.py [--seconds 2] [--rates 1000 2000 5000 10000 20000]
                                      [--kill-seconds 4] [--kill-rates 1000 10000]
                                      [--only throughput|sigkill]
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import rclpy
from nav_msgs.msg import Odometry
from rclpy.experimental import EventsExecutor
from rosbags.rosbag2 import Reader
from sensor_msgs.msg import JointState

from wmr_control.nodes.messages import DATA_QOS
from wmr_control.storage.bag import MessageStream, reindex_bag
from wmr_control.storage.bag_storage import typestore

KINDS = {
    "JointState": (JointState, "joint_states",
                   lambda k: JointState(name=["left_wheel_joint", "right_wheel_joint"],
                                        position=[0.0, 0.0], velocity=[float(k), 0.0],
                                        effort=[0.0, 0.0]),
                   lambda m: int(m.velocity[0])),
    "Odometry": (Odometry, "odom", lambda k: _odom(k), lambda m: int(m.twist.twist.linear.x)),
}


def _odom(k: int) -> Odometry:
    msg = Odometry()
    msg.header.frame_id, msg.child_frame_id = "odom", "base_link"
    msg.twist.twist.linear.x = float(k)
    return msg


def start_recording(bag: Path, topic: str, msg_type: type, node, executor,
                    storage: str = "mcap") -> tuple[subprocess.Popen, object]:
    """`wmr record` of ``topic`` into ``bag`` in its own process, and our publisher once the
    recorder has matched it."""
    proc = subprocess.Popen([sys.executable, "-m", "wmr_control.cli.main", "record", "-o", str(bag),
                             "-s", storage, topic], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, start_new_session=True)
    pub = node.create_publisher(msg_type, topic, DATA_QOS)
    end = time.monotonic() + 30
    while pub.get_subscription_count() == 0 and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)
    time.sleep(0.5)  # a benchmark, not a test: let the match settle before timing
    return proc, pub


def publish_paced(pub, messages: list, rate: float) -> None:
    """Publish ``messages`` at ``rate`` per second (busy-waiting for each instant)."""
    start = time.monotonic()
    for k, msg in enumerate(messages):
        due = start + k / rate
        while time.monotonic() < due:
            pass
        pub.publish(msg)


def measure(kind: str, rate: float, seconds: float, context, node, executor) -> tuple[int, int]:
    msg_type, topic, make, number = KINDS[kind]
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bag"
        proc, pub = start_recording(bag, topic, msg_type, node, executor)
        messages = [make(k) for k in range(int(rate * seconds))]
        publish_paced(pub, messages, rate)
        time.sleep(1.0)  # let the recorder take what is in flight
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=60)
        node.destroy_publisher(pub)
        store = typestore()
        got = set()
        with Reader(bag) as reader:
            for conn, _, raw in reader.messages():
                got.add(number(store.deserialize_cdr(raw, conn.msgtype)))
        return len(messages), len(got & set(range(len(messages))))


def killed(storage: str, rate: float, seconds: float) -> tuple[int, int, int]:
    """Sent, kept, and the number after the last kept one when the recorder is killed with
    SIGKILL right after the last message (what it lost mid-stream is that minus kept).

    The publisher is a participant of its own each time: one that knew an earlier killed
    recorder keeps sending discovery traffic to it, and matching the next one takes seconds."""
    _, _, make, number = KINDS["JointState"]
    topic = f"killed_{storage}_{rate:.0f}"
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("bench_killer", context=context)
    executor = EventsExecutor(context=context)
    executor.add_node(node)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            bag = Path(tmp) / "bag"
            proc, pub = start_recording(bag, topic, JointState, node, executor, storage)
            messages = [make(k) for k in range(int(rate * seconds))]
            publish_paced(pub, messages, rate)
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait(timeout=30)
            reindex_bag(bag)
            got = [number(m) for *_, m in MessageStream(bag)]
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    assert got == sorted(set(got)), "kept out of order or twice"
    return len(messages), len(got), got[-1] + 1 if got else 0


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=2.0)
    parser.add_argument("--rates", type=float, nargs="+",
                        default=[1000, 2000, 5000, 10000, 20000])
    parser.add_argument("--kill-seconds", type=float, default=4.0)
    parser.add_argument("--kill-rates", type=float, nargs="+", default=[1000, 10000])
    parser.add_argument("--only", choices=("throughput", "sigkill"))
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(30 + os.getpid() % 60))
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("bench_publisher", context=context)
    executor = EventsExecutor(context=context)
    executor.add_node(node)
    best: dict[str, float] = {}
    try:
        for storage in ("mcap", "sqlite3") if args.only != "throughput" else ():
            for rate in args.kill_rates:
                sent, kept, upto = killed(storage, rate, args.kill_seconds)
                print(f"SIGKILL {storage:7s} {rate:6.0f} msg/s: sent {sent}, kept {kept}; "
                      f"lost at the kill {sent - upto} ({(sent - upto) / rate:.2f} s of "
                      f"messages), before it {upto - kept}")
        for kind in KINDS if args.only != "sigkill" else ():
            for rate in args.rates:
                sent, kept = measure(kind, rate, args.seconds, context, node, executor)
                lost = sent - kept
                print(f"{kind:10s} {rate:8.0f} msg/s: sent {sent}, recorded {kept}, lost {lost}")
                if lost == 0:
                    best[kind] = rate
                else:
                    break
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
    for kind in KINDS if args.only != "sigkill" else ():
        print(f"highest rate without loss, {kind}: {best.get(kind, 0):.0f} msg/s "
              f"(of those tried: {', '.join(f'{r:g}' for r in args.rates)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
