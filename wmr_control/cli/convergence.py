"""``wmr convergence``: the region-of-attraction map over :mod:`convergence`, as text, CSV,
JSON and a figure; exit status 1 when a start does not converge."""

from __future__ import annotations

import argparse
import csv
import dataclasses
import io
import math
import os
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from wmr_control.base.jit import load_blocks
from wmr_control.base.spec import ParameterError
from wmr_control.paths.reference import PATHS
from wmr_control.sim.convergence import (
    LIMITED_SHARE,
    RATIO,
    VARIANTS,
    MapSpec,
    StartResult,
    check_map,
    run_map,
    summarise,
)

Result = tuple[str, str, StartResult, list[StartResult]]
PLOT_FORMATS = ("png", "pdf", "svg")  # --plot: by the file's suffix


def parse_axis(option: str, text: str, limit: float) -> tuple[float, ...]:
    """``LO:HI:N`` (N values, ends included) or a single value."""
    parts = text.split(":")
    try:
        numbers = [float(p) for p in parts]
    except ValueError:
        raise ParameterError(f"{option} {text!r}: expected LO:HI:N or one number") from None
    if len(numbers) == 1:
        numbers = [numbers[0], numbers[0], 1.0]
    if len(numbers) != 3 or not all(math.isfinite(v) for v in numbers):
        raise ParameterError(f"{option} {text!r}: expected LO:HI:N or one number")
    lo, hi, n = numbers
    if n != int(n) or not 1 <= n <= 200 or (n > 1 and not lo < hi) or (n == 1 and lo != hi):
        raise ParameterError(f"{option} {text!r}: N a whole number from 1 to 200, LO < HI "
                             "(or LO = HI with N = 1)")
    if max(abs(lo), abs(hi)) > limit:
        raise ParameterError(f"{option} {text!r}: at most {limit:g} m from the path's start")
    return tuple(float(v) for v in np.linspace(lo, hi, int(n)))


def cmd_convergence(args: argparse.Namespace) -> int:
    from wmr_control.cli.args import assignments, file_values, refuse_idle_surface, surface
    from wmr_control.cli.outputs import check_outputs, json_bytes, write_output
    from wmr_control.sim.config import loop_config
    from wmr_control.sim.loop import plant_slips

    if args.workers is not None and not 1 <= args.workers <= 1024:
        raise ParameterError(f"--workers must be from 1 to 1024, got {args.workers}")
    if not 2 <= args.headings <= 720:
        raise ParameterError(f"--headings must be from 2 to 720, got {args.headings}")
    headings = tuple(float(h) for h in np.linspace(-math.pi, math.pi, args.headings + 1)[:-1])
    offsets = parse_axis("--offsets", args.offsets, 100.0)
    alongs = parse_axis("--along", args.along, 100.0)
    values = {**file_values(args.params_file), **assignments(args.set)}
    patches = surface(args.surface, args.params_file)
    trajectories = args.trajectory or sorted(PATHS)
    variants = args.variant or (list(VARIANTS) if args.controller == "fbl" else ["paper"])
    if args.controller != "fbl" and variants != ["paper"]:
        raise ParameterError("--variant is for --controller fbl (the baselines have none)")
    check_outputs(args.csv, args.json, args.plot)
    if args.plot and os.path.splitext(args.plot)[1][1:].lower() not in PLOT_FORMATS:
        raise ParameterError(f"--plot {args.plot}: name a {', '.join(PLOT_FORMATS)} file")
    specs = []
    for trajectory in trajectories:
        for variant in variants:
            try:
                specs.append((trajectory, variant, MapSpec(
                    trajectory, {**values, **VARIANTS[variant]}, headings, offsets, alongs,
                    args.duration, args.window, args.controller, surface=patches,
                    feedback=args.feedback)))
            except ValueError as exc:
                raise ParameterError(str(exc)) from None
    for _, _, spec in specs:  # every key and the run's cost first: one line, no run started
        check_map(spec)
    refuse_idle_surface(patches, plant_slips(loop_config(values)))
    total = len(specs) * (1 + len(headings) * len(offsets) * len(alongs))
    if not args.quiet:
        print(f"convergence: {total} runs of {args.duration:g} s", file=sys.stderr)
    results: list[Result] = []
    failed = 0
    for trajectory, variant, spec in specs:
        load_blocks()  # here, not in each worker's first run (the pool's server loads a run's)
        reference, starts = run_map(spec, args.workers)
        results.append((trajectory, variant, reference, starts))
        failed += sum(not r.converged for r in starts)
        print(map_line(trajectory, variant, reference, starts), flush=True)
    if args.csv:
        write_output(args.csv, _csv_bytes(results))
        print(f"rows written to {args.csv}")
    if args.json:
        doc = {"window_s": args.window, "duration_s": args.duration, "ratio": RATIO,
               "limited_share": LIMITED_SHARE,
               "maps": [{"trajectory": t, "variant": v, **summarise(ref, rows)}
                        for t, v, ref, rows in results]}
        write_output(args.json, json_bytes(doc))
        print(f"summary written to {args.json}")
    if args.plot:
        buf = io.BytesIO()
        plot_maps(results, buf, os.path.splitext(args.plot)[1][1:].lower())
        write_output(args.plot, buf.getvalue())
        print(f"figure written to {args.plot}")
    starts = sum(len(rows) for *_, rows in results)
    if failed:
        print(f"FAIL: {failed} of {starts} starts did not converge")
        return 1
    print(f"ok: all {starts} starts converged")
    return 0


def map_line(trajectory: str, variant: str, reference: StartResult,
          starts: Sequence[StartResult]) -> str:
    s = summarise(reference, starts)
    return (f"{trajectory:>10} {variant:<9} {s['converged']:>4}/{s['starts']} converge; "
            f"median |e_l| on the path {s['on_path_e_l_median_m']:.3g} m, worst start "
            f"{s['worst_e_l_median_m']:.3g} m, limited at most "
            f"{100 * s['worst_limited_share']:.3g} %; settled by {s['latest_settled_s']:.3g} s")


def _csv_bytes(results: Sequence[Result]) -> bytes:
    out = io.StringIO()
    names = [f.name for f in dataclasses.fields(StartResult)]
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(["trajectory", "variant", "on_path", *names])
    for trajectory, variant, reference, starts in results:
        for on_path, r in ((1, reference), *((0, s) for s in starts)):
            writer.writerow([trajectory, variant, on_path,
                             *(repr(float(v)) if isinstance(v, float) else v
                               for v in dataclasses.astuple(r))])
    return out.getvalue().encode()


def plot_maps(results: Sequence[Result], out: Any, fmt: str = "png") -> None:
    """One panel per path and variant: heading x lateral offset (the first ``along``),
    coloured by log10 of the window's median |e_l| over the on-path start's; a white ring
    sized by the share of limited samples in the window, a red cross where a start did not
    converge."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    trajectories = list(dict.fromkeys(t for t, *_ in results))
    variants = list(dict.fromkeys(v for _, v, *_ in results))
    fig, axes = plt.subplots(len(trajectories), len(variants), squeeze=False,
                             figsize=(3.2 * len(variants) + 1.2, 2.2 * len(trajectories) + 0.6),
                             sharex=True, sharey=True)
    image = None
    for trajectory, variant, reference, starts in results:
        ax = axes[trajectories.index(trajectory)][variants.index(variant)]
        first = [s for s in starts if s.along == starts[0].along]
        headings = sorted({s.heading for s in first})
        offsets = sorted({s.offset for s in first})
        grid = np.full((len(offsets), len(headings)), np.nan)
        floor = max(reference.e_l_median, 1e-12)
        for s in first:
            ratio = s.e_l_median / floor if s.status == "ok" else 1e12
            grid[offsets.index(s.offset), headings.index(s.heading)] = np.log10(
                max(ratio, 1e-3))
        image = ax.imshow(grid, origin="lower", aspect="auto", cmap="viridis", vmin=0, vmax=6,
                          extent=_extent(headings, offsets), interpolation="nearest")
        for s in first:
            if s.limited_share > 0.0:  # a ring sized by the share of limited samples
                ax.plot(s.heading, s.offset, "o", ms=2 + 8 * s.limited_share, mfc="none",
                        mec="w", mew=0.8)
            if not s.converged:
                ax.plot(s.heading, s.offset, "rx", ms=5, mew=1.5)
        bad = sum(not s.converged for s in starts)
        ax.set_title(f"{trajectory}, {variant}: {len(starts) - bad}/{len(starts)}", fontsize=9)
        if variants.index(variant) == 0:
            ax.set_ylabel("offset [m]")
        if trajectories.index(trajectory) == len(trajectories) - 1:
            ax.set_xlabel("heading error [rad]")
    if image is not None:
        bar = fig.colorbar(image, ax=axes, shrink=0.8)
        bar.set_label("log10(median |e_l| / on-path), last window")
    fig.savefig(out, format=fmt, dpi=90)
    plt.close(fig)


def _extent(headings: Sequence[float], offsets: Sequence[float]) -> list[float]:
    def edges(values: Sequence[float]) -> tuple[float, float]:
        if len(values) == 1:
            return values[0] - 0.5, values[0] + 0.5
        step = (values[-1] - values[0]) / (len(values) - 1)
        return values[0] - step / 2, values[-1] + step / 2
    return [*edges(headings), *edges(offsets)]
