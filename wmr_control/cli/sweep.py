"""``wmr sweep`` and ``wmr tune``: the thin commands over ``sim.sweep`` and ``sim.tune``."""

from __future__ import annotations

import argparse
import io
import math
import os
import sys
from collections.abc import Callable, Sequence
from typing import Any

from wmr_control.analysis.metrics import SETTLE_S
from wmr_control.analysis.plots import plot_sweep
from wmr_control.analysis.summary import format_summary, summary
from wmr_control.base.jit import load_blocks
from wmr_control.cli.parser import DEFAULT_METRIC
from wmr_control.cli.progress import Progress
from wmr_control.sim.pool import pool, stop_pool
from wmr_control.sim.sweep import (
    Prepared,
    SweepError,
    SweepSpec,
    metric_columns,
    prepare,
    prepare_all,
    reports_slip_of,
    run_sweep,
)
from wmr_control.sim.sweep_spec import SpecError, parse_grid, parse_random, points

PROGRESS_FROM_RUNS = 8  # sweeps of at least this many runs report progress and an ETA


def _spec(args: argparse.Namespace, trajectory: str | None = None,
          duration: float | None = None) -> SweepSpec:
    from wmr_control.cli.args import assignments, file_values, surface

    values = {**file_values(args.params_file), **assignments(args.set)}
    return SweepSpec(trajectory or args.trajectory,
                     duration if trajectory else args.duration, values, args.plant,
                     args.controller, args.dead_motor or "", args.drop_share,
                     assignments(args.plant_set), args.fault_seed,
                     getattr(args, "settle", None), surface(args.surface, args.params_file),
                     args.feedback)


def _check_floor(spec: SweepSpec, prepared: Sequence[Prepared]) -> None:
    """``--surface`` where no run's wheels slip would do nothing: refused."""
    from wmr_control.cli.args import refuse_idle_surface
    from wmr_control.sim.loop import plant_slips

    refuse_idle_surface(spec.surface, any(plant_slips(p.config, p.faults) for p in prepared))


def _check_metric(metric: str, duration: float, what: str, settle: float | None = None
                  ) -> None:
    """A metric undefined for runs of ``duration`` is refused up front, in one line."""
    from wmr_control.analysis.metrics import metric_problem

    problem = metric_problem(metric, duration, SETTLE_S if settle is None else settle)
    if problem:
        raise SpecError(f"{what}: {problem}")


def _workers(args: argparse.Namespace) -> int:
    if args.workers is not None and not 1 <= args.workers <= 1024:
        raise SpecError(f"--workers must be from 1 to 1024, got {args.workers}")
    return args.workers or os.cpu_count() or 1


def cmd_sweep(args: argparse.Namespace) -> int:
    from wmr_control.cli.args import refuse_idle
    from wmr_control.cli.outputs import NamedStream, check_outputs, json_bytes, write_output

    grid = [parse_grid(g) for g in args.grid]
    random = [parse_random(r) for r in args.random]
    if args.runs is not None and not random:
        raise SpecError("--runs goes with --random (a grid has its own size)")
    if not random:
        refuse_idle(args, ("seed",), "without --random (a grid draws nothing)")
    pts = points(grid, random, args.runs if args.runs is not None else 100, args.seed)
    if args.metric not in metric_columns(slip=True):
        raise SpecError(f"--metric {args.metric!r}: not a metric (the CSV's columns after "
                        f"'status', e.g. {DEFAULT_METRIC}, cross_track_max_m, energy_j)")
    spec = _spec(args)
    run = prepare(spec, pts[0])  # keys and fixed values first: one line naming the key
    _check_metric(args.metric, run.duration, "--metric", spec.settle)
    prepared = prepare_all(spec, pts)
    _check_floor(spec, prepared)
    columns = metric_columns(reports_slip_of(prepared))
    if args.metric not in columns:
        raise SpecError(f"--metric {args.metric}: no run's wheels slip (contact.model 0): add "
                        "--set contact.model=1 (or sweep it), or choose another metric")
    check_outputs(args.csv, args.json, args.plot)
    workers = _workers(args)
    quiet = args.quiet or len(pts) < PROGRESS_FROM_RUNS
    where = f"Dask at {args.dask}" if args.dask else f"{workers} processes"
    if not quiet:
        print(f"sweep: {len(pts)} runs of {args.trajectory} on {where}", file=sys.stderr)
    out = NamedStream(args.csv) if args.csv else None  # row by row: kept on Ctrl-C
    try:
        load_blocks()  # the one load step (a one-worker sweep runs here)
        with Progress(len(pts), "runs", "sweep", quiet=quiet) as bar:
            rows = run_sweep(spec, pts, out, workers, args.dask,
                             None if quiet else bar.update_to, prepared)
    except KeyboardInterrupt:
        if out is not None:
            out.close()
            print(f"wmr: interrupted: the finished runs are in {args.csv}", file=sys.stderr)
        else:
            print("wmr: interrupted", file=sys.stderr)
        return 130
    except SweepError as exc:
        kept = f"; the finished runs are in {args.csv}" if args.csv else ""
        raise SpecError(f"{exc}{kept}") from None
    finally:
        if out is not None and not out.closed:
            out.close()
    varied = list(pts[0])
    doc = summary(rows, varied, args.metric, columns)
    print(format_summary(doc))
    if args.csv:
        print(f"rows written to {args.csv}")
    if args.json:
        write_output(args.json, json_bytes(doc))
    if args.plot:
        buf = io.BytesIO()
        plot_sweep(rows, grid, random, args.metric, buf,
                   f"{args.trajectory} ({args.controller}): {args.metric}")
        write_output(args.plot, buf.getvalue())
        print(f"figure written to {args.plot}")
    return 0


def cmd_tune(args: argparse.Namespace) -> int:
    from wmr_control.cli.args import CliError
    from wmr_control.cli.outputs import check_outputs, json_bytes, write_output
    from wmr_control.sim.pool import dask_client
    from wmr_control.sim.tune import (
        COST_METRIC,
        DaskMap,
        Weights,
        check_budget,
        compare,
        format_comparison,
        params_yaml,
        parse_bound,
        tune,
    )

    bounds = [parse_bound(b) for b in args.bounds]
    if not bounds:
        raise CliError("tune needs at least one --bounds KEY=LO:HI")
    holdout_name = args.holdout or ("mixed" if args.trajectory != "mixed" else "lemniscate")
    if holdout_name == args.trajectory:
        raise CliError(f"--holdout {holdout_name}: the held-out path must differ from "
                       "--trajectory")
    spec = _spec(args)
    holdout = _spec(args, holdout_name, args.holdout_duration)
    runs = prepare(spec, {}), prepare(holdout, {})
    _check_floor(spec, runs)
    durations = runs[0].duration, runs[1].duration
    for name, value in (("--energy-weight", args.energy_weight),
                        ("--saturation-weight", args.saturation_weight)):
        if not (math.isfinite(value) and value >= 0):
            raise CliError(f"{name} must be a finite number >= 0, got {value}")
    if not (math.isfinite(args.diverge) and args.diverge > 0):
        raise CliError(f"--diverge must be a finite distance > 0 m, got {args.diverge}")
    if not 1 <= args.popsize <= 100:
        raise CliError(f"--popsize must be from 1 to 100, got {args.popsize}")
    weights = Weights(args.energy_weight, args.saturation_weight, args.diverge)
    check_budget(args.budget, args.popsize, len(bounds))
    _check_metric(COST_METRIC, durations[0], "the cost (--duration)")
    _check_metric(COST_METRIC, durations[1], "the cost (--holdout-duration)")
    check_outputs(args.output, args.json)
    closer: Callable[[], Any] | None = None
    if args.dask:
        client = dask_client(args.dask)
        mapper: Any = DaskMap(client)
        closer = client.close
    elif _workers(args) > 1:
        p = pool(_workers(args))
        mapper, closer = p.map, lambda: stop_pool(p)
    else:
        mapper = map
    try:
        print(f"tune: {', '.join(b.key for b in bounds)} on {args.trajectory}, at most "
              f"{args.budget} runs", file=sys.stderr)
        load_blocks()
        generations = check_budget(args.budget, args.popsize, len(bounds))
        with Progress(generations, "generations", "tune", quiet=args.quiet) as bar:
            result = tune(spec, bounds, args.budget, weights, args.popsize, args.seed,
                          mapper if mapper is not map else 1, progress=bar.update_to)
        rows = compare(spec, holdout, result, weights, mapper)
    finally:
        if closer is not None:
            closer()
    print(f"{result.runs} runs in {result.wall_time:.1f} s ({result.generations} generations)")
    for key in result.keys:
        print(f"  {key}: {result.start[key]:.6g} -> {result.tuned[key]:.6g}")
    print(format_comparison(rows))
    if not (math.isfinite(result.cost) and math.isfinite(result.start_cost)):
        raise CliError(f"the cost is not finite ({result.start_cost:.6g} m -> "
                       f"{result.cost:.6g} m): no params file written")
    note = (f"wmr tune on {args.trajectory}: cost {result.start_cost:.6g} m -> "
            f"{result.cost:.6g} m in {result.runs} runs\n"
            "use: wmr simulate/bringup --params-file FILE, or the nodes' --ros-args "
            "--params-file FILE")
    write_output(args.output, params_yaml(result.tuned, note).encode())
    print(f"params file written to {args.output}")
    if args.json:
        write_output(args.json, json_bytes({
            "keys": list(result.keys), "start": result.start, "tuned": result.tuned,
            "start_cost": result.start_cost, "cost": result.cost, "runs": result.runs,
            "generations": result.generations, "wall_time_s": result.wall_time,
            "comparison": rows}))
    return 0
