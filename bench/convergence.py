#!/usr/bin/env python3
"""The region-of-attraction figure of docs/convergence.md: every path, starts over heading
error x lateral offset, the paper's law with its references scaled as one (before the catch-up
bound) beside the law as it is now and its two heading-goal variants. Prints one line per map
and writes the figure.

Run: .venv/bin/python bench/convergence.py [--output docs/convergence.png] [--headings 24]
     [--offsets -1:1:9] [--workers N]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np

from wmr_control.cli.convergence import map_line, parse_axis, plot_maps
from wmr_control.paths.reference import PATHS
from wmr_control.sim.convergence import VARIANTS, MapSpec, run_map

COLUMNS = {"scaled as one": {"fbl.catch_up_share": 0.0}, **VARIANTS}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--output", default="docs/convergence.png")
    parser.add_argument("--headings", type=int, default=24)
    parser.add_argument("--offsets", default="-1:1:9")
    parser.add_argument("--workers", type=int)
    args = parser.parse_args()
    headings = tuple(np.linspace(-math.pi, math.pi, args.headings + 1)[:-1])
    offsets = parse_axis("--offsets", args.offsets, 100.0)
    start = time.perf_counter()
    results = []
    for trajectory in sorted(PATHS):
        for label, values in COLUMNS.items():
            spec = MapSpec(trajectory, values, headings, offsets)
            reference, starts = run_map(spec, args.workers)
            results.append((trajectory, label, reference, starts))
            print(map_line(trajectory, label, reference, starts), flush=True)
    with open(args.output, "wb") as out:
        plot_maps(results, out)
    runs = sum(1 + len(s) for *_, s in results)
    print(f"{runs} runs of 60 s in {time.perf_counter() - start:.0f} s; figure: {args.output}")


if __name__ == "__main__":
    main()
