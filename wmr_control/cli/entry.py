"""Console entries (``wmr`` and the node executables): each catches a stop from its first act
(``base.stop.capture_early``: when a console script imports this module, before anything
heavier is imported), so a Ctrl-C, SIGTERM or SIGHUP while the modules load ends as quietly as
one later — ``wmr`` with exit status 130 and no traceback, a node by not starting. Imported
elsewhere, this module changes no handler."""

from __future__ import annotations

import sys

from wmr_control.base import stop

MANAGED_NODES = ("sim_plant", "carrot", "fbl_controller", "pid_controller", "diff_drive")
CONSOLE_ENTRIES = frozenset({"wmr", "sim_plant", "carrot", "fbl_controller", "pid_controller",
                             "markers", "diff_drive", "foxglove_bridge", "record", "replay",
                             *(f"{name}_managed" for name in MANAGED_NODES)})
if sys.argv and sys.argv[0].rsplit("/", 1)[-1] in CONSOLE_ENTRIES:
    stop.capture_early()  # our first act

import importlib  # noqa: E402 - after the capture, on purpose
import os  # noqa: E402

if sys.argv and sys.argv[0].rsplit("/", 1)[-1] in CONSOLE_ENTRIES:
    from wmr_control.base.threads import one_blas_thread

    one_blas_thread()  # before numpy's import


def _interrupted() -> None:
    print("wmr: interrupted", file=sys.stderr)
    sys.stdout.flush()
    sys.stderr.flush()
    # Nothing ran yet. A KeyboardInterrupt inside an extension module's initialisation marks
    # it unhandled for the interpreter, which would end the process by SIGINT at exit whatever
    # we return: leave at once with the status we mean.
    os._exit(130)


def main() -> int:
    """``wmr``: the CLI; a stop while it loads ends it with 130 (held until the CLI is
    imported, then the handlers in place before are back)."""
    stop.capture_early()
    try:
        from wmr_control.cli.main import main as cli_main
    except KeyboardInterrupt:
        _interrupted()
    if stop.early_signal() is not None:
        _interrupted()
    stop.release_early()
    try:
        status = cli_main()
    except KeyboardInterrupt:
        _interrupted()
        return 130
    stop.ignore_stops()  # done: a second Ctrl-C must not end us with a traceback on the way out
    if status == 130:
        # Interrupted (the CLI said so): a Ctrl-C that landed inside an extension module's own
        # initialisation is remembered by the interpreter, which then ends the process by
        # SIGINT at exit (status -2, seen under load), whatever we return. Leave now, with 130.
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(130)
    return status


def _node(name: str, main: str = "main") -> int:
    # a node's StopRequest takes an early stop over; after it, further stops are ignored
    return stop.as_process(getattr(importlib.import_module(f"wmr_control.nodes.{name}"), main))


def record() -> int:
    """``record``: as ``wmr record``."""
    return stop.as_process(importlib.import_module("wmr_control.cli.record").main)


def replay() -> int:
    """``replay``: as ``wmr replay``."""
    return stop.as_process(importlib.import_module("wmr_control.cli.replay").main)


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


def foxglove_bridge() -> int:
    return _node("foxglove_bridge")


def sim_plant_managed() -> int:
    """The managed (lifecycle) variants: ``nodes.lifecycle``."""
    return _node("sim_plant", "main_managed")


def carrot_managed() -> int:
    return _node("carrot", "main_managed")


def fbl_controller_managed() -> int:
    return _node("fbl_controller", "main_managed")


def pid_controller_managed() -> int:
    return _node("pid_controller", "main_managed")


def diff_drive_managed() -> int:
    return _node("diff_drive", "main_managed")


if __name__ == "__main__":
    sys.exit(main())
