"""``wmr sweep`` (issue 14): rows equal ``wmr simulate`` runs, seeded samples, a Dask cluster,
Ctrl-C keeping the finished rows."""

from __future__ import annotations

import io
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from wmr_control.cli.main import main
from wmr_control.sim.pool import pool
from wmr_control.sim.sweep import METRIC_COLUMNS, SweepSpec, read_rows, run_sweep
from wmr_control.sim.sweep_spec import parse_grid, parse_random, points

GRID = ["--grid", "fbl.k_l=-80:-20:2", "--grid", "fbl.k_theta=-90:-30:2"]
RUN = ["--trajectory", "mixed", "--duration", "3"]


def test_grid_rows_equal_wmr_simulate_runs(tmp_path: Path, capsys) -> None:
    csv_path, plot = tmp_path / "rows.csv", tmp_path / "grid.png"
    assert main(["sweep", *RUN, *GRID, "--set", "chassis.mass=90", "--workers", "2",
                 "--csv", str(csv_path), "--plot", str(plot)]) == 0
    rows = read_rows(io.StringIO(csv_path.read_text()))
    assert [(r["fbl.k_l"], r["fbl.k_theta"]) for r in rows] == [
        (-80.0, -90.0), (-80.0, -30.0), (-20.0, -90.0), (-20.0, -30.0)]
    assert plot.stat().st_size > 10_000 and plot.read_bytes()[:4] == b"\x89PNG"
    for row in rows:
        out = tmp_path / f"run{row['run']}.json"
        assert main(["simulate", *RUN, "--set", "chassis.mass=90", "--set",
                     f"fbl.k_l={row['fbl.k_l']!r}", "--set", f"fbl.k_theta={row['fbl.k_theta']!r}",
                     "--json", str(out)]) == 0
        metrics = json.loads(out.read_text())["metrics"]
        assert row["status"] == "ok"
        assert {k: row[k] for k in METRIC_COLUMNS} == metrics
    # the gains matter: the four rows differ
    assert len({r["e_theta_rms_rad"] for r in rows}) == 4
    assert "best" in capsys.readouterr().out


def test_random_sample_is_reproducible_by_seed() -> None:
    dists = [parse_random("chassis.mass=normal:80:8"),
             parse_random("motor.coulomb_friction=uniform:0:0.01")]
    a, b, c = (points(random=dists, runs=50, seed=s) for s in (1, 1, 2))
    assert a == b and a != c
    rng = np.random.default_rng(1)  # the documented order: one key after the other
    assert [p["chassis.mass"] for p in a] == list(rng.normal(80, 8, 50))
    assert [p["motor.coulomb_friction"] for p in a] == list(rng.uniform(0, 0.01, 50))


def test_random_sweep_same_seed_same_rows(tmp_path: Path) -> None:
    argv = ["sweep", "--trajectory", "circle", "--duration", "2", "--random",
            "chassis.mass=normal:80:8", "--random", "motor.coulomb_friction=uniform:0:0.01",
            "--runs", "4", "--seed", "7", "--workers", "2", "--set", "motor.stiction_torque=0.01"]
    first, again = tmp_path / "a.csv", tmp_path / "b.csv"
    assert main([*argv, "--csv", str(first), "--plot", str(tmp_path / "r.png")]) == 0
    assert main([*argv, "--csv", str(again)]) == 0
    assert first.read_text() == again.read_text()
    rows = read_rows(io.StringIO(first.read_text()))
    assert [r["chassis.mass"] for r in rows] == list(np.random.default_rng(7).normal(80, 8, 4))
    assert len({r["e_l_rms_m"] for r in rows}) == 4


def test_sweep_on_a_local_dask_cluster_equals_the_local_one() -> None:
    distributed = pytest.importorskip("distributed")
    spec = SweepSpec("circle", duration=2.0, values={"pid.kp": 10.0})
    pts = points([parse_grid("fbl.k_l=-60:-20:3")])
    local = run_sweep(spec, pts, workers=1)
    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        out = io.StringIO()
        remote = run_sweep(spec, pts, out, dask=client)
    assert remote == local
    assert read_rows(io.StringIO(out.getvalue()))[2]["e_l_rms_m"] == local[2]["e_l_rms_m"]


def test_ctrl_c_keeps_the_finished_rows(tmp_path: Path) -> None:
    csv_path = tmp_path / "rows.csv"
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(
        [sys.executable, "-m", "wmr_control.cli.main", "sweep", "--trajectory", "circle",
         "--duration", "2", "--grid", "fbl.k_l=-80:-10:200", "--workers", "2", "--csv",
         str(csv_path)], stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.monotonic() + 60.0
    while time.monotonic() < deadline:  # wait for a few finished rows, then interrupt
        if csv_path.exists() and csv_path.read_text().count("\n") >= 4:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    rows = read_rows(io.StringIO(csv_path.read_text()))
    assert 3 <= len(rows) < 200
    assert all(r["status"] == "ok" and r["samples"] == 401 for r in rows)
    runs = [r["run"] for r in rows]
    assert runs == sorted(set(runs))
    assert rows[0]["fbl.k_l"] == -80.0


def test_fault_options_run_the_faulted_loop() -> None:
    from wmr_control.analysis.metrics import tracking_metrics
    from wmr_control.model.sensors import NoiseParams
    from wmr_control.paths.reference import make_path
    from wmr_control.sim.config import Faults, loop_config
    from wmr_control.sim.loop import run_closed_loop

    spec = SweepSpec("mixed", duration=3.0, dead_motor="right", drop_share=0.1,
                     plant_values={"chassis.mass": 120.0}, fault_seed=3)
    [row] = run_sweep(spec, points([parse_grid("noise.position_std=0.004:0.004:1")]),
                      workers=1)
    config = loop_config({})
    faults = Faults(dead_motor="right", drop_share=0.1, plant={"chassis.mass": 120.0}, seed=3,
                    noise=NoiseParams(position_std=0.004))
    series = run_closed_loop(make_path("mixed"), config, 3.0, faults=faults).series
    expected = tracking_metrics(series, config.robot, config.fbl.wheel_speed_limit)
    assert {k: row[k] for k in expected} == expected
    healthy = run_sweep(SweepSpec("mixed", duration=3.0),
                        points([parse_grid("noise.position_std=0:0:1")]), workers=1)[0]
    assert row["cross_track_max_m"] > 10 * healthy["cross_track_max_m"]


def test_a_killed_worker_stops_the_sweep_in_one_line_keeping_the_rows(tmp_path: Path) -> None:
    psutil = pytest.importorskip("psutil")
    csv_path = tmp_path / "rows.csv"
    proc = subprocess.Popen(
        [sys.executable, "-m", "wmr_control.cli.main", "sweep", "--trajectory", "circle",
         "--duration", "2", "--grid", "fbl.k_l=-80:-10:200", "--workers", "2", "--quiet",
         "--csv", str(csv_path)], stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
    try:
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:  # a few rows in: the workers are running
            if csv_path.exists() and csv_path.read_text().count("\n") >= 3:
                break
            time.sleep(0.05)
        workers = [p for p in psutil.Process(proc.pid).children(recursive=True)
                   if p.ppid() != proc.pid]  # the fork server's children
        assert workers
        workers[0].kill()
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 2, err
    assert err.count("\n") == 1 and "a worker process died" in err and str(csv_path) in err
    rows = read_rows(io.StringIO(csv_path.read_text()))
    assert 2 <= len(rows) < 200 and all(r["status"] == "ok" for r in rows)


def _blas_threads(_: object) -> str | None:
    return os.environ.get("OPENBLAS_NUM_THREADS")


def test_pool_workers_use_one_blas_thread() -> None:
    """Each worker is one process per core: its OpenBLAS must not start threads of its own
    (they spun on the other workers' cores; bench/sweep.py: 1.57x on 2 cores instead of 1.94x)."""
    expected = os.environ.get("OPENBLAS_NUM_THREADS", "1")  # a caller's own setting is kept
    with pool(2) as executor:
        assert list(executor.map(_blas_threads, range(2))) == [expected, expected]


def _long_task(seconds: float) -> float:
    time.sleep(seconds)  # a run that takes long, not synchronisation
    return seconds


def test_stop_pool_ends_the_running_runs() -> None:
    """Ctrl-C or an error: the running runs are ended, not waited for (stop_pool read the
    executor's processes after shutdown() had dropped them, and waited up to 30 s)."""
    from wmr_control.sim.pool import stop_pool

    executor = pool(2)
    for _ in range(4):
        executor.submit(_long_task, 60.0)
    processes = []
    deadline = time.monotonic() + 60.0
    while len(processes) < 2 and time.monotonic() < deadline:  # both workers started
        processes = list((executor._processes or {}).values())
        time.sleep(0.05)
    assert len(processes) == 2
    start = time.monotonic()
    stop_pool(executor)
    for p in processes:
        p.join(timeout=30.0)
    assert time.monotonic() - start < 30.0  # well before the first run could end (60 s)
    assert [p.exitcode for p in processes] == [-signal.SIGTERM] * 2  # ended, not finished


def test_the_default_metric_is_a_column():
    from wmr_control.cli.parser import DEFAULT_METRIC

    assert DEFAULT_METRIC in METRIC_COLUMNS
