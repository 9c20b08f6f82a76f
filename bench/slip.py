#!/usr/bin/env python3
"""Benchmark the slipping plant (``contact.model: 1``) in the compiled loop, on one CPU.

Prints, for the 360 s lemniscate under the paper's FBL + PID: the loop's real-time factor
(``run_closed_loop``'s wall time, medians of ``--repeats``, rigid and slip interleaved) for
the rigid plant, the slipping one on the default floor, at mu = 0.2 and with a low-friction
patch across the path; and the slipping plant's sub-step error: the final position against the
same run with sub-steps ten times shorter (the largest position difference over the run, closed
loop at mu 0.8 and 0.2, and open loop: 8 s of full-voltage start, turns and a spin at mu 0.2).

Run: .venv/bin/python bench/slip.py [--repeats N]
"""

from __future__ import annotations

import argparse
import statistics

import numpy as np
from processes import pin_to_one_core

import wmr_control.model.plant as plant_module
from wmr_control.model.contact import parse_surface
from wmr_control.model.plant import DynamicPlant
from wmr_control.model.robot import RobotParams
from wmr_control.paths.reference import make_path
from wmr_control.sim.config import loop_config
from wmr_control.sim.loop import run_closed_loop

DURATION = 360.0
CASES = {
    "rigid (contact.model 0)": ({}, ""),
    "slip, mu 0.8": ({"contact.model": 1}, ""),
    "slip, mu 0.2": ({"contact.model": 1, "contact.friction": 0.2}, ""),
    "slip, mu 0.1 patch x 1..2 m": ({"contact.model": 1}, "friction=0.1 x=1:2"),
}


def run(keys: dict, surface: str) -> tuple[float, np.ndarray]:
    """(loop wall time [s], the positions (n, 2)) of one run."""
    result = run_closed_loop(make_path("lemniscate"),
                             loop_config(keys, surface=parse_surface(surface)), DURATION)
    return result.wall_time, np.column_stack([result.series["x"], result.series["y"]])


def open_loop(friction: float) -> np.ndarray:
    """Positions of 8 s of voltages alone: a full-voltage start, turns, a spin."""
    plant = DynamicPlant(RobotParams().replace({"contact.model": 1, "contact.friction": friction}),
                         0.005)
    out = []
    for k in range(1600):
        t = k * 0.005
        plant.advance(*((48, 48) if t < 2 else (40, 12) if t < 4 else (10, 40) if t < 6
                        else (-20, 20)), 0.005)
        out.append((plant.state.pose.x, plant.state.pose.y))
    return np.array(out)


def _largest(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.hypot(*(a - b).T).max())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    cpu = pin_to_one_core()
    print(f"pinned to CPU {cpu}; the 360 s lemniscate, FBL + PID, loop wall time "
          f"(median of {args.repeats}, interleaved)")
    for keys, surface in CASES.values():  # warm: compile or load every block once
        run_closed_loop(make_path("lemniscate"),
                        loop_config(keys, surface=parse_surface(surface)), 1.0)
    walls: dict[str, list[float]] = {name: [] for name in CASES}
    for _ in range(args.repeats):
        for name, (keys, surface) in CASES.items():
            walls[name].append(run(keys, surface)[0])
    for name, times in walls.items():
        wall = statistics.median(times)
        print(f"  {name:30s} {wall * 1e3:8.1f} ms   {DURATION / wall:8.0f}x real time")
    traces = []
    for _ in range(2):
        traces.append([run({"contact.model": 1}, "")[1],
                       run({"contact.model": 1, "contact.friction": 0.2}, "")[1],
                       open_loop(0.2)])
        plant_module.MAX_SUBSTEP /= 10
        plant_module.compiled_plant.cache_clear()
    coarse, fine = traces
    print("sub-step error, 1 ms against 0.1 ms sub-steps, largest position difference: "
          f"closed loop mu 0.8 {_largest(coarse[0], fine[0]) * 1e3:.3g} mm, mu 0.2 "
          f"{_largest(coarse[1], fine[1]) * 1e3:.3g} mm; open loop mu 0.2 "
          f"{_largest(coarse[2], fine[2]) * 1e3:.3g} mm")


if __name__ == "__main__":
    main()
