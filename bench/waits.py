#!/usr/bin/env python3
"""What a user waits for, every figure in one run, each beside its floor (issue 26).

1. ``wmr simulate --trajectory lemniscate --duration 360 --json F`` (warm), whole command,
   median of ``--repeats`` fresh processes, on the blocks compiled ahead of time (the set-up's
   module) and on numba's cache (``WMR_CONTROL_AOT=0``), alternating with its floors: the
   interpreter alone in this venv (``python -c pass``), numpy's import, numba's import, and
   numba's import plus one cached ``@njit`` function loaded and called (what any program on
   numba's cache pays). Then where the command's time goes, measured inside one process (the
   same calls as ``wmr simulate``).
2. ``wmr --help`` and ``wmr simulate --help``, medians.
3. Sweep throughput, ``bench/sweep.py``'s grid (256 runs of 60 s on the lemniscate): on one core
   and on two, simulated seconds per wall second, whole sweep and steady (after the first row,
   i.e. without the pool's start-up); then a Monte Carlo of ``--monte-carlo`` short runs (5 s of
   the mixed path, the FBL gains drawn at random) on two cores, its wall time and per run.
4. ``wmr bringup --lockstep`` against its rclpy floors (``bench/graph.py``: the same hops, no
   computation): with the monitor on serialized messages, and like for like, every subscriber
   on serialized messages as bringup's; ``--pairs`` interleaved rounds, the median ratios.

Before and after: the time of a fixed pure-Python loop, the shared machine's own speed then
(it varied by half within an hour here).

Run: .venv/bin/python bench/waits.py [--repeats 7] [--pairs 3] [--lockstep-seconds 60]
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

from processes import ROOT, executable

FLOOR_NUMBA = """
import numba
@numba.njit("f8(f8)", cache=True)
def f(x):
    return x + 1.0
f(1.0)
"""

# The phases of one `wmr simulate` run, in one process (cli.simulate's own calls, timed).
PHASES = """
import json, sys, time
t0 = time.perf_counter()
import wmr_control.cli.main as cli
import wmr_control.cli.simulate as simulate
t1 = time.perf_counter()
from wmr_control.base import ahead
ahead.ahead_module()
t2 = time.perf_counter()
spent = {"run": 0.0, "loop": 0.0, "metrics": 0.0, "outputs": 0.0}
def timed(name, f, loop=False):
    def g(*a, **k):
        t = time.perf_counter()
        r = f(*a, **k)
        spent[name] += time.perf_counter() - t
        if loop:
            spent["loop"] += r.wall_time
        return r
    return g
simulate.run_closed_loop = timed("run", simulate.run_closed_loop, loop=True)
simulate.run_metrics = timed("metrics", simulate.run_metrics)
simulate.report = timed("outputs", simulate.report)
cli.main(["simulate", "--trajectory", "lemniscate", "--duration", "360", "--quiet", "--json",
          sys.argv[1]])
t3 = time.perf_counter()
print(json.dumps({"imports": t1 - t0, "blocks": t2 - t1, "command": t3 - t2,
                  "inside": t3 - t0, "numba": "numba" in sys.modules,
                  "scipy": "scipy" in sys.modules, **spent}))
"""


def wall(cmd: list[str], env: dict[str, str] | None = None) -> float:
    start = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    return time.perf_counter() - start


def median(xs: list[float]) -> float:
    return statistics.median(xs)


def simulate_figures(repeats: int) -> None:
    wmr = executable("wmr")
    with tempfile.TemporaryDirectory() as tmp:
        out = str(Path(tmp) / "m.json")
        run = [wmr, "simulate", "--trajectory", "lemniscate", "--duration", "360", "--json", out]
        jit = {**os.environ, "WMR_CONTROL_AOT": "0"}
        wall(run)  # warm: the hold memo written (a fresh clone's first run writes it)
        wall(run, jit)  # numba's cache warm too
        floors: dict[str, list[float]] = {"command": [], "command_jit": [], "python": [],
                                          "numpy": [], "numba": [], "numba_cached": []}
        with tempfile.TemporaryDirectory() as cache:
            env = {**os.environ, "NUMBA_CACHE_DIR": cache}
            floor = Path(cache) / "floor.py"  # numba caches a function of a file only
            floor.write_text(FLOOR_NUMBA)
            wall([sys.executable, str(floor)], env)  # its cache written
            for _ in range(repeats):  # alternating: the machine's load changes from run to run
                floors["command"].append(wall(run))
                floors["command_jit"].append(wall(run, jit))
                floors["python"].append(wall([sys.executable, "-c", "pass"]))
                floors["numpy"].append(wall([sys.executable, "-c", "import numpy"]))
                floors["numba"].append(wall([sys.executable, "-c", "import numba"]))
                floors["numba_cached"].append(wall([sys.executable, str(floor)], env))
        phases = []
        for _ in range(repeats):
            start = time.perf_counter()
            text = subprocess.run([sys.executable, "-c", PHASES, out], check=True,
                                  capture_output=True, text=True).stdout
            total = time.perf_counter() - start
            inside = json.loads(text.splitlines()[-1])  # after the command's own printout
            phases.append({**inside, "start": total - inside["inside"]})
    m = {k: median(v) for k, v in floors.items()}
    print(f"1. wmr simulate --trajectory lemniscate --duration 360 --json F (warm), median of "
          f"{repeats}, alternating with its floors:")
    print(f"   whole command {m['command']:.2f} s on the blocks compiled ahead of time, "
          f"{m['command_jit']:.2f} s on numba's cache (WMR_CONTROL_AOT=0)")
    print(f"   floors: python -c pass {m['python']:.2f} s | import numpy {m['numpy']:.2f} s | "
          f"import numba {m['numba']:.2f} s | numba + one cached function "
          f"{m['numba_cached']:.2f} s (the floor of a program on numba's cache)")
    p = {k: median([ph[k] for ph in phases]) for k in phases[0] if k not in ("numba", "scipy")}
    setup = p["run"] - p["loop"]
    print(f"   inside one run (medians): interpreter start and exit {p['start']:.2f} s, the "
          f"command's imports {p['imports']:.2f} s, the blocks' module found and loaded "
          f"{p['blocks']:.3f} s, the run's set-up (its plant's hold, the carrot's samples) "
          f"{setup:.3f} s, the loop {p['loop']:.3f} s, metrics {p['metrics']:.3f} s, printing "
          f"and JSON {p['outputs']:.3f} s; numba imported: "
          f"{any(ph['numba'] for ph in phases)}, scipy: {any(ph['scipy'] for ph in phases)}")


def help_figures(repeats: int) -> None:
    wmr = executable("wmr")
    top = median([wall([wmr, "--help"]) for _ in range(repeats)])
    sub = median([wall([wmr, "simulate", "--help"]) for _ in range(repeats)])
    python = median([wall([sys.executable, "-c", "pass"]) for _ in range(repeats)])
    print(f"2. wmr --help {top:.3f} s, wmr simulate --help {sub:.3f} s (python -c pass "
          f"{python:.3f} s), medians of {repeats}")


def sweep_figures() -> None:
    sys.path.insert(0, str(ROOT / "bench"))
    from sweep import throughput

    from wmr_control.sim.sweep import SweepSpec
    from wmr_control.sim.sweep_spec import parse_grid, points

    grid = [parse_grid("fbl.k_theta=-120:-10:16"), parse_grid("fbl.rho=0.01:0.15:16")]
    spec = SweepSpec("lemniscate", duration=60.0)
    pts = points(grid)
    rates = {}
    print(f"3. sweep: {len(pts)} runs of the lemniscate, 60 s each (bench/sweep.py's grid):")
    for workers in (1, 2):
        start = time.perf_counter()
        runs_per_s, _, first, _ = throughput(workers, spec, pts)
        whole = time.perf_counter() - start
        steady = (len(pts) - 1) * 60.0 / max(whole - first, 1e-9)
        rates[workers] = (runs_per_s * 60.0, steady)
        print(f"   {workers} core{'s' if workers > 1 else ''}: {runs_per_s * 60:.0f} simulated s "
              f"per wall s (first row after {first:.2f} s); steady {steady:.0f}"
              + (f" = {steady / workers:.0f} per core" if workers > 1 else ""))
    print(f"   speed-up with 2 cores: {rates[2][0] / rates[1][0]:.2f}x whole sweep, "
          f"{rates[2][1] / rates[1][1]:.2f}x steady")


def monte_carlo_figures(runs: int) -> None:
    sys.path.insert(0, str(ROOT / "bench"))
    from sweep import throughput

    from wmr_control.sim.sweep import SweepSpec
    from wmr_control.sim.sweep_spec import parse_random, points

    pts = points(random=[parse_random("fbl.k_l=uniform:-80:-10"),
                         parse_random("fbl.k_theta=uniform:-120:-20")], runs=runs, seed=1)
    start = time.perf_counter()
    runs_per_s, _, first, rows = throughput(2, SweepSpec("mixed", duration=5.0), pts)
    whole = time.perf_counter() - start
    ok = sum(r["status"] == "ok" for r in rows)
    print(f"   Monte Carlo, {runs} runs of 5 s (mixed path, k_l and k_theta drawn), 2 cores: "
          f"{whole:.1f} s ({1e3 * whole / runs:.2f} ms a run, {runs_per_s * 5:.0f} simulated s "
          f"per wall s; first row after {first:.2f} s), {ok} ok")


def lockstep_figures(pairs: int, seconds: float) -> None:
    sys.path.insert(0, str(ROOT / "bench"))
    from graph import lockstep_floor, lockstep_one_process

    ratios: dict[str, list[float]] = {"monitor": [], "same": []}
    print(f"4. wmr bringup --lockstep ({seconds:g} s of the lemniscate) against its rclpy "
          f"floors, {pairs} interleaved rounds:")
    for k in range(pairs):
        monitor = lockstep_floor(seconds, raw_monitor=True)
        same = lockstep_floor(seconds, raw_monitor=True, raw_nodes=True)
        one = lockstep_one_process(seconds)
        ratios["monitor"].append(one / monitor)
        ratios["same"].append(one / same)
        print(f"   round {k + 1}: bringup {one:.2f} simulated s per wall s; floor with the "
              f"monitor on serialized messages {monitor:.2f} ({100 * one / monitor:.0f} %), "
              f"like for like, every subscriber on serialized messages {same:.2f} "
              f"({100 * one / same:.0f} %)", flush=True)
    print(f"   medians: {100 * median(ratios['monitor']):.0f} % of the floor with the monitor on "
          f"serialized messages, {100 * median(ratios['same']):.0f} % of the like-for-like floor")


def reference_loop() -> float:
    """Seconds of a fixed pure-Python loop (10^7 additions): the shared machine's own speed at
    the time, so that runs on different days (or hours) can be compared."""
    start = time.perf_counter()
    total = 0
    for i in range(10_000_000):
        total += i
    return time.perf_counter() - start


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--pairs", type=int, default=3)
    ap.add_argument("--lockstep-seconds", type=float, default=60.0)
    ap.add_argument("--monte-carlo", type=int, default=10000, help="runs of the Monte Carlo")
    ap.add_argument("--skip", action="append", default=[], choices=("simulate", "help",
                                                                     "sweep", "lockstep"))
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f}, {os.cpu_count()} cores; the reference loop "
          f"{reference_loop():.2f} s", flush=True)
    if "simulate" not in args.skip:
        simulate_figures(args.repeats)
    if "help" not in args.skip:
        help_figures(args.repeats)
    if "sweep" not in args.skip:
        sweep_figures()
        monte_carlo_figures(args.monte_carlo)
    if "lockstep" not in args.skip:
        lockstep_figures(args.pairs, args.lockstep_seconds)
    print(f"load average {os.getloadavg()[0]:.2f}; the reference loop {reference_loop():.2f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
