"""``wmr analyze`` (the metrics and figure of a recorded run, its wheel odometry's drift) and
``wmr reindex`` (a bag's metadata rebuilt from its storage file)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path as FilePath
from typing import Any

import yaml

from wmr_control.analysis.metrics import format_metrics
from wmr_control.analysis.series import read_csv
from wmr_control.cli.args import CliError, OneLineParser, assignments, file_values
from wmr_control.cli.outputs import check_outputs, csv_bytes, json_bytes, write_output, write_plot
from wmr_control.cli.simulate import config_from_args
from wmr_control.sim.loop import run_metrics
from wmr_control.storage.bag import PARAMETERS_KEY, BagError, reindex_bag


def reindex_main(args: Sequence[str] | None = None) -> int:
    """``wmr reindex BAG``: rebuild metadata.yaml from the storage file, as ``ros2 bag
    reindex`` does (an MCAP file whose recorder was killed is finished first)."""
    argv = list(sys.argv if args is None else args)
    p = OneLineParser(prog=argv[0] if argv else "reindex",
                      description="Rebuild a bag's metadata.yaml from its storage file, as "
                      "`ros2 bag reindex` does; an MCAP file whose recorder was killed is "
                      "finished first (its last incomplete record dropped).")
    p.add_argument("bag", help="rosbag2 directory (holding one .mcap or .db3 file)")
    options = p.parse_args(argv[1:])
    try:
        summary = reindex_bag(options.bag)
    except BagError as exc:
        print(f"{p.prog}: error: {exc}", file=sys.stderr)
        return 2
    duration = max(0, summary.end_ns - summary.start_ns) * 1e-9
    print(f"{options.bag}: metadata.yaml rebuilt from {summary.file.name}: "
          f"{len(summary.topics)} topics, {summary.message_count} messages, {duration:.3f} s")
    for note in summary.notes:
        print(f"{p.prog}: warning: {summary.file.name}: {note}", file=sys.stderr)
    return 0


def run_values(args: argparse.Namespace) -> dict[str, Any]:
    """The parameters of the run in ``args.source``: a bag's recorded ones (none for a CSV),
    then ``--params-file``, then ``--set``."""
    from wmr_control.storage.bag import custom_data

    source = FilePath(args.source)
    values: dict[str, Any] = {}
    if source.is_dir():
        recorded = custom_data(source).get(PARAMETERS_KEY)
        values.update(yaml.safe_load(recorded) if recorded else {})
    values.update({**file_values(args.params_file), **assignments(args.set)})
    return values


def run_series(source: FilePath, robot: Any, namespace: str | None) -> dict[str, Any]:
    """The run's time series from a bag (a directory; a missing path is reported as a missing
    bag) or a CSV."""
    from wmr_control.analysis.series import bag_series

    if source.is_dir() or not source.exists():
        return bag_series(source, robot, namespace)
    return read_csv(source)


def cmd_analyze(args: argparse.Namespace) -> int:
    source = FilePath(args.source)
    values = run_values(args)
    controller = str(values.pop("controller", "fbl"))
    config = config_from_args(args, values, controller=controller)
    check_outputs(args.csv, args.json, args.plot)
    drift = None
    if source.is_dir() or not source.exists():
        from wmr_control.analysis.drift import (  # wheel odometry against the truth (issue 13)
            bag_drift,
            has_topic,
        )

        drift = bag_drift(source, args.namespace) if source.is_dir() else None
        if drift is not None and not has_topic(source, "carrot", args.namespace):
            if args.csv or args.plot:
                raise CliError("a base run (no carrot) has no tracking series: --json only")
            print(f"{source}: a base run (no carrot): wheel odometry against the truth")
            print(format_metrics(drift))
            if args.json:
                write_output(args.json, json_bytes({"source": str(source), "metrics": drift}))
            return 0
    series = run_series(source, config.robot, args.namespace)
    metrics = {**run_metrics(series, config),
               **(drift or {})}
    print(f"{source}: {metrics['duration_s']:g} s, {metrics['samples']} samples")
    print(format_metrics(metrics))
    if args.json:
        write_output(args.json, json_bytes({"source": str(source), "metrics": metrics}))
    if args.csv:
        write_output(args.csv, csv_bytes(series))
    if args.plot:
        from wmr_control.analysis.metrics import carrot_trace

        write_plot(args.plot, series, carrot_trace(series), str(source))
    return 0
