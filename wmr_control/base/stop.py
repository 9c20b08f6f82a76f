"""The one stop mechanism of the package: which signals stop a process, what becomes of a stop
that arrives while the modules load, and how a stop is held over what must not be cut in half.

* :func:`capture_early` is the console entries' first act (``wmr`` and the node executables):
  a Ctrl-C, SIGTERM or SIGHUP while numpy, rclpy or rosbags load (most of a second) is only
  remembered, also where SIGINT was inherited as ignored (a background job); ``wmr`` then ends
  with status 130 and no traceback, a node by not starting (:class:`StopRequest` takes it over).
* :class:`StopRequest` turns a stop into a flag that the spin loops check between slices
  (raising from a handler would surface inside whatever callback runs).
* :func:`held_stops` holds a stop until a block ends: a numba compile or cache load (LLVM calls
  back into Python; a KeyboardInterrupt there is printed and dropped), a pool worker being
  started (forked but not yet registered, it outlived its pool), an extension's import.

Nothing here imports more than the standard library.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Iterator
from typing import Any

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)

_early: list[int] = []  # stops that came while this process loaded
_before: dict[int, Any] = {}  # the handlers in place before capture_early (to hand back)


def _remember(signum: int, frame: Any) -> None:
    _early.append(signum)


def _on_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def capture_early() -> None:
    """Remember any stop from now on, until :func:`release_early` or a :class:`StopRequest`
    (once: a second call changes nothing)."""
    if _on_main_thread() and not _before:
        for s in STOP_SIGNALS:
            _before[s] = signal.signal(s, _remember)


def early_signal() -> int | None:
    """The first stop that came since :func:`capture_early`, if any."""
    return _early[0] if _early else None


def release_early() -> None:
    """The handlers that were in place before :func:`capture_early` are back."""
    for s, handler in _before.items():
        signal.signal(s, handler)
    _before.clear()


class StopRequest:
    """Catches the stop signals while active (a context manager; the previous handlers come
    back after); ``signal`` is the first one that came (or one that came early)."""

    def __init__(self) -> None:
        self.signal: int | None = None
        self._previous: dict[int, Any] = {}

    def __call__(self, signum: int, frame: Any) -> None:
        self.signal = signum

    def __enter__(self) -> StopRequest:
        if _on_main_thread():
            self._previous = {s: signal.signal(s, self) for s in STOP_SIGNALS}
            if _remember in self._previous.values() and _early:
                self.signal = _early[0]  # a stop asked for while we loaded
        return self

    def __exit__(self, *exc: Any) -> None:
        for s, handler in self._previous.items():
            signal.signal(s, handler)


def request_stop() -> None:
    """Ask this process to stop as a Ctrl-C does (the :class:`StopRequest` in place sees it):
    for a node that cannot go on (a recorder whose disk is full)."""
    signal.raise_signal(signal.SIGINT)


def leave_ctrl_c_to_parent() -> None:
    """Ignore Ctrl-C in this process (a pool's worker: the terminal's SIGINT reaches the whole
    process group, and the parent stops the pool); SIGTERM still ends it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def ignore_stops() -> None:
    """Ignore further stops (the work is done: a second Ctrl-C, a terminal's and launch's, must
    not end the process with a KeyboardInterrupt on its way out). For the owner of the process
    only (:func:`as_process`): a caller in the same process would be left unstoppable."""
    if _on_main_thread():
        for s in STOP_SIGNALS:
            signal.signal(s, signal.SIG_IGN)


def as_process(main: Callable[[], int]) -> int:
    """Run ``main`` as this process's whole work (a console entry, ``python -m``): a stop is
    caught from now on (:func:`capture_early`), and once ``main`` returns, further stops are
    ignored (:func:`ignore_stops`). Called in-process (a test, a user's script), ``main``
    itself leaves the stop handlers as it found them."""
    capture_early()
    try:
        return main()
    finally:
        ignore_stops()


_holding = 0  # depth of held_stops


@contextlib.contextmanager
def held_stops() -> Iterator[None]:
    """A stop signal that arrives inside is held until the block ends, then delivered to the
    handler that was in place (nested: the outermost delivers; off the main thread, where no
    handler can be set, nothing is held)."""
    global _holding
    if _holding or not _on_main_thread():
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
