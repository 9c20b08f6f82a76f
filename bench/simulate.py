#!/usr/bin/env python3
"""Benchmark `wmr simulate --trajectory lemniscate --duration 360` (full dynamic plant).

Prints the real-time factor on one core (the process is pinned to one CPU) and the position
error against the same run with a ten-times-finer plant step.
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

from wmr_control.loop import loop_config, run_closed_loop
from wmr_control.paths import make_path


def pin_to_one_core() -> int:
    cpu = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    return cpu


def time_cli(duration: float, repeats: int) -> tuple[list[float], list[float]]:
    """Whole-command wall times and the simulation loop's own wall times [s]."""
    exe = shutil.which("wmr") or str(Path(sys.executable).with_name("wmr"))
    total, loop = [], []
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "m.json"
        for _ in range(repeats):
            start = time.perf_counter()
            subprocess.run([exe, "simulate", "--trajectory", "lemniscate", "--duration",
                            str(duration), "--quiet", "--json", str(out)], check=True,
                           stdout=subprocess.DEVNULL)
            total.append(time.perf_counter() - start)
            loop.append(json.loads(out.read_text())["run"]["wall_time_s"])
    return total, loop


def step_error(duration: float, base_dt: float) -> dict[str, float]:
    path = make_path("lemniscate")
    runs = {dt: run_closed_loop(path, loop_config({"sim.physics_dt": dt}), duration).series
            for dt in (base_dt, base_dt / 10)}
    a, b = runs[base_dt], runs[base_dt / 10]
    err = np.hypot(a["x"] - b["x"], a["y"] - b["y"])
    return {"max_m": float(err.max()), "final_m": float(err[-1]),
            "rms_m": float(np.sqrt(np.mean(err**2)))}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=360.0)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    cpu = pin_to_one_core()
    total, loop = time_cli(args.duration, args.repeats)
    base_dt = loop_config({}).sim.physics_dt
    err = step_error(args.duration, base_dt)
    print(f"lemniscate, {args.duration:g} s simulated, dynamic plant, pinned to CPU {cpu}, "
          f"{args.repeats} runs")
    print(f"simulation loop      median {statistics.median(loop):.3f} s  "
          f"real-time factor {args.duration / statistics.median(loop):.0f}x "
          f"(best {args.duration / min(loop):.0f}x)")
    print(f"whole wmr command    median {statistics.median(total):.3f} s  "
          f"real-time factor {args.duration / statistics.median(total):.0f}x "
          "(start-up, metrics and cross-track included)")
    print(f"plant step {base_dt * 1e3:g} ms vs {base_dt * 1e2:g} ms: position difference "
          f"max {err['max_m'] * 1e3:.4f} mm, rms {err['rms_m'] * 1e3:.4f} mm, "
          f"final {err['final_m'] * 1e3:.4f} mm")
    return 0


if __name__ == "__main__":
    sys.exit(main())
