"""record: record the graph's topics into a rosbag2 bag (MCAP or sqlite3), without rosbag2."""

from __future__ import annotations

import sys
from datetime import datetime

from wmr_control.cli.args import OneLineParser
from wmr_control.cli.progress import Progress
from wmr_control.nodes.record import Recorder, check_topic_name
from wmr_control.nodes.spin import run_node, without_ros_args
from wmr_control.storage.bag import (
    CLOCK_TOPIC,
    GRAPH_TOPICS,
    STORAGES,
    BagError,
)


def default_bag_name() -> str:
    return datetime.now().strftime("rosbag2_%Y_%m_%d-%H_%M_%S")


def parser(prog: str = "record") -> OneLineParser:
    p = OneLineParser(prog=prog, description=__doc__.splitlines()[0])
    p.add_argument("topics", nargs="*", metavar="TOPIC",
                   help=f"topics to record (default: {' '.join(GRAPH_TOPICS)} {CLOCK_TOPIC})")
    p.add_argument("-o", "--output", help="bag directory (default: rosbag2_<date>-<time>)")
    p.add_argument("-s", "--storage", choices=sorted(STORAGES), default="mcap")
    p.add_argument("--overwrite", action="store_true", help="replace an existing bag")
    p.add_argument("--quiet", action="store_true", help="no progress (messages recorded)")
    return p


def main(args: list[str] | None = None) -> int:
    argv = list(sys.argv if args is None else args)
    prog = argv[0].rsplit("/", 1)[-1] if argv and argv[0].startswith("wmr ") else "record"
    options = parser(prog).parse_args(without_ros_args(argv)[1:])
    output = options.output or default_bag_name()
    made: list[Recorder] = []
    bar = Progress(None, "messages", f"{prog} {output}", quiet=options.quiet)

    def make() -> Recorder:
        made.append(Recorder(output, options.topics or None, options.storage,
                             options.overwrite, written=bar.update_to))
        return made[-1]

    try:
        for topic in options.topics:
            check_topic_name(topic)
        status = run_node(make, argv)
    except BagError as exc:
        bar.close()  # the error below the bar, not inside it
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return 2
    bar.close()
    if made and made[0].failure is not None:
        print(f"{prog}: error: {made[0].failure}", file=sys.stderr)
        return 2
    return status
