"""The ``wmr`` command: its options (``cli.parser``), the subcommand that runs, one-line errors
and exit statuses."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from wmr_control.base.spec import ParameterError
from wmr_control.cli.args import CliError
from wmr_control.cli.parser import build_parser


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
