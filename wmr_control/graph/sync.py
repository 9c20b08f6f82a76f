"""Lockstep pairing of two inputs by stamp (no ROS): each stamp is computed exactly once.

In lockstep every block answers the sample of time ``t`` (its inputs stamped ``t``) with an
output stamped ``t``. Inputs may arrive in any order and may be repeated (the plant re-sends a
step until it is answered), so a block keeps its last answer and replays it for a repeat.
"""

from __future__ import annotations

from typing import Any, Generic, TypeVar

Out = TypeVar("Out")


class LockstepGate(Generic[Out]):
    """Pairs inputs ``a`` and ``b`` with equal integer stamps (nanoseconds)."""

    def __init__(self) -> None:
        self._latest: list[tuple[int, Any] | None] = [None, None]
        self.answered_stamp: int | None = None
        self.answer: Out | None = None

    def offer(self, slot: int, stamp: int, value: Any) -> tuple[str, Any, Any]:
        """Give input ``slot`` (0 or 1). Returns ``("compute", a, b)`` when both inputs of a new
        stamp are present, ``("repeat", None, None)`` when that stamp was answered already,
        and ``("wait", None, None)`` otherwise."""
        self._latest[slot] = (stamp, value)
        other = self._latest[1 - slot]
        if other is None or other[0] != stamp:
            return "wait", None, None
        if stamp == self.answered_stamp:
            return "repeat", None, None
        a, b = self._latest
        assert a is not None and b is not None
        return "compute", a[1], b[1]

    def went_back(self, stamp: int) -> bool:
        """Whether ``stamp`` is before the last answered one: lockstep time went back (the
        simulation restarted)."""
        return self.answered_stamp is not None and stamp < self.answered_stamp

    def reset(self) -> None:
        self.__init__()

    def answered(self, stamp: int, answer: Out) -> None:
        self.answered_stamp = stamp
        self.answer = answer


def due(stamp_ns: int, last_ns: int | None, period_ns: int) -> bool:
    """Lockstep: whether a block running every ``period_ns`` computes at ``stamp_ns`` (holding
    its output in between), given the stamp it last computed at; the batch loop's
    ``tick % every == 0`` for stamps on the step grid. A stamp before the last one (time went
    back: a restarted simulation) is due: a held output never outlives its time."""
    return (last_ns is None or stamp_ns < last_ns
            or stamp_ns // period_ns > last_ns // period_ns)


JITTER_MARGIN = 0.25  # share of a period that a real-time sample may come early


def due_realtime(stamp_ns: int, last_ns: int | None, period_ns: int) -> bool:
    """Real time: compute when at least a period (less a jitter margin) has passed since the
    last computation, so samples with jittery stamps are neither doubled nor skipped. A stamp
    before the last computed one is due too, so one sample stamped in the future cannot hold
    back the samples after it."""
    return (last_ns is None or stamp_ns < last_ns
            or stamp_ns - last_ns >= (1.0 - JITTER_MARGIN) * period_ns)
