"""The carrot's path clock (no ROS): which path time ``tau`` a node time stands for, and where
a carrot that (re)starts next to a robot already on its way should resume.

``tau = (now - origin) - start_time``; before ``tau = 0`` the carrot waits at the path's start.
The node passes its clock's time in; nothing here reads a clock.
"""

from __future__ import annotations

import math

import numpy as np

from .paths import CarrotPoint, Path

RESUME_SAMPLES = 4000  # path samples searched for the point nearest the robot
HEADING_WEIGHT_M = 0.2  # m: how much a heading mismatch counts against a near point


class PathClock:
    """Path time from node time (integer nanoseconds)."""

    def __init__(self, start_time: float = 0.0) -> None:
        self.start_time = start_time
        self.origin_ns: int | None = None  # node time of path time -start_time

    @property
    def started(self) -> bool:
        return self.origin_ns is not None

    def start(self, origin_ns: int) -> None:
        """Path time ``-start_time`` is node time ``origin_ns``."""
        self.origin_ns = origin_ns

    def resume(self, tau: float, now_ns: int) -> None:
        """Path time ``tau`` is now."""
        self.origin_ns = now_ns - round((tau + self.start_time) * 1e9)

    def shift(self, delta_ns: int) -> None:
        """The node's clock was stepped by ``delta_ns``: keep path time going as it was."""
        if self.origin_ns is not None:
            self.origin_ns += delta_ns

    def tau(self, now_ns: int) -> float:
        if self.origin_ns is None:
            return -self.start_time
        return (now_ns - self.origin_ns) * 1e-9 - self.start_time


def carrot_at(path: Path, tau: float, t: float) -> CarrotPoint:
    """The carrot at path time ``tau``, stamped ``t``: at rest on the start before ``tau = 0``."""
    if tau < 0.0:
        start = path.sample(0.0)
        return CarrotPoint(t, start.x, start.y, 0.0, 0.0)
    return path.sample(tau)._replace(t=t)


def nearest_time(path: Path, t_end: float, x: float, y: float, heading: float) -> float:
    """Path time in ``[0, t_end]`` of the point nearest ``(x, y)`` whose direction of travel is
    closest to ``heading`` (a figure eight crosses itself: the heading picks the branch).
    Bounded work: ``RESUME_SAMPLES`` samples, then a golden-section refinement."""

    def cost(t: float) -> float:
        c = path.sample(t)
        mismatch = 1.0 - math.cos(c.heading - heading) if c.speed > 1e-9 else 0.0
        return (c.x - x) ** 2 + (c.y - y) ** 2 + HEADING_WEIGHT_M ** 2 * mismatch

    times = np.linspace(0.0, t_end, RESUME_SAMPLES)
    costs = [cost(t) for t in times]
    k = int(np.argmin(costs))
    lo, hi = times[max(k - 1, 0)], times[min(k + 1, len(times) - 1)]
    ratio = (math.sqrt(5) - 1) / 2
    for _ in range(40):
        a, b = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
        if cost(a) < cost(b):
            hi = b
        else:
            lo = a
    return float((lo + hi) / 2)
