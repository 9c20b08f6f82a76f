"""``wmr paper``: the paper's Section IV reproduced (``wmr_control.paper``): the figures, a
Markdown report and its JSON into a folder, one line per claim on the terminal."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any

DEFAULT_OUT = "paper-report"


def cmd_paper(args: argparse.Namespace) -> int:
    from wmr_control.base.jit import load_blocks
    from wmr_control.cli.args import CliError
    from wmr_control.cli.outputs import check_outputs, write_output
    from wmr_control.paper.experiments import Experiments
    from wmr_control.paper.report import build, figure_makers, files

    if not args.out:
        raise CliError("--out: empty folder name")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CliError(f"--out {args.out}: not a directory")
    if not out.parent.is_dir():
        raise CliError(f"--out {args.out}: no such directory {str(out.parent)!r}")
    ex = Experiments()
    names = [*figure_makers(ex), "report.md", "report.json"]
    taken = {os.path.realpath(out / n) for n in names} | {os.path.realpath(out)}
    if args.json and os.path.realpath(args.json) in taken:
        raise CliError(f"--json {args.json}: is --out {args.out} or one of the files it gets")
    check_outputs(args.json)  # before the folder is made: a refusal leaves nothing behind
    try:
        out.mkdir(exist_ok=True)  # before the run: an unwritable place fails at once
    except OSError as exc:
        raise CliError(f"--out {args.out}: {exc.strerror or exc}") from None
    check_outputs(args.json, *(str(out / name) for name in names))
    say = (lambda text: None) if args.quiet else (
        lambda text: print(f"  {text}", file=sys.stderr, flush=True))
    load_blocks()
    say("running the experiments")
    report = build(ex)
    contents = files(report, ex, lambda name: say(f"drew {name}"))
    for name, data in contents.items():
        write_output(str(out / name), data)
    if args.json:
        write_output(args.json, contents["report.json"])
    for claim in report.claims:
        print(f"claim {claim.number} ({claim.figure}): {claim.verdict}: \"{claim.quote}\"")
    for demo in report.demos:
        print(f"erratum {demo.equation}: as printed, next to the correction ({demo.flag})")
    print(f"report: {out / 'report.md'} ({len(contents) - 2} figures beside it)")
    return 0


def add_command(sub: Any) -> None:
    """The ``paper`` subcommand of ``wmr``."""
    p = sub.add_parser("paper", help="the paper's Section IV reproduced: figures 5-9 and a "
                       "report judging each of its claims (about 20 s)")
    p.add_argument("--out", default=DEFAULT_OUT, metavar="DIR",
                   help=f"folder for the figures, report.md and report.json (default "
                   f"{DEFAULT_OUT}; created, files in it replaced)")
    p.add_argument("--json", metavar="FILE", help="the report's JSON also to FILE")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=cmd_paper)
