"""``wmr animate``: a run (a CSV of ``wmr simulate`` / ``bringup``, or a bag) as a GIF or an MP4
(``analysis.animation``)."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path
from typing import Any


def parse_size(text: str) -> tuple[int, int]:
    """``WIDTHxHEIGHT`` in pixels."""
    from wmr_control.cli.args import CliError

    parts = text.lower().split("x")
    if len(parts) != 2 or not all(p.isdigit() for p in parts):
        raise CliError(f"--size {text[:40]!r}: expected WIDTHxHEIGHT in pixels, e.g. 800x600")
    return int(parts[0]), int(parts[1])


def cmd_animate(args: argparse.Namespace) -> int:
    from wmr_control.analysis.animation import AnimationSpec, ffmpeg_available, write_animation
    from wmr_control.cli.args import CliError
    from wmr_control.cli.bags import run_series, run_values
    from wmr_control.cli.outputs import check_outputs
    from wmr_control.cli.progress import Progress
    from wmr_control.sim.config import loop_config

    width, height = parse_size(args.size)
    spec = AnimationSpec(speed=args.speed, fps=args.fps, start=args.start, end=args.end,
                         width=width, height=height)
    fmt = Path(args.out).suffix.lower().lstrip(".")
    if fmt not in ("gif", "mp4"):
        raise CliError(f"--out {args.out}: name a .gif or an .mp4 file")
    if fmt == "mp4" and not ffmpeg_available():
        raise CliError("--out: an MP4 needs ffmpeg on the PATH, and there is none: name a .gif "
                       "file instead")
    check_outputs(args.out)
    source = Path(args.source)
    values = run_values(args)
    values.pop("controller", None)
    robot = loop_config(values).robot
    series = run_series(source, robot, args.namespace)
    times = spec.frame_times(series["t"])  # refused here, before any drawing
    spec.check_format(fmt, len(times))
    if not args.quiet:
        print(f"animating {source}: {len(times)} frames at {spec.fps:g} fps, {spec.speed:g}x",
              file=sys.stderr)
    out = Path(args.out)
    tmp = out.with_name(f".{out.stem}.{os.getpid()}.tmp{out.suffix}")
    try:
        with Progress(len(times), "frames", "animate", quiet=args.quiet) as bar:
            frames = write_animation(series, robot, spec, tmp, fmt, str(source),
                                     lambda frame, total: bar.update_to(frame + 1))
        os.replace(tmp, out)
    except OSError as exc:
        raise CliError(f"{args.out}: {exc.strerror or exc}") from None
    finally:
        tmp.unlink(missing_ok=True)
    print(f"{args.out}: {frames} frames, {width}x{height}, {spec.fps:g} fps")
    return 0


def add_command(sub: Any, common: Any) -> None:
    """The ``animate`` subcommand of ``wmr``."""
    p = sub.add_parser("animate", help="a run (CSV or bag) as a GIF or MP4: the robot on its "
                       "path, the carrot, the trail and the paper's signals")
    p.add_argument("source", help="a rosbag2 bag (directory) or a CSV of wmr simulate/bringup")
    p.add_argument("--out", required=True, metavar="FILE",
                   help="the animation: .gif (Pillow) or .mp4 (needs ffmpeg)")
    p.add_argument("--speed", type=float, default=1.0,
                   help="simulated seconds per second shown (default 1: as it happened)")
    p.add_argument("--fps", type=float, default=20.0, help="frames per second (default 20)")
    p.add_argument("--start", type=float, help="from this run time [s] (default its start)")
    p.add_argument("--end", type=float, help="to this run time [s] (default its end)")
    p.add_argument("--size", default="800x600", metavar="WxH",
                   help="pixels (default 800x600)")
    p.add_argument("--namespace", help="the robot's namespace when the bag holds several")
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    common(p)
    p.set_defaults(func=cmd_animate)
