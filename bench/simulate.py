#!/usr/bin/env python3
"""Benchmark `wmr simulate --trajectory lemniscate --duration 360` (full dynamic plant).

Pinned to one CPU (subprocesses inherit it), it prints:

(a) the cold first run: ``wmr simulate`` in a fresh process with an empty kernel cache
    (``NUMBA_CACHE_DIR`` a new directory), so the compile of the kernels is included;
(b) the cached run: the same command again in fresh processes (the cache loaded), the real-time
    factor of the simulation loop (``run.wall_time_s`` of ``--json``) and of the whole command
    (start-up, cache load, metrics included), medians of ``--repeats``;
(c) the position error against the same run with a ten-times-finer plant step;
(d) with ``--baseline REV``: the ratio to the package at that revision (e.g. the last commit
    before the compiled loop, ``--baseline 'HEAD~100'``), exported with ``git archive`` and
    timed in a subprocess in this same run, alternating with the current one (its
    ``run_closed_loop`` wall time, the loop alone, in both).

Run: .venv/bin/python bench/simulate.py [--baseline REV]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from processes import ROOT, executable, export_tree, pin_to_one_core

from wmr_control.paths.reference import make_path
from wmr_control.sim.config import loop_config
from wmr_control.sim.loop import run_closed_loop

# Times run_closed_loop of the wmr_control on PYTHONPATH (a tree exported by --baseline, or
# this checkout), in the layout of its revision.
TIMER = """
import sys
try:
    from wmr_control.paths.reference import make_path
    from wmr_control.sim.config import loop_config
    from wmr_control.sim.loop import run_closed_loop
except ImportError:  # a revision before the subpackages
    from wmr_control.loop import loop_config, run_closed_loop
    from wmr_control.paths import make_path
duration = float(sys.argv[1])
run_closed_loop(make_path("lemniscate"), loop_config({}), 1.0)  # warm: imports, cache load
result = run_closed_loop(make_path("lemniscate"), loop_config({}), duration)
print(result.wall_time, result.energy_j)
"""


def time_cli(duration: float, env: dict[str, str]) -> tuple[float, float]:
    """(whole-command wall time, simulation loop wall time) [s] of one fresh `wmr simulate`."""
    exe = executable("wmr")
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "m.json"
        start = time.perf_counter()
        subprocess.run([exe, "simulate", "--trajectory", "lemniscate", "--duration",
                        str(duration), "--quiet", "--json", str(out)], check=True,
                       stdout=subprocess.DEVNULL, env=env)
        total = time.perf_counter() - start
        return total, json.loads(out.read_text())["run"]["wall_time_s"]


def time_core(tree: Path, duration: float, env: dict[str, str]) -> tuple[float, float]:
    """(loop wall time [s], energy [J]) of run_closed_loop from the package in ``tree``."""
    env = {**env, "PYTHONPATH": str(tree)}
    out = subprocess.run([sys.executable, "-c", TIMER, str(duration)], check=True,
                         capture_output=True, text=True, env=env).stdout.split()
    return float(out[0]), float(out[1])


def step_error(duration: float, base_dt: float) -> dict[str, float]:
    path = make_path("lemniscate")
    runs = {dt: run_closed_loop(path, loop_config({"sim.physics_dt": dt}), duration).series
            for dt in (base_dt, base_dt / 10)}
    a, b = runs[base_dt], runs[base_dt / 10]
    err = np.hypot(a["x"] - b["x"], a["y"] - b["y"])
    return {"max_m": float(err.max()), "final_m": float(err[-1]),
            "rms_m": float(np.sqrt(np.mean(err**2)))}


def rtf(duration: float, times: list[float]) -> str:
    return (f"median {statistics.median(times):.3f} s  real-time factor "
            f"{duration / statistics.median(times):.0f}x (best {duration / min(times):.0f}x)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=360.0)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--baseline", metavar="REV",
                        help="also time the loop of the package at this git revision")
    args = parser.parse_args()
    cpu = pin_to_one_core()
    d = args.duration
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "NUMBA_CACHE_DIR": str(Path(tmp) / "numba-cache")}
        cold_total, cold_loop = time_cli(d, env)  # (a): compiles into the empty cache
        runs = [time_cli(d, env) for _ in range(args.repeats)]  # (b): loads it
        previous = export_tree(args.baseline, Path(tmp) / "baseline") if args.baseline else None
        ratios, old_times, new_times = [], [], []
        if previous is not None:  # (d): alternating, same CPU, same cache
            for _ in range(args.repeats):
                old, old_energy = time_core(previous[1], d, env)
                new, new_energy = time_core(ROOT, d, env)
                old_times.append(old)
                new_times.append(new)
                ratios.append(old / new)
    base_dt = loop_config({}).sim.physics_dt
    err = step_error(d, base_dt)  # (c)
    print(f"lemniscate, {d:g} s simulated, dynamic plant, pinned to CPU {cpu}, "
          f"{args.repeats} runs, load average {os.getloadavg()[0]:.2f}")
    print(f"(a) cold first run   whole command {cold_total:.2f} s, loop {cold_loop:.3f} s "
          "(empty kernel cache: compile included)")
    print(f"(b) simulation loop  {rtf(d, [loop for _, loop in runs])}  (kernel cache loaded)")
    print(f"    whole command    {rtf(d, [total for total, _ in runs])}  (start-up, cache "
          "load, metrics and cross-track included)")
    print(f"(c) plant step {base_dt * 1e3:g} ms vs {base_dt * 1e2:g} ms: position difference "
          f"max {err['max_m'] * 1e3:.4f} mm, rms {err['rms_m'] * 1e3:.4f} mm, "
          f"final {err['final_m'] * 1e3:.4f} mm")
    if previous is None:
        print("(d) baseline: none given (--baseline REV), skipped")
    else:
        same = "same" if old_energy == new_energy else f"{old_energy!r} vs {new_energy!r}"
        print(f"(d) baseline ({previous[0]}) loop {rtf(d, old_times)}")
        print(f"    this core loop   {rtf(d, new_times)}")
        print(f"    ratio (baseline / this, paired runs) median {statistics.median(ratios):.1f}x "
              f"(range {min(ratios):.1f}-{max(ratios):.1f}x); energy {same}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
