"""The four nodes started by hand, each its own process, as the README documents it
(`--params-file config/robot.yaml --params-file config/wmr_control.yaml --params-file
config/lockstep.yaml`): they run exactly what `wmr bringup --lockstep` runs, sample for sample
(issue 27: the params file puts sim_plant on the default path's start, as bringup does)."""

from __future__ import annotations

import subprocess
import time

import numpy as np
import pytest
from conftest import REPO
from rclpy.experimental import EventsExecutor
from ros_helpers import let_go

from wmr_control.analysis.metrics import tracking_metrics
from wmr_control.analysis.series import PARTS
from wmr_control.model.robot import RobotParams
from wmr_control.nodes.harness import Monitor, run_bringup

NODES = ("sim_plant", "carrot", "fbl_controller", "pid_controller")
DURATION = 15.0  # s of simulated time run (the monitor may join 3 s late on a loaded machine
# and miss some steps of a passive subscription across processes: 5 s in common still)
FILES = [arg for name in ("robot", "wmr_control", "lockstep")
         for arg in ("--params-file", str(REPO / "config" / f"{name}.yaml"))]


def test_four_processes_by_hand_in_lockstep_run_what_bringup_runs(context, processes):
    robot = RobotParams()
    monitor = Monitor(robot, context=context)
    executor = EventsExecutor(context=context)
    executor.add_node(monitor)
    nodes = [processes.start(name, "--ros-args", *FILES, stdout=subprocess.DEVNULL)
             for name in NODES]
    try:
        deadline = time.monotonic() + 120.0
        done = False
        while not done and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            assert all(p.poll() is None for p in nodes), [p.stderr.read() for p in nodes
                                                          if p.poll() is not None]
            done = monitor.builder.count("pose") > (DURATION + 0.1) / 0.005
        assert done, f"the by-hand graph did not reach {DURATION:g} s of simulated time in 120 s"
    finally:
        processes.close()  # SIGINT to each, as by hand
        let_go(executor, monitor)
    by_hand = monitor.builder.series()
    bringup = run_bringup("lemniscate", DURATION, lockstep=True).series
    # the monitor may have joined a few steps late, and stopped before the last: compare the
    # steps both have (stamps are whole 5 ms steps of simulated time in both)
    common = np.intersect1d(np.round(by_hand["t"] / 0.005), np.round(bringup["t"] / 0.005))
    common = common[common >= 1.0 / 0.005]
    # only the steps at which the monitor received every signal: one it missed (a passive
    # subscriber across processes) would be held from the step before by the resampling
    for part in PARTS:
        common = np.intersect1d(common, np.round(monitor.builder.stamps(part) / 0.005))
    assert len(common) >= 5.0 / 0.005  # at least 5 s of it (the graph starts before the monitor
    # is matched: about 2 s of it go by unseen)
    mine = np.isin(np.round(by_hand["t"] / 0.005), common)
    theirs = np.isin(np.round(bringup["t"] / 0.005), common)
    for column in ("x", "y", "theta", "x_ref", "e_l"):  # the README's lockstep claim, 1e-8
        assert by_hand[column][mine] == pytest.approx(bringup[column][theirs], abs=1e-8), column
    for column in ("e_theta", "omega_r_ref", "omega_l", "u_r", "u_l", "i_l"):
        assert by_hand[column][mine] == pytest.approx(bringup[column][theirs], abs=1e-8), column
    a = tracking_metrics({k: v[mine] for k, v in by_hand.items()}, robot, 8.0)  # same steps
    b = tracking_metrics({k: v[theirs] for k, v in bringup.items()}, robot, 8.0)
    for key in ("e_l_rms_m", "e_l_median_m", "cross_track_rms_m", "energy_j"):
        assert a[key] == pytest.approx(b[key], rel=1e-6, abs=1e-12), key
