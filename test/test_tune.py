"""``wmr tune`` (issue 14): a tiny budget improves the cost over its start, and the params
file it writes is read by ``wmr simulate --params-file`` and by the nodes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from wmr_control.cli.main import main
from wmr_control.sim.pool import pool
from wmr_control.sim.sweep import SweepSpec, run_point
from wmr_control.sim.tune import (
    PENALTY,
    Objective,
    Weights,
    check_budget,
    cost_of,
    parse_bound,
    tune,
)
from wmr_control.storage.params_files import read_ros_params

START = {"pid.kp": 1.0}  # a sluggish inner loop: millimetres of cross-track on the mixed path


def test_tiny_budget_improves_the_cost_over_its_start() -> None:
    spec = SweepSpec("mixed", duration=4.0, values=START)
    with pool(2) as p:
        result = tune(spec, [parse_bound("pid.kp=1:30")], budget=11, seed=0, workers=p.map)
    assert result.runs <= 11
    assert result.start == START
    start_row = run_point(spec, START)
    assert result.start_cost == cost_of(start_row, Weights()) > 1e-3
    assert result.cost < result.start_cost / 10
    tuned_row = run_point(spec, result.tuned)
    assert cost_of(tuned_row, Weights()) == result.cost
    assert 1.0 < result.tuned["pid.kp"] <= 30.0


def test_diverging_run_gets_the_penalty() -> None:
    # no integral action and a small proportional gain: the robot leaves the circle (103 mm;
    # 39 mm with the default kp, whose wheels lag their references for want of an integral)
    spec = SweepSpec("circle", duration=6.0, values={"pid.ki": 0.0})
    objective = Objective(spec, ("pid.kp",), Weights(diverge_m=0.05))
    row = objective.row([1.0])
    assert row["status"] == "ok" and row["cross_track_max_m"] > 0.05
    assert objective([1.0]) >= PENALTY
    assert objective([12.0]) < 0.05  # the default gain stays within the bound: no penalty
    assert cost_of({"status": "diverged: at t = 1 s"}, Weights()) >= PENALTY


def test_cli_writes_a_params_file_simulate_and_the_nodes_load(tmp_path: Path, capsys) -> None:
    out, doc = tmp_path / "tuned.yaml", tmp_path / "tune.json"
    assert main(["tune", "--trajectory", "mixed", "--duration", "4", "--set", "pid.kp=1",
                 "--bounds", "pid.kp=1:30", "--bounds", "fbl.k_l=-80:-10", "--budget", "21",
                 "--popsize", "5", "--holdout", "circle", "--holdout-duration", "3",
                 "--workers", "2", "--output", str(out), "--json", str(doc)]) == 0
    text = capsys.readouterr().out
    assert "held-out (circle) tuned" in text and "tuning (mixed) start" in text
    result = json.loads(doc.read_text())
    assert result["runs"] <= 21 and result["cost"] < result["start_cost"]
    assert {r["path"] for r in result["comparison"]} == {"tuning (mixed)", "held-out (circle)"}
    tuned = result["tuned"]
    flat = read_ros_params(out)
    assert flat["pid.kp"] == tuned["pid.kp"] and flat["fbl.k_l"] == tuned["fbl.k_l"]
    # wmr simulate --params-file runs the tuned gains: the same cost
    run_json = tmp_path / "run.json"
    assert main(["simulate", "--trajectory", "mixed", "--duration", "4", "--params-file",
                 str(out), "--json", str(run_json)]) == 0
    metrics = json.loads(run_json.read_text())["metrics"]
    assert cost_of({"status": "ok", **metrics}, Weights()) == result["cost"]
    # the nodes started with --ros-args --params-file read their own keys (in a process of
    # their own, as they run: once, late in a full suite, destroying them here hung in rclpy)
    code = ("import sys, rclpy\n"
            "from wmr_control.nodes.fbl_controller import FblController\n"
            "from wmr_control.nodes.pid_controller import PidController\n"
            "rclpy.init(args=['--ros-args', '--params-file', sys.argv[1]])\n"
            "fbl, pid = FblController(), PidController()\n"
            "print(repr(fbl.get_parameter('k_l').value), repr(pid.get_parameter('kp').value))\n"
            "fbl.destroy_node(); pid.destroy_node(); rclpy.try_shutdown()\n")
    done = subprocess.run([sys.executable, "-c", code, str(out)], capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == [repr(tuned["fbl.k_l"]), repr(tuned["pid.kp"])]


def test_tune_on_a_local_dask_cluster_equals_the_local_one() -> None:
    import pytest

    distributed = pytest.importorskip("distributed")
    from wmr_control.sim.tune import DaskMap

    spec = SweepSpec("mixed", duration=2.0, values=START)
    bounds = [parse_bound("pid.kp=1:30")]
    local = tune(spec, bounds, budget=11, seed=4, workers=map)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        remote = tune(spec, bounds, budget=11, seed=4, workers=DaskMap(client))
    assert (remote.tuned, remote.cost, remote.runs) == (local.tuned, local.cost, local.runs)


def test_progress_is_told_each_generation() -> None:
    """``wmr tune``'s bar: one report per generation the budget allows, in order, and the
    optimiser's answer unchanged by being watched."""
    spec = SweepSpec("mixed", duration=3.0, values=START)  # the cost is from 2 s on
    bounds = [parse_bound("pid.kp=1:30")]
    seen: list[int] = []
    watched = tune(spec, bounds, budget=11, seed=4, workers=map, progress=seen.append)
    plain = tune(spec, bounds, budget=11, seed=4, workers=map)
    assert seen == list(range(1, watched.generations + 1))
    assert watched.generations == check_budget(11, 5, 1)
    assert watched.cost < watched.start_cost  # a real answer, not a NaN
    assert (watched.tuned, watched.cost, watched.runs) == (plain.tuned, plain.cost, plain.runs)
