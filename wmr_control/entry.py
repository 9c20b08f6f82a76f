"""Console entries (``wmr`` and the node executables) that catch a stop from their first line:
a Ctrl-C, SIGTERM or SIGHUP while the modules load (numpy, rclpy, rosbags take most of a
second) ends as quietly as one later — ``wmr`` with exit status 130 and no traceback, a node
by not starting — also where SIGINT was inherited as ignored (a background job). The stop
handler is installed by this module's first lines, before anything else is imported (in a
console entry only: importing this module elsewhere changes no handler). Nothing here imports
more than the standard library."""

from __future__ import annotations

import _signal  # built in and loaded at start-up: nothing to find on disk (signal.py is)
import sys

CONSOLE_ENTRIES = frozenset({"wmr", "sim_plant", "carrot", "fbl_controller", "pid_controller",
                             "markers", "diff_drive"})
_early_signal: list[int] = []  # a stop that came while this process loaded
_before: dict[int, object] = {}  # the handlers in place before ours (to hand back)


def _remember(signum: int, frame: object) -> None:
    _early_signal.append(signum)


if sys.argv and sys.argv[0].rsplit("/", 1)[-1] in CONSOLE_ENTRIES:
    for _s in (_signal.SIGINT, _signal.SIGTERM, _signal.SIGHUP):  # our first act
        _before[_s] = _signal.signal(_s, _remember)

import contextlib  # noqa: E402 - after the handler, on purpose
import importlib  # noqa: E402
import os  # noqa: E402
import signal  # noqa: E402
import threading  # noqa: E402
from collections.abc import Iterator  # noqa: E402
from typing import Any  # noqa: E402

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

_holding = 0  # depth of held_stops


@contextlib.contextmanager
def held_stops() -> Iterator[None]:
    """The one way to hold a stop: a stop signal that arrives inside is held until the block
    ends, then delivered to the handler that was in place (nested: the outermost delivers).
    For what must not be cut in half: a numba compile or cache load (LLVM calls back into
    Python; a KeyboardInterrupt there is printed and dropped), a pool worker being started (a
    worker forked but not yet registered outlives its pool), an extension module's import."""
    global _holding
    if _holding or threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []
    previous = {s: signal.getsignal(s) for s in STOP_SIGNALS}
    previous = {s: h for s, h in previous.items() if h is not None}  # not set from C
    for s in previous:
        signal.signal(s, lambda signum, frame: held.append(signum))
    _holding += 1
    try:
        yield
    finally:
        _holding -= 1
        for s, handler in previous.items():
            signal.signal(s, handler)
        for signum in held[:1]:
            signal.raise_signal(signum)  # to the handler in place again


class EarlyStop:
    """A signal handler that only remembers the signal; ``nodes.common.StopRequest`` takes it
    over, so a stop asked for before the node exists is honoured once it does."""

    def __init__(self) -> None:
        self.signal: int | None = None

    def __call__(self, signum: int, frame: Any) -> None:
        self.signal = signum

    def install(self) -> EarlyStop:
        if threading.current_thread() is threading.main_thread():
            if _early_signal and self.signal is None:  # asked for while this module loaded
                self.signal = _early_signal[0]
            for s in STOP_SIGNALS:
                signal.signal(s, self)
        return self


def _interrupted() -> None:
    print("wmr: interrupted", file=sys.stderr)
    sys.stdout.flush()
    sys.stderr.flush()
    # Nothing ran yet. A KeyboardInterrupt inside an extension module's initialisation marks
    # it unhandled for the interpreter, which would end the process by SIGINT at exit whatever
    # we return: leave at once with the status we mean.
    os._exit(130)


def main() -> int:
    """``wmr``: the CLI; a stop while it loads ends it with 130 (held from this module's
    first line until the CLI is imported, then the handlers in place before are back)."""
    try:
        from .cli import main as cli_main
    except KeyboardInterrupt:
        _interrupted()
    if _early_signal:
        _interrupted()
    for s, handler in _before.items():
        signal.signal(s, handler)  # type: ignore[arg-type]
    try:
        return cli_main()
    except KeyboardInterrupt:
        _interrupted()
        return 130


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
