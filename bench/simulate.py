#!/usr/bin/env python3
"""Benchmark `wmr simulate --trajectory lemniscate --duration 360` (full dynamic plant).

Pinned to one CPU (subprocesses inherit it), it prints:

(a) the cold first run: ``wmr simulate`` in a fresh process with an empty kernel cache
    (``NUMBA_CACHE_DIR`` a new directory), so the compile of the kernels is included;
(b) the cached run: the same command again in fresh processes (the cache loaded), the real-time
    factor of the simulation loop (``run.wall_time_s`` of ``--json``) and of the whole command
    (start-up, cache load, metrics included), medians of ``--repeats``;
(c) the position error against the same run with a ten-times-finer plant step;
(d) the ratio to the previous core, the last commit before the compiled one (the commit that
    added ``wmr_control/base/jit.py``, first parent), exported with ``git archive`` and timed in a
    subprocess in this same run, alternating with the current one (its ``run_closed_loop``
    wall time, the loop alone, in both). Skipped outside a git checkout.

Run: .venv/bin/python bench/simulate.py
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from wmr_control.paths.reference import make_path
from wmr_control.sim.config import loop_config
from wmr_control.sim.loop import run_closed_loop

ROOT = Path(__file__).resolve().parents[1]

# Times run_closed_loop of the wmr_control found first on sys.path[0] (argv[1]): the editable
# install's finder is removed so that an exported old tree is imported, not this checkout.
TIMER = """
import sys, time
sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in repr(f).lower()]
sys.path.insert(0, sys.argv[1])
import wmr_control
assert wmr_control.__path__[0].startswith(sys.argv[1]), wmr_control.__path__
from wmr_control.sim.loop import loop_config, run_closed_loop
from wmr_control.paths.reference import make_path
duration = float(sys.argv[2])
run_closed_loop(make_path("lemniscate"), loop_config({}), 1.0)  # warm: imports, cache load
result = run_closed_loop(make_path("lemniscate"), loop_config({}), duration)
print(result.wall_time, result.energy_j)
"""


def pin_to_one_core() -> int:
    cpu = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    return cpu


def time_cli(duration: float, env: dict[str, str]) -> tuple[float, float]:
    """(whole-command wall time, simulation loop wall time) [s] of one fresh `wmr simulate`."""
    exe = shutil.which("wmr") or str(Path(sys.executable).with_name("wmr"))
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
    out = subprocess.run([sys.executable, "-c", TIMER, str(tree), str(duration)], check=True,
                         capture_output=True, text=True, env=env).stdout.split()
    return float(out[0]), float(out[1])


def previous_core(tmp: Path) -> tuple[str, Path] | None:
    """(commit, exported tree) of the core before the compiled one, or None without git."""
    def git(*args: str) -> str:
        return subprocess.run(["git", "-C", str(ROOT), *args], check=True, capture_output=True,
                              text=True).stdout.strip()
    try:
        added = git("log", "--diff-filter=A", "--format=%H", "--", "wmr_control/base/jit.py")
        rev = git("rev-parse", "--short", added.splitlines()[-1] + "^1")
    except (OSError, subprocess.CalledProcessError, IndexError):
        return None
    tree = tmp / "previous"
    tree.mkdir()
    archive = subprocess.run(["git", "-C", str(ROOT), "archive", rev, "wmr_control"],
                             check=True, capture_output=True).stdout
    subprocess.run(["tar", "-x", "-C", str(tree)], input=archive, check=True)
    return rev, tree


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
    args = parser.parse_args()
    cpu = pin_to_one_core()
    d = args.duration
    with tempfile.TemporaryDirectory() as tmp:
        env = {**os.environ, "NUMBA_CACHE_DIR": str(Path(tmp) / "numba-cache")}
        cold_total, cold_loop = time_cli(d, env)  # (a): compiles into the empty cache
        runs = [time_cli(d, env) for _ in range(args.repeats)]  # (b): loads it
        previous = previous_core(Path(tmp))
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
        print("(d) previous core: not in a git checkout, skipped")
    else:
        same = "same" if old_energy == new_energy else f"{old_energy!r} vs {new_energy!r}"
        print(f"(d) previous core ({previous[0]}) loop {rtf(d, old_times)}")
        print(f"    this core loop   {rtf(d, new_times)}")
        print(f"    ratio (previous / this, paired runs) median {statistics.median(ratios):.1f}x "
              f"(range {min(ratios):.1f}-{max(ratios):.1f}x); energy {same}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
