"""Progress of a long command on stderr: a tqdm bar (done, rate, time left) on a terminal, plain
lines at most every ``every_s`` seconds (and at the end) where stderr is not one (CI logs, a
pipe), nothing with ``--quiet``. ``wmr simulate``, ``bringup``, ``sweep``, ``tune`` and
``animate`` use it; ``wmr record``, which runs until stopped, has no total: a count, its rate
and the time so far."""

from __future__ import annotations

import functools
import math
import sys
import time
from collections.abc import Callable
from typing import IO, Any

LINE_EVERY_S = 1.0  # s between two plain lines


class Progress:
    """``total`` units of work (``unit``: "s" simulated, "runs", "frames"; None: a count with
    no end, as ``record``'s messages), reported with :meth:`update_to` (done so far) or
    :meth:`fraction`; :meth:`close` ends the bar. ``clock`` times the plain lines (the tests
    step it); ``terminal`` overrides the stream's isatty."""

    def __init__(self, total: float | None, unit: str, desc: str,
                 stream: IO[str] | None = None,
                 quiet: bool = False, every_s: float = LINE_EVERY_S,
                 terminal: bool | None = None,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        self.total = math.inf if total is None else float(total)
        self.unit, self.desc = unit, desc
        self.stream = stream or sys.stderr
        self.quiet, self.every_s, self.clock = quiet, every_s, clock
        self.done = 0.0
        self.printed = 0.0  # what the last plain line said was done
        self.start = self.last = clock()
        is_terminal = terminal if terminal is not None else _isatty(self.stream)
        self._bar: Any = None
        if not quiet and is_terminal:
            counted = total is None
            self._bar = _bar_class()(
                total=None if counted else self.total, unit=unit, desc=desc, file=self.stream,
                dynamic_ncols=True, leave=True, mininterval=0.2,
                bar_format=("{desc}: {n:.0f} {unit} [{elapsed}, {rate_fmt}]" if counted else
                            "{l_bar}{bar}| {n:.4g}/{total:.4g} {unit} [{elapsed}<{remaining}, "
                            "{rate_fmt}]"))

    def fraction(self, share: float) -> None:
        """Report ``share`` (0 to 1) of the total done."""
        self.update_to(share * self.total)

    def update_to(self, done: float) -> None:
        """Report ``done`` units done so far."""
        if self.quiet:
            return
        done = min(float(done), self.total)
        if self._bar is not None:
            self._bar.update(done - self._bar.n)
            self.done = done
            return
        self.done = done
        now = self.clock()
        if now - self.last < self.every_s and done < self.total:
            return
        self.last = now
        self.printed = done
        print(self.line(now), file=self.stream, flush=True)

    def line(self, now: float | None = None) -> str:
        """The plain line for what is done: count, share, rate and time left."""
        elapsed = max((self.clock() if now is None else now) - self.start, 1e-9)
        rate = self.done / elapsed
        if math.isinf(self.total):  # a count with no end
            return (f"  {self.desc}: {_amount(self.done)} {self.unit}, {rate:.3g} {self.unit}/s, "
                    f"{elapsed:.0f} s so far")
        left = (self.total - self.done) / rate if rate > 0 else math.inf
        share = 100 * self.done / self.total if self.total > 0 else 100.0
        return (f"  {self.desc}: {_amount(self.done)}/{_amount(self.total)} {self.unit} "
                f"({share:.1f} %), {rate:.3g} {self.unit}/s, {left:.0f} s left")

    def write(self, line: str) -> None:
        """A line of its own on the stream (above the bar on a terminal, not through it)."""
        if self._bar is not None:
            self._bar.write(line, file=self.stream)
        else:
            print(line, file=self.stream, flush=True)

    def close(self) -> None:
        """End the bar; in plain lines, say what was done last if no line said it yet."""
        if self._bar is not None:
            self._bar.close()
            self._bar = None
        elif not self.quiet and self.done > self.printed:
            self.printed = self.done
            print(self.line(), file=self.stream, flush=True)

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


@functools.cache
def _bar_class() -> type:
    """tqdm without its monitor thread (a thread that outlives every bar): each update here is
    reported by the caller, so there is nothing for it to refresh."""
    from tqdm import tqdm

    class Bar(tqdm):  # type: ignore[misc]
        monitor_interval = 0

    return Bar


def _amount(value: float) -> str:
    """A count as a whole number where it is one (10000, not 1e+04), else four digits."""
    return str(int(value)) if value == int(value) else f"{value:.4g}"


def _isatty(stream: IO[str]) -> bool:
    try:
        return stream.isatty()
    except (AttributeError, ValueError):  # a closed or stand-in stream
        return False
