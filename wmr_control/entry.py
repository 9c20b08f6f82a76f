"""The ``wmr`` console entry: a Ctrl-C while the modules load (numpy, rclpy, rosbags) ends as
quietly as one later, with exit status 130 and no traceback."""

from __future__ import annotations

import sys


def main() -> int:
    try:
        from .cli import main as cli_main

        return cli_main()
    except KeyboardInterrupt:
        print("wmr: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
