"""The ``wmr`` command: parameters and the batch (ROS-free) simulation of the experiments."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Callable, Sequence

from wmr_control.base.names import frame_id_problem
from wmr_control.base.spec import ParameterError
from wmr_control.cli.args import CliError, OneLineParser, assignments, outputs
from wmr_control.control.outer_laws import CONTROLLERS
from wmr_control.model.robot import RobotParams
from wmr_control.paths.reference import PATHS
from wmr_control.storage.live_view import DEFAULT_PORT
from wmr_control.storage.params_files import (
    annotated_robot_yaml,
    load_robot,
)


def cmd_params(args: argparse.Namespace) -> int:
    sys.stdout.write(annotated_robot_yaml(_robot(args)))
    return 0


def cmd_urdf(args: argparse.Namespace) -> int:
    from wmr_control.model.urdf import robot_urdf

    problem = (frame_id_problem(args.prefix, prefix=True) if args.prefix != "~"
               else "'~' (a node's namespace) is not a link prefix")
    if problem:
        raise CliError(f"--prefix: {problem}")
    problem = frame_id_problem(args.base)
    if problem:
        raise CliError(f"--base: {problem}")
    sys.stdout.write(robot_urdf(_robot(args), prefix=args.prefix, base=args.base))
    return 0


def _robot(args: argparse.Namespace) -> RobotParams:
    if args.params_file == "":
        raise CliError("--params-file: empty file name")
    return load_robot(args.params_file, assignments(args.set))


def delegate(name: str, argv: Sequence[str]) -> int:
    """``wmr record`` / ``wmr replay``: the node executables, with their own argument parsing
    (ROS arguments such as ``--ros-args -p use_sim_time:=true`` included)."""
    from wmr_control.storage.bag import BagError

    if name == "record":
        from wmr_control.cli.record import main as node_main
    elif name == "reindex":
        from wmr_control.cli.bags import reindex_main as node_main
    else:
        from wmr_control.cli.replay import main as node_main
    try:
        return node_main([f"wmr {name}", *argv])
    except BagError as exc:
        print(f"wmr {name}: error: {exc}", file=sys.stderr)
        return 2


def lazy(module: str, name: str) -> Callable[[argparse.Namespace], int]:
    """A subcommand whose module is imported only when it runs (``wmr params`` loads no bag
    reader, no simulator, no metrics)."""
    def run(args: argparse.Namespace) -> int:
        return getattr(importlib.import_module(f"wmr_control.cli.{module}"), name)(args)
    return run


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
    p.add_argument("--foxglove", nargs="?", type=int, const=DEFAULT_PORT, metavar="PORT",
                   help="serve the graph live to Foxglove on ws://127.0.0.1:PORT (default "
                   "8765; 0: any free port); layout: docs/foxglove_layout.json")
    p.add_argument("--foxglove-address", metavar="ADDR",
                   help="with --foxglove: listen on ADDR (default 127.0.0.1, this machine "
                   "only; 0.0.0.0: every interface)")
    common(p)
    p.set_defaults(func=lazy("bringup", "cmd_bringup"))

    p = sub.add_parser("analyze", help="tracking metrics and figures of a recorded run")
    p.add_argument("source", help="a rosbag2 bag (directory) or a CSV of wmr simulate/bringup")
    p.add_argument("--namespace", help="the robot's namespace when the bag holds several")
    outputs(p, "write the run's time series")
    common(p)
    p.set_defaults(func=lazy("bags", "cmd_analyze"))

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
    p.add_argument("--base", default="base_link",
                   help="the root link's name: sim_plant's base_frame (default base_link)")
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
    p.set_defaults(func=lazy("simulate", "cmd_simulate"))

    from wmr_control.cli.sweep import add_commands  # wmr sweep, wmr tune (issue 14)

    add_commands(sub, common)
    from wmr_control.cli.convergence import add_command  # wmr convergence (issue 27)

    add_command(sub, common)
    from wmr_control.cli.paper import add_command as add_paper  # wmr paper (issue 23)

    add_paper(sub)
    from wmr_control.cli.animate import add_command as add_animate  # wmr animate (issue 22)

    add_animate(sub, common)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    from wmr_control.storage.errors import BagError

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
