"""The ``wmr`` command: parameters and the batch (ROS-free) simulation of the experiments."""

from __future__ import annotations

import argparse
import io
import json
import math
import os
import sys
from collections.abc import Sequence
from pathlib import Path as FilePath
from typing import Any, NoReturn

import yaml

from .bag import PARAMETERS_KEY
from .controllers import CONTROLLERS
from .loop import (
    CONTROLLER_GROUPS,
    LoopConfig,
    RunResult,
    check_run_cost,
    loop_config,
    print_progress,
    run_closed_loop,
    run_metrics,
    run_open_loop,
)
from .metrics import format_metrics
from .node_params import PlantRates
from .params import (
    ParameterError,
    RobotParams,
    annotated_robot_yaml,
    check_value,
    frame_id_problem,
    load_robot,
    namespace_problem,
    parse_assignment,
    read_ros_params,
)
from .paths import PATHS, Path, check_path_keys, make_path
from .series import read_csv, write_csv

PROGRESS_FROM_S = 60.0  # simulated seconds from which a run reports progress


class CliError(ValueError):
    """A user error: printed as one line, exit status 2 (a ValueError, so it is one line also
    when raised from a module that imported a second copy of this one: ``python -m``)."""


def _assignments(items: Sequence[str]) -> dict[str, Any]:
    return dict(parse_assignment(item) for item in items)


def _file_values(params_file: str | None) -> dict[str, Any]:
    """The simulation keys of a params file's ``/**`` section (other ROS keys are ignored)."""
    if params_file is None:
        return {}
    if not params_file:
        raise CliError("--params-file: empty file name")
    ours = set(RobotParams.GROUPS) | set(CONTROLLER_GROUPS) | set(PATHS)
    return {k: v for k, v in read_ros_params(params_file).items() if k.split(".", 1)[0] in ours}


def _voltages(text: str) -> tuple[float, float]:
    try:
        u_r, u_l = (float(v) for v in text.split(","))
    except ValueError:
        raise CliError(f"--open-loop expects U_R,U_L in volts, got {text[:60]!r}") from None
    if not (math.isfinite(u_r) and math.isfinite(u_l)):
        raise CliError(f"--open-loop voltages must be finite, got {text[:60]!r}")
    return u_r, u_l


def _config(args: argparse.Namespace, values: dict[str, Any], **kw: Any) -> LoopConfig:
    """The run's configuration from every key given (path keys of every trajectory included,
    so a bad ``circle.radius`` is refused even when ``--trajectory line`` runs)."""
    config = loop_config(values, **kw)
    check_path_keys(values)
    return config


# One rule for options -------------------------------------------------------------------------

def _given(args: argparse.Namespace, dest: str) -> bool:
    """Whether option ``dest`` was given a value other than its default."""
    defaults = getattr(args, "option_defaults", {})
    return getattr(args, dest, None) != defaults.get(dest)


def refuse_idle(args: argparse.Namespace, dests: Sequence[str], why: str) -> None:
    """The one rule for every command: an option given where it would do nothing is refused
    in one line (silently ignoring it hides a mistake), as ``why`` explains."""
    idle = ["--" + d.replace("_", "-") for d in dests if _given(args, d)]
    if idle:
        raise CliError(f"{', '.join(idle)} would do nothing {why}: drop "
                       f"{'it' if len(idle) == 1 else 'them'}")


# Output files: checked before the run, written whole or not at all --------------------------

def _check_outputs(*paths: str | None) -> None:
    """Refuse output paths that cannot be written, and two outputs on one file (each would
    overwrite the other), before anything runs."""
    seen: dict[str, str] = {}
    for path in paths:
        if path is None:
            continue
        target = FilePath(path)
        if path and not (target.exists() and not target.is_file()):  # a device takes both
            key = os.path.realpath(target)
            if key in seen:
                raise CliError(f"{path}: two outputs on one file ({seen[key]} and {path}): "
                               "each would overwrite the other")
            seen[key] = path
    for path in paths:
        if path is None:
            continue
        target = FilePath(path)
        if not path or target.is_dir():
            raise CliError(f"{path}: is a directory, not a file to write")
        parent = target.parent
        if not parent.is_dir():
            raise CliError(f"{path}: no such directory {str(parent)!r}")


def write_output(path: str, data: bytes) -> None:
    """Write ``data`` to exactly ``path``: a regular file is replaced atomically (a temporary
    file in the same directory, then a rename), so a failed write leaves the old file or none;
    a device or FIFO (``/dev/stdout``) is written in place. Errors name the path."""
    target = FilePath(path)
    try:
        if target.exists() and not target.is_file():
            if target.is_dir():
                raise CliError(f"{path}: is a directory, not a file to write")
            with open(target, "wb") as f:
                f.write(data)
            return
        tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
        try:
            with open(tmp, "wb") as f:
                f.write(data)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, target)
        finally:
            tmp.unlink(missing_ok=True)
    except OSError as exc:
        raise CliError(f"{path}: {exc.strerror or exc}") from None


class NamedStream(io.TextIOWrapper):
    """A text file written as it goes (a sweep's CSV, row by row) whose write errors name it:
    a failed write's OSError has no file name (``wmr: error: : No space left on device``)."""

    def __init__(self, path: str) -> None:
        self.path = path
        super().__init__(open(path, "wb"), newline="", write_through=True)

    def _named(self, exc: OSError) -> OSError:
        return OSError(exc.errno, exc.strerror, self.path)

    def write(self, text: str) -> int:
        try:
            return super().write(text)
        except OSError as exc:
            raise self._named(exc) from None

    def flush(self) -> None:
        try:
            super().flush()
        except OSError as exc:
            raise self._named(exc) from None

    def close(self) -> None:
        try:
            super().close()
        except OSError as exc:
            raise self._named(exc) from None


def _csv_bytes(series: dict[str, Any]) -> bytes:
    buf = io.BytesIO()
    write_csv(buf, series)  # type: ignore[arg-type]  # numpy.savetxt takes a binary file
    return buf.getvalue()


def json_safe(value: Any) -> Any:
    """``value`` with every non-finite float as ``None`` (JSON has no NaN or Infinity)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_safe(v) for v in value]
    return value


def _json_bytes(doc: dict[str, Any]) -> bytes:
    return (json.dumps(json_safe(doc), indent=2, allow_nan=False) + "\n").encode()


PLOT_FORMATS = ("png", "pdf", "svg", "eps", "ps", "jpg", "jpeg", "tif", "tiff", "webp")


def _write_plot(path: str, series: Any, polyline: Any, title: str) -> None:
    """The figure written to exactly ``path`` (PNG unless its suffix names another format)."""
    import matplotlib

    from .plots import plot_run

    suffix = FilePath(path).suffix.lower().lstrip(".")
    fmt = suffix if suffix in PLOT_FORMATS else "png"
    buf = io.BytesIO()
    with matplotlib.rc_context({"savefig.format": fmt}):
        plot_run(series, polyline, buf, title)
    write_output(path, buf.getvalue())
    print(f"plot written to {path}")


def cmd_params(args: argparse.Namespace) -> int:
    sys.stdout.write(annotated_robot_yaml(_robot(args)))
    return 0


def cmd_urdf(args: argparse.Namespace) -> int:
    from .urdf import robot_urdf

    problem = (frame_id_problem(args.prefix, prefix=True) if args.prefix != "~"
               else "'~' (a node's namespace) is not a link prefix")
    if problem:
        raise CliError(f"--prefix: {problem}")
    sys.stdout.write(robot_urdf(_robot(args), prefix=args.prefix))
    return 0


def _robot(args: argparse.Namespace) -> RobotParams:
    if args.params_file == "":
        raise CliError("--params-file: empty file name")
    return load_robot(args.params_file, _assignments(args.set))


def _path_and_duration(args: argparse.Namespace, values: dict[str, Any]) -> tuple[Path, float]:
    """The ``--trajectory`` with its ``<trajectory>.*`` keys, and ``--duration`` (default: the
    path's own)."""
    path = make_path(args.trajectory, {k: v for k, v in values.items()
                                       if k.startswith(args.trajectory + ".")})
    duration = args.duration if args.duration is not None else path.duration
    return path, duration


def _checked_duration(config: LoopConfig, duration: float, given: float | None,
                      trajectory: str) -> None:
    name = "--duration" if given is not None else f"the {trajectory} path's own duration"
    check_run_cost(config, duration, name)


def cmd_simulate(args: argparse.Namespace) -> int:
    values = {**_file_values(args.params_file), **_assignments(args.set)}
    config = _config(args, values, plant=args.plant, controller=args.controller)
    _check_outputs(args.csv, args.json, args.plot)
    if args.open_loop is not None:
        return _open_loop(args, config)
    if args.trajectory is None:
        raise CliError("simulate needs --trajectory (or --open-loop U_R,U_L)")
    path, duration = _path_and_duration(args, values)
    _checked_duration(config, duration, args.duration, args.trajectory)
    quiet = args.quiet or duration < PROGRESS_FROM_S
    if not quiet:
        print(f"simulating {args.trajectory} for {duration:g} s ({args.plant} plant)",
              file=sys.stderr)
    result = run_closed_loop(path, config, duration, None if quiet else print_progress)
    polyline = path.polyline(duration)
    metrics = run_metrics(result.series, config)
    _report(args, config, result, metrics, duration,
            {"trajectory": args.trajectory, "controller": config.controller})
    if args.plot:
        fbl = config.fbl
        _write_plot(args.plot, result.series, polyline,
                    f"{args.trajectory}: K_l = {fbl.k_l:g}, K_theta = {fbl.k_theta:g}")
    return 0


def cmd_bringup(args: argparse.Namespace) -> int:
    if args.record == "":
        raise CliError("--record: empty bag name")
    if args.record:
        from .bag import prepare_output

        if os.path.exists(args.record) and not args.overwrite:
            prepare_output(args.record, overwrite=False)  # refused before anything starts
    if not args.record:
        refuse_idle(args, ("storage", "overwrite"), "without --record")
    if args.base:  # the simulated diff-drive base, driven on cmd_vel (nodes/bringup.py)
        refuse_idle(args, ("trajectory", "controller", "csv", "plot"),
                    "with --base (it drives no path)")
        from .nodes.bringup import cmd_base

        return cmd_base(args)
    args.trajectory = args.trajectory or "lemniscate"
    problem = namespace_problem(args.namespace)
    if problem:
        raise CliError(f"--namespace: {problem}")
    if args.real_time_factor is not None:
        check_value("--real-time-factor", args.real_time_factor,
                    PlantRates.specs()["real_time_factor"])
    values = {**_file_values(args.params_file), **_assignments(args.set)}
    config = _config(args, values, controller=args.controller)
    path, duration = _path_and_duration(args, values)
    _checked_duration(config, duration, args.duration, args.trajectory)
    _check_outputs(args.csv, args.json, args.plot)
    if args.real_time_factor is not None and args.lockstep:
        raise CliError("--lockstep runs as fast as it can: drop --real-time-factor")
    from .nodes.bringup import run_bringup  # imports rclpy: only for this command, once valid
    ros_args = (["--ros-args", "--params-file", args.params_file]
                if args.params_file is not None else None)
    quiet = args.quiet or duration < PROGRESS_FROM_S
    mode = ("lockstep" if args.lockstep else
            f"/clock x{args.real_time_factor:g}" if args.real_time_factor is not None
            else "wall clock")
    if not quiet:
        print(f"bringup: {args.trajectory} for {duration:g} s ({mode})", file=sys.stderr)
    record = None
    if args.record:
        record = {"output": args.record, "storage": args.storage, "overwrite": args.overwrite,
                  "custom_data": {PARAMETERS_KEY: yaml.safe_dump(run_parameters(config))}}
    try:
        result = run_bringup(args.trajectory, duration, values, lockstep=args.lockstep,
                             real_time_factor=args.real_time_factor, namespace=args.namespace,
                             args=ros_args, progress=None if quiet else print_progress,
                             record=record, controller=args.controller)
    except RuntimeError as exc:  # rclpy's RCLError, a graph that did not connect
        raise CliError(f"ROS: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}"
                       ) from None
    if result.interrupted:
        print(f"wmr: interrupted after {result.sim_time:.3g} s: metrics of what ran",
              file=sys.stderr)
        duration = float(result.series["t"][-1]) if len(result.series["t"]) else 0.0
    if len(result.series["t"]) < 2:
        if result.interrupted:
            return 130  # stopped before the graph ran: nothing to report
        raise CliError("the graph produced no data (are all four nodes running?)")
    polyline = path.polyline(duration)
    metrics = run_metrics(result.series, config)
    run = RunResult(result.series, float("nan"), result.wall_time)
    _report(args, config, run, metrics, duration,
            {"trajectory": args.trajectory, "mode": mode, "graph": "bringup"})
    if args.plot:
        _write_plot(args.plot, result.series, polyline, f"{args.trajectory} (ROS graph, {mode})")
    if args.record:
        print(f"bag written to {args.record}")
    return 130 if result.interrupted else 0


def run_parameters(config: LoopConfig) -> dict[str, float]:
    """What a recorded run keeps of its parameters (for ``wmr analyze`` and ``--check-fbl``)."""
    own = {} if config.controller == "fbl" else getattr(config, config.controller).to_dict()
    return {**config.robot.to_dict(), **config.fbl.to_dict(), **config.pid.to_dict(), **own,
            "controller": config.controller}


def cmd_analyze(args: argparse.Namespace) -> int:
    from .bag import bag_series, custom_data

    source = FilePath(args.source)
    values: dict[str, Any] = {}
    if source.is_dir():
        recorded = custom_data(source).get(PARAMETERS_KEY)
        values.update(yaml.safe_load(recorded) if recorded else {})
    values.update({**_file_values(args.params_file), **_assignments(args.set)})
    controller = str(values.pop("controller", "fbl"))
    config = _config(args, values, controller=controller)
    _check_outputs(args.csv, args.json, args.plot)
    drift = None
    if source.is_dir() or not source.exists():
        from .drift import bag_drift, has_topic  # wheel odometry against the truth (issue 13)

        drift = bag_drift(source, args.namespace) if source.is_dir() else None
        if drift is not None and not has_topic(source, "carrot", args.namespace):
            if args.csv or args.plot:
                raise CliError("a base run (no carrot) has no tracking series: --json only")
            print(f"{source}: a base run (no carrot): wheel odometry against the truth")
            print(format_metrics(drift))
            if args.json:
                write_output(args.json, _json_bytes({"source": str(source), "metrics": drift}))
            return 0
        series = bag_series(source, config.robot, args.namespace)
    else:
        series = read_csv(source)
    metrics = {**run_metrics(series, config),
               **(drift or {})}
    print(f"{source}: {metrics['duration_s']:g} s, {metrics['samples']} samples")
    print(format_metrics(metrics))
    if args.json:
        write_output(args.json, _json_bytes({"source": str(source), "metrics": metrics}))
    if args.csv:
        write_output(args.csv, _csv_bytes(series))
    if args.plot:
        from .metrics import carrot_trace

        _write_plot(args.plot, series, carrot_trace(series), str(source))
    return 0


def delegate(name: str, argv: Sequence[str]) -> int:
    """``wmr record`` / ``wmr replay``: the node executables, with their own argument parsing
    (ROS arguments such as ``--ros-args -p use_sim_time:=true`` included)."""
    from .bag import BagError

    if name == "record":
        from .nodes.record import main as node_main
    elif name == "reindex":
        from .bag import reindex_main as node_main
    else:
        from .nodes.replay import main as node_main
    try:
        return node_main([f"wmr {name}", *argv])
    except BagError as exc:
        print(f"wmr {name}: error: {exc}", file=sys.stderr)
        return 2


def _open_loop(args: argparse.Namespace, config: LoopConfig) -> int:
    refuse_idle(args, ("trajectory", "controller", "plot"),
                "with --open-loop (it runs the plant alone: no path, no controller, no figure)")
    if args.duration is None:
        raise CliError("--open-loop needs a positive --duration")
    u_r, u_l = _voltages(args.open_loop)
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
    if args.csv:
        write_output(args.csv, _csv_bytes(s))
    if args.json:
        write_output(args.json, _json_bytes({"run": {"open_loop": [u_r, u_l],
                                                     "duration_s": args.duration,
                                                     "plant_energy_j": result.energy_j}}))
    return 0


def _report(args: argparse.Namespace, config: LoopConfig, result: RunResult,
            metrics: dict[str, float], duration: float, run: dict[str, Any]) -> None:
    rtf = duration / result.wall_time if result.wall_time > 0 else float("inf")
    where = run.get("mode", f"{config.plant} plant") + f", {config.controller}"
    print(f"{run.get('trajectory', '')} ({where}): {duration:g} s simulated in "
          f"{result.wall_time:.2f} s wall ({rtf:.3g}x real time)")
    print(format_metrics(metrics))
    if args.csv:
        write_output(args.csv, _csv_bytes(result.series))
        print(f"time series written to {args.csv}")
    if args.json:
        doc = {"run": {**run, "plant": config.plant, "duration_s": duration,
                       "wall_time_s": result.wall_time, "plant_energy_j": result.energy_j},
               "metrics": metrics}
        write_output(args.json, _json_bytes(doc))
        print(f"metrics written to {args.json}")


def outputs(p: argparse.ArgumentParser, csv_help: str) -> None:
    """The files a run can write."""
    p.add_argument("--csv", metavar="FILE", help=csv_help)
    p.add_argument("--json", metavar="FILE", help="write the metrics as JSON")
    p.add_argument("--plot", metavar="FILE", help="write the paper-style figure (PNG)")


class OneLineParser(argparse.ArgumentParser):
    """argparse with errors as one line (``wmr: error: ...``), exit status 2, like
    every other error of the command; ``--help`` still shows the usage."""

    def error(self, message: str) -> NoReturn:
        self.exit(2, f"wmr: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="wmr",
        description="WMR trajectory tracking: FBL Follow-the-Carrot + PID (no ROS needed).")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override a parameter (repeatable), e.g. chassis.mass=90")
        p.add_argument("--params-file", metavar="FILE",
                       help="a ROS params file (the '/**' section), e.g. config/robot.yaml")

    p = sub.add_parser("bringup", help="run the four ROS nodes in one process, print metrics")
    p.add_argument("--trajectory", choices=sorted(PATHS),
                   help="reference path (default: lemniscate)")
    p.add_argument("--duration", type=float, help="seconds of graph time (default: the path's)")
    p.add_argument("--lockstep", action="store_true",
                   help="simulated time, one step per controller answer, as fast as possible")
    p.add_argument("--real-time-factor", type=float, metavar="X",
                   help="simulated time (/clock) at X times wall speed")
    p.add_argument("--namespace", default="", help="ROS namespace of the graph")
    p.add_argument("--controller", choices=sorted(CONTROLLERS), default="fbl",
                   help="outer loop in fbl_controller: the paper's fbl (default) or a baseline")
    outputs(p, "write the time series the monitor received")
    p.add_argument("--quiet", action="store_true", help="no progress on long runs")
    p.add_argument("--record", metavar="DIR", help="record the run into a rosbag2 bag")
    p.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap",
                   help="bag storage with --record")
    p.add_argument("--overwrite", action="store_true", help="replace an existing bag")
    p.add_argument("--base", action="store_true",
                   help="the simulated diff-drive base instead (sim_plant, pid_controller, "
                   "diff_drive): drive it on cmd_vel until Ctrl-C or --duration")
    common(p)
    p.set_defaults(func=cmd_bringup)

    p = sub.add_parser("analyze", help="tracking metrics and figures of a recorded run")
    p.add_argument("source", help="a rosbag2 bag (directory) or a CSV of wmr simulate/bringup")
    p.add_argument("--namespace", help="the robot's namespace when the bag holds several")
    outputs(p, "write the run's time series")
    common(p)
    p.set_defaults(func=cmd_analyze)

    sub.add_parser("record", add_help=False,
                   help="record the graph into a rosbag2 bag (wmr record --help)")
    sub.add_parser("replay", add_help=False,
                   help="publish a bag again, or regression-test fbl_controller (--help)")
    sub.add_parser("reindex", add_help=False,
                   help="rebuild a bag's metadata.yaml from its storage file (--help)")

    p = sub.add_parser("params", help="print the effective robot parameters as a ROS params file")
    common(p)
    p.set_defaults(func=cmd_params)

    p = sub.add_parser("urdf", help="print the robot model (URDF) of the effective parameters, "
                       "as sim_plant publishes it on robot_description")
    p.add_argument("--prefix", default="", help="before every link name, e.g. robot1/")
    common(p)
    p.set_defaults(func=cmd_urdf)

    p = sub.add_parser("simulate", help="run the closed loop (or the plant alone) without ROS")
    p.add_argument("--trajectory", choices=sorted(PATHS), help="reference path")
    p.add_argument("--duration", type=float, help="simulated seconds (default: the path's own)")
    p.add_argument("--plant", choices=("dynamic", "kinematic"), default="dynamic")
    p.add_argument("--controller", choices=sorted(CONTROLLERS), default="fbl",
                   help="outer loop: the paper's fbl (default) or a baseline")
    p.add_argument("--open-loop", metavar="U_R,U_L", help="constant voltages, no controller")
    outputs(p, "write one row per control step")
    p.add_argument("--quiet", action="store_true", help="no progress on long runs")
    common(p)
    p.set_defaults(func=cmd_simulate)

    from .sweep_cli import add_commands  # wmr sweep, wmr tune (issue 14)

    add_commands(sub, common)
    from .convergence_cli import add_command  # wmr convergence (issue 27)

    add_command(sub, common)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from .bag import BagError

    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in ("record", "replay", "reindex"):
        return delegate(argv[0], argv[1:])
    parser = build_parser()
    args = parser.parse_args(argv)
    command = parser._subparsers._group_actions[0].choices[args.command]  # type: ignore
    args.option_defaults = {a.dest: a.default for a in command._actions}
    try:
        return args.func(args)
    except (CliError, ParameterError, ValueError, BagError) as exc:
        print(f"wmr: error: {exc}", file=sys.stderr)
        return 2
    except OSError as exc:  # a write without a file name (a stream) says what failed
        where = exc.filename or "writing an output"
        print(f"wmr: error: {where}: {exc.strerror or exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("wmr: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
