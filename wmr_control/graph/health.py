"""A node's health as diagnostic_msgs would carry it (no ROS): the level, the message, the
achieved rate of what the node is there to do, and its counters as key/value strings.

Levels are diagnostic_msgs/DiagnosticStatus's: OK, WARN, ERROR (STALE is the aggregator's).
A node is WARN or ERROR when it is not doing its job: an input missing or stale (its
watchdog commanding zero), or its output rate under ``MIN_RATE_SHARE`` of the configured one.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

OK, WARN, ERROR = 0, 1, 2
LEVEL_NAMES = {OK: "OK", WARN: "WARN", ERROR: "ERROR"}
MIN_RATE_SHARE = 0.9


@dataclass(frozen=True)
class Problem:
    level: int
    message: str


@dataclass
class RateMeter:
    """Counts events (``count += 1``: nothing else on the hot path); ``sample(now)`` gives the
    rate since the previous sample, in events per second of the clock ``now`` is read on."""

    configured: float  # Hz
    count: int = 0
    _last: tuple[int, int] | None = field(default=None, repr=False)

    def sample(self, now_ns: int) -> float | None:
        """Events per second since the last call (None at the first call or when no time
        passed, e.g. simulated time standing still)."""
        last, self._last = self._last, (now_ns, self.count)
        if last is None or now_ns <= last[0]:
            return None
        return (self.count - last[1]) / ((now_ns - last[0]) * 1e-9)


def rate_problem(what: str, achieved: float | None, configured: float,
                 level: int = WARN) -> Problem | None:
    """A problem when ``what`` runs at under ``MIN_RATE_SHARE`` of ``configured`` Hz."""
    if achieved is None or configured <= 0 or achieved >= MIN_RATE_SHARE * configured:
        return None
    return Problem(level, f"{what} at {achieved:.3g} Hz, under {MIN_RATE_SHARE:.0%} of "
                   f"{configured:g} Hz")


def summary(problems: Iterable[Problem | None]) -> tuple[int, str]:
    """(level, message): the worst level, and the messages of that level (``OK`` if none)."""
    found = [p for p in problems if p is not None]
    if not found:
        return OK, "OK"
    worst = max(p.level for p in found)
    return worst, "; ".join(p.message for p in found if p.level == worst)


def fmt(value: object) -> str:
    """A value as diagnostic_updater's ``add`` writes it: numbers plainly, booleans as
    True/False, rates to 4 digits."""
    if isinstance(value, float):
        return "nan" if math.isnan(value) else f"{value:.4g}"
    return str(value)


def key_values(values: Mapping[str, object]) -> list[tuple[str, str]]:
    return [(k, fmt(v)) for k, v in values.items()]
