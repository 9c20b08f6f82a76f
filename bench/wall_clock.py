#!/usr/bin/env python3
"""The wall-clock graph's tracking, measured: how often it holds, with and without load.

Runs the in-process graph on the wall clock (``wmr bringup`` without ``--lockstep``) on the
circle for 3 s, N times, and prints per run the largest |e_l| after 1.5 s, the longest gap
between samples and whether a wheel-speed reference was limited; then the share of runs that
tracked within 2 cm. ``--hogs K`` keeps K cores busy meanwhile (the load check's load).

The paper's gains have a delay margin of one 5 ms period (test_convergence.py): a run tracks
only while the graph answers each sample within its period, so this is a measurement, not a
test.

Run: .venv/bin/python bench/wall_clock.py [--runs 10] [--hogs 1]
"""

from __future__ import annotations

import argparse
import subprocess
import sys

import numpy as np

from wmr_control.nodes.harness import run_bringup

TRACKING_M = 0.02  # |e_l| after 1.5 s that counts as tracking (the lockstep run: < 1e-4 m)


def one_run() -> tuple[float, float, bool]:
    s = run_bringup("circle", 3.0, lockstep=False).series
    late = s["t"] > s["t"][0] + 1.5
    return (float(np.max(np.abs(s["e_l"][late]))), float(np.max(np.diff(s["t"]))),
            bool(np.any(s["ref_limited"][late])))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--hogs", type=int, default=0, help="cores kept busy meanwhile")
    args = parser.parse_args()
    hogs = [subprocess.Popen([sys.executable, "-c", "while True: pass"])
            for _ in range(args.hogs)]
    tracked = 0
    try:
        for k in range(args.runs):
            error, gap, limited = one_run()
            tracked += error < TRACKING_M
            print(f"run {k + 1}: max |e_l| after 1.5 s {error:.4f} m, longest sample gap "
                  f"{gap * 1e3:.0f} ms, limited {'yes' if limited else 'no'}", flush=True)
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
    print(f"tracked within {TRACKING_M * 100:.0f} cm: {tracked} of {args.runs} runs "
          f"({args.hogs} core(s) kept busy)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
