#!/usr/bin/env python3
"""Fault runs: does the robot stop or recover as designed, with no crash and no NaN?

Batch (the full dynamic plant, mixed path, 40 s): healthy, right motor dead, 10 % of the
feedback samples and of the commands lost, sensor noise, plant mass +50 % against the
controllers' nominal model. ROS (four processes, real time): pid_controller killed with SIGKILL
mid-run and restarted 2 s later; sim_plant's watchdog must cut the motors, and the loop must
catch up once the controller is back.

Run: .venv/bin/python bench/faults.py [--skip-ros]
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
from nav_msgs.msg import Odometry
from rclpy.experimental import EventsExecutor

from wmr_control.loop import Faults, loop_config, run_closed_loop
from wmr_control.metrics import tracking_metrics
from wmr_control.nodes.common import DATA_QOS, carrot_of, pose_of, to_sec
from wmr_control.paths import make_path
from wmr_control.sensors import NoiseParams

NOMINAL = loop_config({}).robot
FAULTS = {
    "healthy": Faults(),
    "right motor dead": Faults(dead_motor="right"),
    "10 % of messages lost": Faults(drop_share=0.10, seed=1),
    "sensor noise (5 mm, 0.01 rad, 0.05 rad/s)": Faults(
        noise=NoiseParams(position_std=0.005, heading_std=0.01, wheel_speed_std=0.05, seed=2)),
    "plant mass +50 %": Faults(plant={"chassis.mass": 1.5 * NOMINAL.chassis.mass,
                                      "chassis.inertia": 1.5 * NOMINAL.chassis.inertia}),
}


def batch_runs(duration: float = 40.0) -> dict[str, dict]:
    path = make_path("mixed")
    config = loop_config({})
    out = {}
    for label, faults in FAULTS.items():
        s = run_closed_loop(path, config, duration, faults=faults).series
        finite = all(np.all(np.isfinite(v)) for v in s.values())
        m = tracking_metrics(s, config.robot, config.fbl.wheel_speed_limit)
        late = s["t"] > 2.0
        gap = np.hypot(s["x_ref"] - s["x"], s["y_ref"] - s["y"])
        out[label] = {"finite": finite, "cross_track_rms_mm": m["cross_track_rms_m"] * 1e3,
                      "cross_track_max_mm": m["cross_track_max_m"] * 1e3,
                      "final_distance_to_carrot_m": float(gap[-1]),
                      "late_distance_max_m": float(gap[late].max()),
                      "voltage_saturation_share": m["voltage_saturation_share"],
                      "max_abs_voltage": float(np.max(np.abs(np.r_[s["u_r"], s["u_l"]])))}
    return out


def executable(name: str) -> str:
    return str(Path(sys.executable).with_name(name))


def kill_and_restart(kill_at: float = 6.0, down_for: float = 2.0, after: float = 6.0) -> dict:
    """Four processes on the lemniscate; pid_controller SIGKILLed and restarted."""
    env = dict(os.environ)
    procs = {n: subprocess.Popen([executable(n)], env=env, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.DEVNULL, start_new_session=True)
             for n in ("sim_plant", "carrot", "fbl_controller", "pid_controller")}
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("fault_monitor", context=context)
    samples: list[tuple[float, float, float, float]] = []  # wall, speed, gap, stamp
    carrot = {}

    def on_carrot(msg):
        carrot["c"] = carrot_of(msg)

    def on_odom(msg):
        if "c" not in carrot:
            return
        p, c = pose_of(msg), carrot["c"].at(to_sec(msg.header.stamp))
        samples.append((time.monotonic(), msg.twist.twist.linear.x,
                        math.hypot(c.x - p.x, c.y - p.y), to_sec(msg.header.stamp)))

    node.create_subscription(Odometry, "odom", on_odom, DATA_QOS)
    node.create_subscription(Odometry, "carrot", on_carrot, DATA_QOS)
    ex = EventsExecutor(context=context)
    ex.add_node(node)

    def spin(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.02)

    try:
        end = time.monotonic() + 30
        while (not samples or samples[-1][2] > 0.06) and time.monotonic() < end:
            spin(0.1)  # started and tracking
        spin(kill_at)
        t_kill = time.monotonic()
        procs["pid_controller"].send_signal(signal.SIGKILL)
        procs["pid_controller"].wait()
        spin(down_for)
        t_restart = time.monotonic()
        procs["pid_controller"] = subprocess.Popen(
            [executable("pid_controller")], env=env, stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL, start_new_session=True)
        spin(after)
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        for p in procs.values():
            p.send_signal(signal.SIGINT)
        for p in procs.values():
            try:
                p.wait(timeout=10)
            except subprocess.TimeoutExpired:
                p.kill()
    arr = np.array(samples)
    down = arr[(arr[:, 0] > t_kill) & (arr[:, 0] < t_restart)]
    stopped = down[np.abs(down[:, 1]) < 0.01]
    after_restart = arr[arr[:, 0] > t_restart]
    recovered = after_restart[after_restart[:, 2] < 0.06]
    finite = bool(np.all(np.isfinite(arr)))
    return {"finite": finite,
            "stopped_after_s": float(stopped[0, 0] - t_kill) if len(stopped) else math.nan,
            "distance_to_carrot_at_restart_m": float(after_restart[0, 2]) if len(
                after_restart) else math.nan,
            "recovered_after_s": float(recovered[0, 0] - t_restart) if len(recovered)
            else math.nan,
            "distance_after_recovery_max_m": float(after_restart[-100:, 2].max())
            if len(after_restart) > 100 else math.nan}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-ros", action="store_true")
    args = parser.parse_args()
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", str(30 + os.getpid() % 60))
    print("batch, mixed path, 40 s, full dynamic plant:")
    print("| fault | finite | cross-track RMS / max [mm] | distance to carrot after 2 s, max "
          "[m] | at the end [m] | voltage saturated |")
    print("|---|---|---|---|---|---|")
    for label, r in batch_runs().items():
        print(f"| {label} | {'yes' if r['finite'] else 'NO'} | {r['cross_track_rms_mm']:.2f} / "
              f"{r['cross_track_max_mm']:.1f} | {r['late_distance_max_m']:.3f} | "
              f"{r['final_distance_to_carrot_m']:.3f} | "
              f"{100 * r['voltage_saturation_share']:.1f} % |")
    if not args.skip_ros:
        r = kill_and_restart()
        print("ROS, four processes, lemniscate, pid_controller SIGKILLed for 2 s:")
        print(f"  finite: {r['finite']}; robot stopped {r['stopped_after_s']:.2f} s after the "
              f"kill; {r['distance_to_carrot_at_restart_m']:.2f} m behind the carrot at the "
              f"restart; back within 6 cm {r['recovered_after_s']:.2f} s after it; "
              f"distance over the last 0.5 s at most {r['distance_after_recovery_max_m']:.3f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
