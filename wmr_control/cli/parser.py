"""The ``wmr`` command line: every subcommand's options, built from names alone (numpy, the
simulator, bags and ROS are imported by a subcommand when it runs: ``wmr --help`` and a usage
error answer at once)."""

from __future__ import annotations

import argparse
import importlib
from collections.abc import Callable
from typing import Any

from wmr_control.analysis import SETTLE_S
from wmr_control.base.stop import held_stops
from wmr_control.cli.animate import add_command as add_animate
from wmr_control.cli.args import OneLineParser, outputs, seed
from wmr_control.cli.paper import add_command as add_paper
from wmr_control.control import CONTROLLER_NAMES
from wmr_control.paths import PATH_NAMES
from wmr_control.sim import FBL_VARIANTS, FEEDBACKS
from wmr_control.storage.live_view import DEFAULT_PORT

DEFAULT_METRIC = "cross_track_rms_settled_m"  # one of sim.sweep.metric_columns() (tested)


def lazy(module: str, name: str) -> Callable[[argparse.Namespace], int]:
    """A subcommand whose module is imported only when it runs (``wmr params`` loads no bag
    reader, no simulator, no metrics). The import holds stop signals (``base.stop``): a Ctrl-C
    inside an extension module's initialisation (numpy's) was turned into an ImportError with
    a traceback; held, it ends the command as one a moment later does (exit 130)."""
    def run(args: argparse.Namespace) -> int:
        with held_stops():
            command = getattr(importlib.import_module(f"wmr_control.cli.{module}"), name)
        return command(args)
    return run


def build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
        prog="wmr",
        description="WMR trajectory tracking: FBL Follow-the-Carrot + PID (no ROS needed).")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineParser)

    def common(p: argparse.ArgumentParser) -> None:
        p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                       help="override a parameter (repeatable; docs/parameters.md), e.g. "
                       "chassis.mass=90, or contact.model=1 and contact.friction=0.3: wheels "
                       "that slip on a floor of friction 0.3")
        p.add_argument("--params-file", metavar="FILE",
                       help="a ROS params file (the '/**' section), e.g. config/robot.yaml")

    p = sub.add_parser("bringup", help="run the four ROS nodes in one process, print metrics")
    p.add_argument("--trajectory", choices=list(PATH_NAMES),
                   help="reference path (default: lemniscate)")
    p.add_argument("--duration", type=float, help="seconds of graph time (default: the path's)")
    p.add_argument("--lockstep", action="store_true",
                   help="simulated time, one step per controller answer, as fast as possible")
    p.add_argument("--real-time-factor", type=float, metavar="X",
                   help="simulated time (/clock) at X times wall speed")
    p.add_argument("--namespace", default="", help="ROS namespace of the graph")
    p.add_argument("--lifecycle", action="store_true",
                   help="the nodes as managed (lifecycle) nodes, configured and activated "
                   "as Nav2's lifecycle manager does")
    p.add_argument("--controller", choices=list(CONTROLLER_NAMES), default="fbl",
                   help="outer loop in fbl_controller: the paper's fbl (default) or a baseline")
    p.add_argument("--feedback", choices=FEEDBACKS, default="truth",
                   help="the pose carrot and fbl_controller follow: truth, sim_plant's odom "
                   "(default), or wheel_odom, dead-reckoned from the wheel angles (the loop "
                   "closed on odometry alone; the metrics, the bag's odom: the truth)")
    p.add_argument("--surface", action="append", default=[], metavar="PATCH",
                   help="sim_plant's floor: a patch with its own friction for wheels that "
                   "slip (--set contact.model=1; repeatable), as wmr simulate's --surface")
    outputs(p, "write the time series the monitor received")
    p.add_argument("--quiet", action="store_true", help="no progress on long runs")
    p.add_argument("--record", metavar="DIR", help="record the run into a rosbag2 bag")
    p.add_argument("--storage", choices=("mcap", "sqlite3"), default="mcap",
                   help="bag storage with --record")
    p.add_argument("--overwrite", action="store_true", help="replace an existing bag")
    p.add_argument("--base", action="store_true",
                   help="the simulated diff-drive base instead (sim_plant, pid_controller, "
                   "diff_drive): drive it on cmd_vel until Ctrl-C or --duration")
    p.add_argument("--loopback", action="store_true",
                   help="with --base: what Nav2's controller server needs of a simulator, as "
                   "nav2_loopback_sim gives it (map -> odom, odom -> base_link, /clock at "
                   "--real-time-factor, default 1), our dynamic plant behind it")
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
    p.set_defaults(func=lazy("robot", "cmd_params"))

    p = sub.add_parser("urdf", help="print the robot model (URDF) of the effective parameters, "
                       "as sim_plant publishes it on robot_description")
    p.add_argument("--prefix", default="", help="before every link name, e.g. robot1/")
    p.add_argument("--base", default="base_link",
                   help="the root link's name: sim_plant's base_frame (default base_link)")
    common(p)
    p.set_defaults(func=lazy("robot", "cmd_urdf"))

    p = sub.add_parser("simulate", help="run the closed loop (or the plant alone) without ROS")
    p.add_argument("--trajectory", choices=list(PATH_NAMES), help="reference path")
    p.add_argument("--duration", type=float, help="simulated seconds (default: the path's own)")
    p.add_argument("--plant", choices=("dynamic", "kinematic"), default="dynamic")
    p.add_argument("--controller", choices=list(CONTROLLER_NAMES), default="fbl",
                   help="outer loop: the paper's fbl (default) or a baseline")
    p.add_argument("--open-loop", metavar="U_R,U_L", help="constant voltages, no controller")
    contact_options(p)
    outputs(p, "write one row per control step")
    p.add_argument("--quiet", action="store_true", help="no progress on long runs")
    common(p)
    p.set_defaults(func=lazy("simulate", "cmd_simulate"))

    add_sweep_commands(sub, common)
    add_convergence_command(sub, common)
    add_paper(sub)
    add_animate(sub, common)
    return parser


def contact_options(p: argparse.ArgumentParser) -> None:
    """The floor of a batch run (wheels that slip) and what its outer loop sees."""
    p.add_argument("--surface", action="append", default=[], metavar="PATCH",
                   help="a patch of the floor with its own friction, for wheels that slip "
                   "(--set contact.model=1; repeatable, the last that holds a wheel wins): "
                   "'friction=MU [x=X0:X1] [y=Y0:Y1] [t=T0:T1]' in odom metres and seconds of "
                   "run (an end left out is open), e.g. 'friction=0.2 x=1:2 y=-1:1'; without x "
                   "and y the whole floor: 'friction=0 t=2:3' is a timed fault")
    p.add_argument("--feedback", choices=list(FEEDBACKS), default="truth",
                   help="the pose the outer loop sees: truth (the plant's, default) or "
                   "wheel_odom (the wheel angles dead-reckoned, as diff_drive's wheel_odom: "
                   "it drifts where the wheels slip); the run's x, y, theta stay the truth")


def _run_options(p: argparse.ArgumentParser, common: Callable[[argparse.ArgumentParser], None]
                 ) -> None:
    p.add_argument("--trajectory", choices=list(PATH_NAMES), default="lemniscate")
    p.add_argument("--duration", type=float, help="simulated seconds (default: the path's own)")
    p.add_argument("--plant", choices=("dynamic", "kinematic"), default="dynamic")
    p.add_argument("--controller", choices=list(CONTROLLER_NAMES), default="fbl")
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
    contact_options(p)
    common(p)


def add_sweep_commands(sub: Any, common: Callable[[argparse.ArgumentParser], None]) -> None:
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
    p.set_defaults(func=lazy("sweep", "cmd_sweep"))

    p = sub.add_parser("tune", help="optimise gains (differential evolution) on a path")
    _run_options(p, common)
    p.add_argument("--bounds", action="append", default=[], metavar="KEY=LO:HI",
                   help="a gain to tune and its range (repeatable), e.g. fbl.k_l=-200:-5")
    p.add_argument("--budget", type=int, default=200, help="at most this many runs")
    p.add_argument("--popsize", type=int, default=5, help="population per tuned key")
    p.add_argument("--seed", type=seed, default=0, help="the optimiser's seed")
    p.add_argument("--holdout", choices=list(PATH_NAMES), help="the held-out path (default: mixed, "
                   "or lemniscate when tuning on mixed)")
    p.add_argument("--holdout-duration", type=float, help="its duration (default: its own)")
    p.add_argument("--energy-weight", type=float, default=1e-7, metavar="M_PER_J")
    p.add_argument("--saturation-weight", type=float, default=0.01, metavar="M")
    p.add_argument("--diverge", type=float, default=0.5, metavar="M",
                   help="a run with more cross-track is diverging (penalised)")
    p.add_argument("--output", required=True, metavar="FILE", help="the tuned ROS params file")
    p.add_argument("--json", metavar="FILE", help="write the result as JSON")
    p.add_argument("--quiet", action="store_true", help="no progress")
    p.set_defaults(func=lazy("sweep", "cmd_tune"))


def add_convergence_command(sub: Any, common: Callable[[argparse.ArgumentParser], None]) -> None:
    """The ``convergence`` subcommand of ``wmr``."""
    p = sub.add_parser("convergence", help="region of attraction: does the loop converge from "
                       "starts off the path? (exit status 1 if not)")
    p.add_argument("--trajectory", action="append", choices=list(PATH_NAMES),
                   help="a path (repeatable; default: every path)")
    p.add_argument("--variant", action="append", choices=list(FBL_VARIANTS),
                   help="the FBL law: paper, curvature (compensation) or chord (goal) "
                   "(repeatable; default: all three)")
    p.add_argument("--controller", choices=list(CONTROLLER_NAMES), default="fbl",
                   help="outer loop (default fbl)")
    p.add_argument("--headings", type=int, default=12,
                   help="heading errors from -pi, evenly spaced (default 12: every 30 deg)")
    p.add_argument("--offsets", default="-0.5:0.5:3", metavar="LO:HI:N",
                   help="lateral offsets from the path's start [m] (default -0.5:0.5:3; a range "
                   "from below zero with '=': --offsets=-1:1:9)")
    p.add_argument("--along", default="0", metavar="LO:HI:N",
                   help="distances ahead of the path's start along its tangent [m] "
                   "(default 0)")
    p.add_argument("--duration", type=float, default=60.0, help="seconds per run (default 60)")
    p.add_argument("--window", type=float, default=10.0,
                   help="the last seconds judged (default 10)")
    p.add_argument("--workers", type=int, help="processes (default: every core)")
    p.add_argument("--csv", metavar="FILE", help="one row per start")
    p.add_argument("--json", metavar="FILE", help="the summary of every map")
    p.add_argument("--plot", metavar="FILE", help="the maps as one figure (PNG)")
    p.add_argument("--quiet", action="store_true", help="no start line")
    contact_options(p)
    common(p)
    p.set_defaults(func=lazy("convergence", "cmd_convergence"))
