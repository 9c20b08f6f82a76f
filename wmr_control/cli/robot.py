"""``wmr params`` and ``wmr urdf``: the effective robot parameters as a ROS params file, and the
robot model (URDF) sim_plant publishes."""

from __future__ import annotations

import argparse
import sys

from wmr_control.base.names import frame_id_problem
from wmr_control.cli.args import CliError, assignments
from wmr_control.model.robot import RobotParams
from wmr_control.storage.params_files import annotated_robot_yaml, load_robot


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
