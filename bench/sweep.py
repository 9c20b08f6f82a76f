"""Sweep throughput on 1 and 2 cores, and a tune run's budget and wall time (issue 14).

Prints runs per second of ``wmr sweep``'s engine (``sweep.run_sweep``: a process pool of
``--workers`` processes) on the same grid, the speed-up with 2, and one ``wmr tune`` of the
paper's FBL gains (K_l, K_theta, rho) on the lemniscate (budget, wall time, paper vs tuned
on it and on the held-out mixed path). ``--figure FILE`` also writes the README's sweep figure.
"""

from __future__ import annotations

import argparse
import os
import threading
import time

from wmr_control.analysis.plots import plot_sweep
from wmr_control.sim.pool import pool
from wmr_control.sim.sweep import SweepSpec, run_sweep
from wmr_control.sim.sweep_spec import parse_grid, points
from wmr_control.sim.tune import Weights, compare, format_comparison, parse_bound, tune


class CpuMeter:
    """CPU time of this process and of every process below it (the pool's workers are the
    fork server's children), sampled every 0.1 s while a sweep runs (psutil, a dependency of
    distributed)."""

    def __init__(self) -> None:
        import psutil

        self.me = psutil.Process()
        self.seen: dict[int, float] = {}
        self.done = threading.Event()
        self.thread = threading.Thread(target=self._sample, daemon=True)

    def _sample(self) -> None:
        while not self.done.wait(0.1):
            for p in self.me.children(recursive=True):
                try:
                    t = p.cpu_times()
                    self.seen[p.pid] = t.user + t.system
                except Exception:  # noqa: BLE001 - a worker that just ended
                    pass

    def __enter__(self) -> CpuMeter:
        t = self.me.cpu_times()
        self.own = t.user + t.system
        self.thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.done.set()
        self.thread.join()
        t = self.me.cpu_times()
        self.seconds = t.user + t.system - self.own + sum(self.seen.values())


def throughput(workers: int, spec: SweepSpec, pts: list) -> tuple[float, float, float, list]:
    """Runs per wall second and per CPU second with ``workers`` processes pinned to as many
    cores, and the wall time to the first finished row (the pool's start-up plus one run)."""
    cores = sorted(os.sched_getaffinity(0))
    os.sched_setaffinity(0, cores[:workers])  # the pool's processes inherit it
    first: list[float] = []
    try:
        start = time.perf_counter()
        with CpuMeter() as cpu:
            rows = run_sweep(spec, pts, workers=workers, progress=lambda done: first.append(
                time.perf_counter()) if not first else None)
        wall = time.perf_counter() - start
        return len(pts) / wall, len(pts) / cpu.seconds, first[0] - start, rows
    finally:
        os.sched_setaffinity(0, cores)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--runs-grid", type=int, default=16,
                    help="values per grid axis (16: 256 runs, enough to amortise the pool's "
                    "~1 s start-up)")
    ap.add_argument("--duration", type=float, default=60.0, help="s of each sweep run")
    ap.add_argument("--budget", type=int, default=91, help="runs of the tune")
    ap.add_argument("--tune-duration", type=float, default=90.0)
    ap.add_argument("--figure", help="write the sweep's heat map here (docs/sweep.png)")
    ap.add_argument("--no-tune", action="store_true", help="the throughput only")
    args = ap.parse_args()

    n = args.runs_grid
    grid = [parse_grid(f"fbl.k_theta=-120:-10:{n}"), parse_grid(f"fbl.rho=0.01:0.15:{n}")]
    spec = SweepSpec("lemniscate", duration=args.duration)
    pts = points(grid)
    print(f"sweep: {len(pts)} runs of the lemniscate, {args.duration:g} s each, grid "
          f"{' x '.join(a.key for a in grid)} (load average before: {os.getloadavg()[0]:.2f})")
    rates = {}
    rows = []
    for workers in (1, 2):
        rates[workers], per_cpu, first, rows = throughput(workers, spec, pts)
        print(f"  {workers} core{'s' if workers > 1 else ''}: {rates[workers]:.3g} runs/s "
              f"({rates[workers] * args.duration:.0f} simulated s per wall s; "
              f"{per_cpu:.3g} runs per CPU second; first row after {first:.2f} s"
              f"{', in this process' if workers == 1 else ', the pool started'})")
    print(f"  speed-up with 2 cores: {rates[2] / rates[1]:.2f}x (load average after: "
          f"{os.getloadavg()[0]:.2f}; other processes' load takes cores from the pool)")
    if args.figure:
        plot_sweep(rows, grid, [], "cross_track_rms_settled_m", args.figure,
                   f"lemniscate, {args.duration:g} s: settled RMS cross-track [m]")
        print(f"  figure written to {args.figure}")

    if args.no_tune:
        return
    tspec = SweepSpec("lemniscate", duration=args.tune_duration)
    holdout = SweepSpec("mixed")
    bounds = [parse_bound("fbl.k_l=-200:-5"), parse_bound("fbl.k_theta=-200:-5"),
              parse_bound("fbl.rho=0.01:0.2")]
    with pool(2) as p:
        result = tune(tspec, bounds, args.budget, Weights(), popsize=5, seed=1, workers=p.map)
        table = compare(tspec, holdout, result, Weights(), p.map)
    print(f"tune: fbl.k_l, fbl.k_theta, fbl.rho on the lemniscate ({args.tune_duration:g} s), "
          f"budget {args.budget}: {result.runs} runs in {result.wall_time:.1f} s on 2 cores "
          f"({result.generations} generations)")
    for key in result.keys:
        print(f"  {key}: {result.start[key]:.4g} -> {result.tuned[key]:.4g}")
    print(format_comparison(table))


if __name__ == "__main__":
    main()
