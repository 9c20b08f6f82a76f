"""The ``wmr`` console entry: a Ctrl-C while the modules load (numpy, rclpy, rosbags) ends as
quietly as one later, with exit status 130 and no traceback."""

from __future__ import annotations

import os
import sys


def main() -> int:
    try:
        from .cli import main as cli_main

        return cli_main()
    except KeyboardInterrupt:
        print("wmr: interrupted", file=sys.stderr)
        sys.stdout.flush()
        sys.stderr.flush()
        # Nothing ran yet. A KeyboardInterrupt inside an extension module's initialisation
        # marks it unhandled for the interpreter, which would end the process by SIGINT at
        # exit whatever we return: leave at once with the status we mean.
        os._exit(130)


if __name__ == "__main__":
    sys.exit(main())
