#!/usr/bin/env python3
"""Fault runs: does the robot stop or recover as designed, with no crash and no NaN?

Batch (the full dynamic plant, mixed path, 40 s): healthy, right motor dead, 10 % of the
feedback samples and of the commands lost, sensor noise, plant mass +50 % against the
controllers' nominal model. ROS (four processes): pid_controller killed with SIGKILL mid-run
and restarted 2 s later (sim_plant's watchdog must cut the motors, and the loop must catch up
once the controller is back); sim_plant frozen for 0.5 s (SIGSTOP, SIGCONT: stamps must stay
monotonic and the loop track again); one odom stamped 0.9 s in the future (the samples after it
must be answered); in lockstep, sim_plant killed and restarted (time starts again at 0: the
controllers must reset, not replay their old answers).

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

import numpy as np
import rclpy
from nav_msgs.msg import Odometry
from processes import executable
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from wmr_control.analysis.metrics import tracking_metrics
from wmr_control.model.sensors import NoiseParams
from wmr_control.nodes.messages import DATA_QOS, carrot_of, pose_of, stamp_of, to_ns, to_sec
from wmr_control.paths.reference import make_path
from wmr_control.sim.config import Faults, loop_config
from wmr_control.sim.loop import run_closed_loop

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



class GraphMonitor:
    """A node watching four graph processes: odom (stamp, arrival, speed, distance to the
    carrot at that stamp), wheel_speed_ref arrivals, motor_voltage."""

    def __init__(self, simulated: bool = False) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        params = [Parameter("use_sim_time", value=True)] if simulated else []
        self.node = rclpy.create_node("fault_monitor", context=self.context,
                                      parameter_overrides=params)
        self.odom: list[tuple[float, float, float, float]] = []  # arrival, stamp, speed, gap
        self.refs: list[float] = []  # arrivals
        self.volts: list[tuple[float, float, float]] = []  # arrival, u_r, u_l
        self.carrots: dict[int, object] = {}
        self.last_carrot = None
        self.node.create_subscription(Odometry, "odom", self._on_odom, DATA_QOS)
        self.node.create_subscription(Odometry, "carrot", self._on_carrot, DATA_QOS)
        self.node.create_subscription(JointState, "wheel_speed_ref",
                                      lambda m: self.refs.append(time.monotonic()), DATA_QOS)
        self.node.create_subscription(
            JointState, "motor_voltage",
            lambda m: self.volts.append((time.monotonic(), *m.effort[:2])), DATA_QOS)
        self.odom_pub = self.node.create_publisher(Odometry, "odom", DATA_QOS)
        self.ex = EventsExecutor(context=self.context)
        self.ex.add_node(self.node)

    def _on_carrot(self, msg) -> None:
        self.last_carrot = carrot_of(msg)
        self.carrots[to_ns(msg.header.stamp)] = self.last_carrot

    def _on_odom(self, msg) -> None:
        stamp = to_ns(msg.header.stamp)
        c = self.carrots.get(stamp) or (self.last_carrot.at(to_sec(msg.header.stamp))
                                        if self.last_carrot else None)
        if c is None:
            return
        p = pose_of(msg)
        self.odom.append((time.monotonic(), stamp * 1e-9, msg.twist.twist.linear.x,
                          math.hypot(c.x - p.x, c.y - p.y)))

    def spin(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.02)

    def wait_tracking(self, gap: float = 0.06, timeout: float = 30.0) -> None:
        end = time.monotonic() + timeout
        while (not self.odom or self.odom[-1][3] > gap) and time.monotonic() < end:
            self.spin(0.1)

    def close(self) -> None:
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


NODES = ("sim_plant", "carrot", "fbl_controller", "pid_controller")


def start(name: str, lockstep: bool = False) -> subprocess.Popen:
    args = [executable(name)]
    if lockstep:
        args += ["--ros-args", "-p", "lockstep:=true"]
        if name != "sim_plant":
            args += ["-p", "use_sim_time:=true"]
    return subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)


def stop_all(procs: dict[str, subprocess.Popen]) -> None:
    for p in procs.values():
        p.send_signal(signal.SIGINT)
    for p in procs.values():
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            p.kill()


def recovered_after(samples: list, since: float, gap: float = 0.06) -> float:
    after = [s for s in samples if s[0] > since and s[3] < gap]
    return after[0][0] - since if after else math.nan


def kill_and_restart(kill_at: float = 6.0, down_for: float = 2.0, after: float = 6.0) -> dict:
    """Four processes on the lemniscate; pid_controller SIGKILLed and restarted."""
    procs = {n: start(n) for n in NODES}
    mon = GraphMonitor()
    try:
        mon.wait_tracking()
        mon.spin(kill_at)
        t_kill = time.monotonic()
        procs["pid_controller"].send_signal(signal.SIGKILL)
        procs["pid_controller"].wait()
        mon.spin(down_for)
        t_restart = time.monotonic()
        procs["pid_controller"] = start("pid_controller")
        mon.spin(after)
    finally:
        mon.close()
        stop_all(procs)
    arr = np.array(mon.odom)  # arrival, stamp, speed, gap
    down = arr[(arr[:, 0] > t_kill) & (arr[:, 0] < t_restart)]
    stopped = down[np.abs(down[:, 2]) < 0.01]
    after_restart = arr[arr[:, 0] > t_restart]
    return {"finite": bool(np.all(np.isfinite(arr))),
            "stopped_after_s": float(stopped[0, 0] - t_kill) if len(stopped) else math.nan,
            "distance_to_carrot_at_restart_m": float(after_restart[0, 3]) if len(
                after_restart) else math.nan,
            "recovered_after_s": recovered_after(mon.odom, t_restart),
            "distance_after_recovery_max_m": float(after_restart[-100:, 3].max())
            if len(after_restart) > 100 else math.nan}


def stall(freeze_s: float = 0.5) -> dict:
    """Real time: sim_plant frozen (SIGSTOP) for ``freeze_s``, then resumed (SIGCONT)."""
    procs = {n: start(n) for n in NODES}
    mon = GraphMonitor()
    try:
        mon.wait_tracking()
        mon.spin(3.0)
        os.kill(procs["sim_plant"].pid, signal.SIGSTOP)
        mon.spin(freeze_s)
        os.kill(procs["sim_plant"].pid, signal.SIGCONT)
        resumed = time.monotonic()
        mon.spin(4.0)
    finally:
        mon.close()
        stop_all(procs)
    stamps = [s[1] for s in mon.odom]
    after = [s for s in mon.odom if s[0] > resumed + 0.5]
    wall_offset = np.median([s[1] - s[0] for s in mon.odom if s[0] < resumed - freeze_s])
    return {"monotonic": bool(np.all(np.diff(stamps) > 0)),
            "stamp_lag_max_s": float(max(abs(s[1] - s[0] - wall_offset) for s in after)),
            "recovered_after_s": recovered_after(mon.odom, resumed),
            "gap_max_after_2s_m": float(max(s[3] for s in mon.odom if s[0] > resumed + 2.0))}


def future_stamp(ahead_s: float = 0.9) -> dict:
    """Real time: one odom stamped ``ahead_s`` in the future among the plant's."""
    procs = {n: start(n) for n in NODES}
    mon = GraphMonitor()
    try:
        mon.wait_tracking()
        mon.spin(2.0)
        odd = Odometry()
        odd.header.frame_id, odd.child_frame_id = "odom", "base_link"
        odd.header.stamp = stamp_of(mon.node.get_clock().now().nanoseconds
                                    + round(ahead_s * 1e9))
        odd.pose.pose.orientation.w = 1.0
        sent = time.monotonic()
        mon.odom_pub.publish(odd)
        mon.spin(2.0)
    finally:
        mon.close()
        stop_all(procs)
    refs = np.array([t for t in mon.refs if sent - 0.5 < t < sent + 1.5])
    volts = [v for v in mon.volts if sent < v[0] < sent + 1.5]
    return {"ref_gap_max_s": float(np.max(np.diff(refs))),
            "zero_volt_commands": sum(1 for _, a, b in volts if a == b == 0.0),
            "gap_max_after_s_m": float(max(s[3] for s in mon.odom if s[0] > sent + 0.5))}


def lockstep_restart(run_s: float = 5.0) -> dict:
    """Lockstep, four processes: sim_plant SIGKILLed after ``run_s`` of simulated time and
    started again (its time starts again at 0)."""
    procs = {n: start(n, lockstep=True) for n in NODES}
    mon = GraphMonitor(simulated=True)
    try:
        end = time.monotonic() + 60
        while (not mon.odom or mon.odom[-1][1] < run_s) and time.monotonic() < end:
            mon.spin(0.1)
        first = [s for s in mon.odom if 2.0 < s[1]]
        procs["sim_plant"].send_signal(signal.SIGKILL)
        procs["sim_plant"].wait()
        restarted = time.monotonic()
        procs["sim_plant"] = start("sim_plant", lockstep=True)
        end = time.monotonic() + 60
        while (time.monotonic() < end and not [s for s in mon.odom if s[0] > restarted
                                               and s[1] >= run_s]):
            mon.spin(0.1)
    finally:
        mon.close()
        stop_all(procs)
    again = [s for s in mon.odom if s[0] > restarted and 2.0 < s[1] <= run_s]
    return {"first_gap_max_m": float(max(s[3] for s in first)),
            "restarted_gap_max_m": float(max(s[3] for s in again)) if again else math.nan,
            "restarted_steps": len(again)}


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
    if args.skip_ros:
        return 0
    r = kill_and_restart()
    print("ROS, four processes, lemniscate, pid_controller SIGKILLed for 2 s:")
    print(f"  finite: {r['finite']}; robot stopped {r['stopped_after_s']:.2f} s after the "
          f"kill; {r['distance_to_carrot_at_restart_m']:.2f} m behind the carrot at the "
          f"restart; back within 6 cm {r['recovered_after_s']:.2f} s after it; "
          f"distance over the last 0.5 s at most {r['distance_after_recovery_max_m']:.3f} m")
    r = stall()
    print("ROS, four processes, lemniscate, sim_plant frozen 0.5 s (SIGSTOP / SIGCONT):")
    print(f"  odom stamps monotonic: {r['monotonic']}; stamps off the publishing time by at "
          f"most {1e3 * r['stamp_lag_max_s']:.1f} ms after it; back within 6 cm of the carrot "
          f"{r['recovered_after_s']:.2f} s after the stall; distance from 2 s on at most "
          f"{r['gap_max_after_2s_m']:.3f} m")
    r = future_stamp()
    print("ROS, four processes, lemniscate, one odom stamped 0.9 s in the future:")
    print(f"  longest gap between wheel_speed_ref: {1e3 * r['ref_gap_max_s']:.1f} ms; 0 V "
          f"commands: {r['zero_volt_commands']}; distance to the carrot after 0.5 s at most "
          f"{r['gap_max_after_s_m']:.3f} m")
    r = lockstep_restart()
    print("ROS, four processes, lockstep, lemniscate, sim_plant SIGKILLed at 5 s and restarted:")
    print(f"  distance to the carrot from 2 s to 5 s: first run at most "
          f"{r['first_gap_max_m']:.3f} m, restarted run at most "
          f"{r['restarted_gap_max_m']:.3f} m ({r['restarted_steps']} steps)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
