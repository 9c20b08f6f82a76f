"""replay: play a rosbag2 bag back onto the graph, or regression-test fbl_controller against it."""

from __future__ import annotations

import argparse
import sys

from wmr_control.cli.args import OneLineParser, finite_number
from wmr_control.nodes.replay import MIN_RATE, check_fbl, parse_remaps, play_bag
from wmr_control.nodes.spin import without_ros_args
from wmr_control.storage.bag import (
    BagError,
)

# main() --------------------------------------------------------------------------------------

def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", help="rosbag2 directory")
    p.add_argument("--rate", type=finite_number(MIN_RATE), metavar="X",
                   help=f"speed factor (2 = twice as fast; at least {MIN_RATE:g}; default 1)")
    p.add_argument("--start-offset", type=finite_number(0.0), metavar="S",
                   help="skip the first S seconds of the bag (within its span)")
    p.add_argument("--loop", action="store_true", help="start over at the end")
    p.add_argument("--topics", nargs="+", metavar="TOPIC", help="replay only these topics")
    p.add_argument("--remap", nargs="+", metavar="FROM:=TO",
                   help="publish a topic under another name")
    p.add_argument("--clock", action="store_true", help="publish /clock from bag time")
    p.add_argument("--check-fbl", action="store_true",
                   help="regression-test fbl_controller against the recorded references")
    p.add_argument("--lockstep", action="store_true",
                   help="with --check-fbl: the bag was recorded in lockstep")
    p.add_argument("--tolerance", type=finite_number(0.0), metavar="RAD_S",
                   help="with --check-fbl: largest accepted difference (default 1e-6)")


def check_options(options: argparse.Namespace) -> None:
    """Options that do nothing in the chosen mode are refused, not ignored."""
    playing = {"--rate": options.rate is not None, "--start-offset":
               options.start_offset is not None, "--loop": options.loop,
               "--topics": options.topics is not None, "--remap": options.remap is not None,
               "--clock": options.clock}
    checking = {"--lockstep": options.lockstep, "--tolerance": options.tolerance is not None}
    given = [k for k, v in (playing if options.check_fbl else checking).items() if v]
    if given:
        where = "with --check-fbl" if options.check_fbl else "without --check-fbl"
        raise BagError(f"{', '.join(given)} {'has' if len(given) == 1 else 'have'} no effect "
                       f"{where}")


def run(options: argparse.Namespace, ros_args: list[str] | None = None) -> int:
    check_options(options)
    if options.check_fbl:
        tolerance = 1e-6 if options.tolerance is None else options.tolerance
        result = check_fbl(options.bag, options.lockstep)
        verdict = "PASS" if result.passed(tolerance) else "FAIL"
        print(f"{verdict}: {result.compared} wheel_speed_ref samples compared, "
              f"{result.missing} not reproduced, largest difference "
              f"{result.max_error:.3g} rad/s (tolerance {tolerance:g})")
        return 0 if verdict == "PASS" else 1
    rate = 1.0 if options.rate is None else options.rate
    published = play_bag(options.bag, rate, options.start_offset or 0.0, options.loop,
                         options.topics, parse_remaps(options.remap or []), options.clock,
                         ros_args)
    print(f"replayed {published} messages from {options.bag}")
    return 0


def main(args: list[str] | None = None) -> int:
    argv = list(sys.argv if args is None else args)
    prog = argv[0] if argv and argv[0].startswith("wmr ") else "replay"
    p = OneLineParser(prog=prog, description=__doc__.splitlines()[0])
    add_arguments(p)
    options = p.parse_args(without_ros_args(argv)[1:])
    try:
        return run(options, argv)
    except BagError as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
