"""``wmr sweep`` and ``wmr tune``: the thin commands over ``sim.sweep`` and ``sim.tune``."""

from __future__ import annotations

import argparse
import io
import math
import os
import sys
from collections.abc import Callable
from typing import Any

from wmr_control.analysis.metrics import SETTLE_S
from wmr_control.analysis.plots import plot_sweep
from wmr_control.analysis.summary import format_summary, summary
from wmr_control.base.jit import load_blocks
from wmr_control.cli.progress import Progress
from wmr_control.control.outer_laws import CONTROLLERS
from wmr_control.paths.reference import PATHS
from wmr_control.sim.pool import pool, stop_pool
from wmr_control.sim.sweep import SweepError, SweepSpec, metric_columns, prepare, run_sweep
from wmr_control.sim.sweep_spec import SpecError, parse_grid, parse_random, points

DEFAULT_METRIC = "cross_track_rms_settled_m"  # one of sim.sweep.metric_columns() (tested)
PROGRESS_FROM_RUNS = 8  # sweeps of at least this many runs report progress and an ETA


def _spec(args: argparse.Namespace, trajectory: str | None = None,
          duration: float | None = None) -> SweepSpec:
    from wmr_control.cli.args import assignments, file_values

    values = {**file_values(args.params_file), **assignments(args.set)}
    return SweepSpec(trajectory or args.trajectory,
                     duration if trajectory else args.duration, values, args.plant,
                     args.controller, args.dead_motor or "", args.drop_share,
                     assignments(args.plant_set), args.fault_seed,
                     getattr(args, "settle", None))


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
    if args.metric not in metric_columns():
        raise SpecError(f"--metric {args.metric!r}: not a metric (the CSV's columns after "
                        f"'status', e.g. {DEFAULT_METRIC}, cross_track_max_m, energy_j)")
    spec = _spec(args)
    run = prepare(spec, pts[0])  # keys and fixed values first: one line naming the key
    _check_metric(args.metric, run.duration, "--metric", spec.settle)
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
                             None if quiet else bar.update_to)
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
    doc = summary(rows, varied, args.metric, metric_columns())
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
    durations = prepare(spec, {}).duration, prepare(holdout, {}).duration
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


MAX_SEED = 2**64 - 1


def seed(text: str) -> int:
    """argparse type of every seed option: a whole number from 0 to 2**64 - 1 (what numpy's
    generators take); argparse's error then names the option."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"a seed is a whole number, got {text[:40]!r}"
                                         ) from None
    if not 0 <= value <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"a seed is from 0 to 2**64 - 1, got {text[:40]}")
    return value


def _run_options(p: argparse.ArgumentParser, common: Callable[[argparse.ArgumentParser], None]
                 ) -> None:
    p.add_argument("--trajectory", choices=sorted(PATHS), default="lemniscate")
    p.add_argument("--duration", type=float, help="simulated seconds (default: the path's own)")
    p.add_argument("--plant", choices=("dynamic", "kinematic"), default="dynamic")
    p.add_argument("--controller", choices=sorted(CONTROLLERS), default="fbl")
    p.add_argument("--workers", type=int, help="processes (default: every core)")
    p.add_argument("--dask", metavar="ADDRESS",
                   help="run on a Dask distributed scheduler (e.g. tcp://host:8786)")
    p.add_argument("--dead-motor", choices=("right", "left"), help="fault: a motor gets 0 V")
    p.add_argument("--drop-share", type=float, default=0.0, metavar="P",
                   help="fault: this share of feedback samples and of commands is lost")
    p.add_argument("--plant-set", action="append", default=[], metavar="KEY=VALUE",
                   help="fault: a robot key of the plant only (the controllers keep the "
                   "nominal model)")
    p.add_argument("--fault-seed", type=seed, default=0, help="seed of the lost messages")
    common(p)


def add_commands(sub: Any, common: Callable[[argparse.ArgumentParser], None]) -> None:
    """The ``sweep`` and ``tune`` subcommands of ``wmr``."""
    p = sub.add_parser("sweep", help="many runs: a grid or a random sample over any keys")
    _run_options(p, common)
    p.add_argument("--grid", action="append", default=[], metavar="KEY=LO:HI:N",
                   help="N values from LO to HI (repeatable: the grids multiply)")
    p.add_argument("--random", action="append", default=[], metavar="KEY=DIST:A:B",
                   help="normal:MEAN:STD, uniform:LO:HI or loguniform:LO:HI (repeatable)")
    p.add_argument("--runs", type=int, help="draws with --random (default 100)")
    p.add_argument("--settle", type=float, metavar="S",
                   help=f"the _settled metrics start at S seconds (default {SETTLE_S:g}; starts "
                   "off the path need longer: see wmr convergence)")
    p.add_argument("--seed", type=seed, default=0, help="seed of the random sample")
    p.add_argument("--metric", default=DEFAULT_METRIC,
                   help=f"the metric of the summary and the figure (default {DEFAULT_METRIC})")
    p.add_argument("--csv", metavar="FILE", help="one row per run, written as runs finish")
    p.add_argument("--json", metavar="FILE", help="write the summary as JSON")
    p.add_argument("--plot", metavar="FILE", help="heat map (grid) or histograms (random)")
    p.add_argument("--quiet", action="store_true", help="no progress")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("tune", help="optimise gains (differential evolution) on a path")
    _run_options(p, common)
    p.add_argument("--bounds", action="append", default=[], metavar="KEY=LO:HI",
                   help="a gain to tune and its range (repeatable), e.g. fbl.k_l=-200:-5")
    p.add_argument("--budget", type=int, default=200, help="at most this many runs")
    p.add_argument("--popsize", type=int, default=5, help="population per tuned key")
    p.add_argument("--seed", type=seed, default=0, help="the optimiser's seed")
    p.add_argument("--holdout", choices=sorted(PATHS), help="the held-out path (default: mixed, "
                   "or lemniscate when tuning on mixed)")
    p.add_argument("--holdout-duration", type=float, help="its duration (default: its own)")
    p.add_argument("--energy-weight", type=float, default=1e-7, metavar="M_PER_J")
    p.add_argument("--saturation-weight", type=float, default=0.01, metavar="M")
    p.add_argument("--diverge", type=float, default=0.5, metavar="M",
                   help="a run with more cross-track is diverging (penalised)")
    p.add_argument("--output", required=True, metavar="FILE", help="the tuned ROS params file")
    p.add_argument("--json", metavar="FILE", help="write the result as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress")
    p.set_defaults(func=cmd_tune)


