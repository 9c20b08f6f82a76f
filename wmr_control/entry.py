"""Console entries (``wmr`` and the node executables) that catch a stop from their first line:
a Ctrl-C, SIGTERM or SIGHUP while the modules load (numpy, rclpy, rosbags take most of a
second) ends as quietly as one later — ``wmr`` with exit status 130 and no traceback, a node
by not starting — also where SIGINT was inherited as ignored (a background job). Nothing here
imports more than the standard library."""

from __future__ import annotations

import importlib
import os
import signal
import sys
import threading
from typing import Any

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)


class EarlyStop:
    """A signal handler that only remembers the signal; ``nodes.common.StopRequest`` takes it
    over, so a stop asked for before the node exists is honoured once it does."""

    def __init__(self) -> None:
        self.signal: int | None = None

    def __call__(self, signum: int, frame: Any) -> None:
        self.signal = signum

    def install(self) -> EarlyStop:
        if threading.current_thread() is threading.main_thread():
            for s in STOP_SIGNALS:
                signal.signal(s, self)
        return self


def main() -> int:
    """``wmr``: the CLI; during its imports a stop ends it with 130."""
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


def _node(name: str) -> int:
    EarlyStop().install()
    return importlib.import_module(f"wmr_control.nodes.{name}").main()


def sim_plant() -> int:
    return _node("sim_plant")


def carrot() -> int:
    return _node("carrot")


def fbl_controller() -> int:
    return _node("fbl_controller")


def pid_controller() -> int:
    return _node("pid_controller")


def markers() -> int:
    return _node("markers")


def diff_drive() -> int:
    return _node("diff_drive")


if __name__ == "__main__":
    sys.exit(main())
