"""``wmr simulate``: one batch run without ROS (the compiled loop, or the step-by-step one for
the other controllers, the kinematic plant, faults and noise), its metrics, CSV, JSON and
figure; ``--open-loop`` for constant voltages."""

from __future__ import annotations

import argparse
import sys
from typing import Any

from wmr_control.analysis.metrics import format_metrics
from wmr_control.cli.args import (
    CliError,
    assignments,
    file_values,
    refuse_idle,
    refuse_idle_surface,
    surface,
    voltages,
)
from wmr_control.cli.outputs import (
    check_outputs,
    csv_bytes,
    json_bytes,
    write_output,
    write_plot,
)
from wmr_control.cli.progress import Progress
from wmr_control.paths.reference import Path, check_path_keys, make_path
from wmr_control.sim.config import LoopConfig, check_run_cost, loop_config
from wmr_control.sim.loop import (
    RunResult,
    plant_slips,
    reports_slip,
    run_closed_loop,
    run_metrics,
    run_open_loop,
)

PROGRESS_FROM_S = 60.0  # simulated seconds from which a run reports progress


def config_from_args(args: argparse.Namespace, values: dict[str, Any], **kw: Any) -> LoopConfig:
    """The run's configuration from every key given (path keys of every trajectory included,
    so a bad ``circle.radius`` is refused even when ``--trajectory line`` runs)."""
    config = loop_config(values, **kw)
    check_path_keys(values)
    return config


def path_and_duration(args: argparse.Namespace, values: dict[str, Any]) -> tuple[Path, float]:
    """The ``--trajectory`` with its ``<trajectory>.*`` keys, and ``--duration`` (default: the
    path's own)."""
    path = make_path(args.trajectory, {k: v for k, v in values.items()
                                       if k.startswith(args.trajectory + ".")})
    duration = args.duration if args.duration is not None else path.duration
    return path, duration


def checked_duration(config: LoopConfig, duration: float, given: float | None,
                      trajectory: str) -> None:
    name = "--duration" if given is not None else f"the {trajectory} path's own duration"
    check_run_cost(config, duration, name)


def cmd_simulate(args: argparse.Namespace) -> int:
    values = {**file_values(args.params_file), **assignments(args.set)}
    patches = surface(args.surface, args.params_file)
    config = config_from_args(args, values, plant=args.plant, controller=args.controller,
                              surface=patches, feedback=args.feedback)
    refuse_idle_surface(patches, plant_slips(config))
    check_outputs(args.csv, args.json, args.plot)
    if args.open_loop is not None:
        return _open_loop(args, config)
    if args.trajectory is None:
        raise CliError("simulate needs --trajectory (or --open-loop U_R,U_L)")
    path, duration = path_and_duration(args, values)
    checked_duration(config, duration, args.duration, args.trajectory)
    quiet = args.quiet or duration < PROGRESS_FROM_S
    if not quiet:
        print(f"simulating {args.trajectory} for {duration:g} s ({args.plant} plant)",
              file=sys.stderr)
    with Progress(duration, "s", f"simulate {args.trajectory}", quiet=quiet) as bar:
        result = run_closed_loop(path, config, duration, None if quiet else bar.fraction)
    polyline = path.polyline(duration)
    metrics = run_metrics(result.series, config, slip_energy_j=(
        result.slip_energy_j if reports_slip(config) else None))
    report(args, config, result, metrics, duration,
            {"trajectory": args.trajectory, "controller": config.controller})
    if args.plot:
        fbl = config.fbl
        write_plot(args.plot, result.series, polyline,
                    f"{args.trajectory}: K_l = {fbl.k_l:g}, K_theta = {fbl.k_theta:g}")
    return 0


def run_parameters(config: LoopConfig) -> dict[str, float]:
    """What a recorded run keeps of its parameters (for ``wmr analyze`` and ``--check-fbl``)."""
    own = {} if config.controller == "fbl" else getattr(config, config.controller).to_dict()
    return {**config.robot.to_dict(), **config.fbl.to_dict(), **config.pid.to_dict(), **own,
            "controller": config.controller}


def _open_loop(args: argparse.Namespace, config: LoopConfig) -> int:
    refuse_idle(args, ("trajectory", "controller", "plot", "feedback"),
                "with --open-loop (it runs the plant alone: no path, no controller, no figure)")
    if args.duration is None:
        raise CliError("--open-loop needs a positive --duration")
    u_r, u_l = voltages(args.open_loop)
    supply = config.robot.motor.supply_voltage
    if max(abs(u_r), abs(u_l)) > supply:
        raise CliError(f"--open-loop voltages must lie within the supply of +-{supply:g} V "
                       f"(motor.supply_voltage), got {args.open_loop[:60]!r}")
    result = run_open_loop(config, u_r, u_l, args.duration)
    s = result.series
    print(f"open loop u_r = {u_r:g} V, u_l = {u_l:g} V for {args.duration:g} s")
    print(f"final wheel speeds  omega_r = {s['omega_r'][-1]:.6g} rad/s, "
          f"omega_l = {s['omega_l'][-1]:.6g} rad/s")
    print(f"final pose  x = {s['x'][-1]:.6g} m, y = {s['y'][-1]:.6g} m, "
          f"theta = {s['theta'][-1]:.6g} rad")
    print(f"energy_j  {result.energy_j:.6g}")
    slip = {"slip_energy_j": result.slip_energy_j} if plant_slips(config) else {}
    if slip:
        print(f"slip_energy_j  {result.slip_energy_j:.6g}")
    if args.csv:
        write_output(args.csv, csv_bytes(s))
    if args.json:
        write_output(args.json, json_bytes({"run": {"open_loop": [u_r, u_l],
                                                     "duration_s": args.duration,
                                                     "plant_energy_j": result.energy_j,
                                                     **slip}}))
    return 0


def report(args: argparse.Namespace, config: LoopConfig, result: RunResult,
            metrics: dict[str, float], duration: float, run: dict[str, Any]) -> None:
    rtf = duration / result.wall_time if result.wall_time > 0 else float("inf")
    where = run.get("mode", f"{config.plant} plant") + f", {config.controller}"
    if config.feedback != "truth":
        where += f" on {config.feedback}"
    print(f"{run.get('trajectory', '')} ({where}): {duration:g} s simulated in "
          f"{result.wall_time:.2f} s wall ({rtf:.3g}x real time)")
    print(format_metrics(metrics))
    if args.csv:
        write_output(args.csv, csv_bytes(result.series))
        print(f"time series written to {args.csv}")
    if args.json:
        seen = {} if config.feedback == "truth" else {"feedback": config.feedback}
        doc = {"run": {**run, "plant": config.plant, **seen, "duration_s": duration,
                       "wall_time_s": result.wall_time, "plant_energy_j": result.energy_j},
               "metrics": metrics}
        write_output(args.json, json_bytes(doc))
        print(f"metrics written to {args.json}")
