"""The carrot's path clock (no ROS): which path time ``tau`` a node time stands for, and where
a carrot that (re)starts next to a robot already on its way should resume.

``tau = (now - origin) - start_time``; before ``tau = 0`` the carrot waits at the path's start.
The node passes its clock's time in; nothing here reads a clock.

The start: by default the carrot starts ``lead`` metres (arc length) ahead of the robot along
the path, ``lead`` = ``fbl.rho``'s default, so a robot on the path's start, heading along the
tangent, starts with ``e_l = 0`` and ``e_theta = 0`` (no reverse, no saturation at t = 0);
``lead = 0`` is the paper's start (robot on the carrot, ``e_l(0) = -rho``). :func:`time_ahead`
turns the lead into path time.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from wmr_control.base.jit import kernel
from wmr_control.base.spec import ParamGroup, param
from wmr_control.model.plant import Pose
from wmr_control.paths.reference import CarrotPoint, Path


def lead_param() -> Any:
    """The ``lead`` field (the carrot node's ``lead``, ``wmr simulate``'s ``initial.lead``)."""
    return param(0.05, "m", "the carrot starts this far ahead of the robot along the path: "
                 "e_l(0) = 0 at lead = fbl.rho (set both together); 0 is the paper's start "
                 "(robot on the carrot, e_l(0) = -rho)", "fbl.rho's default", minimum=0.0,
                 maximum=10.0, bounds="0 to 10 m")


def ramp_param() -> Any:
    """The ``ramp`` field (the carrot node's ``ramp``, ``wmr simulate``'s ``initial.ramp``)."""
    return param(1.0, "s", "the carrot starts at rest and reaches the path's timing after this "
                 "time, uniformly accelerated (half of it late); 0: at the path's speed at "
                 "once, as in the paper", "design value: no saturated voltage at the start",
                 minimum=0.0, maximum=60.0, bounds="0 to 60 s")


@dataclass(frozen=True)
class CarrotStart(ParamGroup):
    """How the carrot starts a path (or a plan, a goal, a resumed path) next to the robot."""

    prefix = ""

    lead: float = lead_param()
    ramp: float = ramp_param()
    replan_blend: float = param(1.0, "m", "a replan moves the carrot onto the new path over "
                                "this distance along it (a cubic Hermite curve: position, "
                                "velocity and heading continuous); 0: at once",
                                "design value: a 0.2 m move turns the reference by ~17 deg",
                                minimum=0.0, maximum=100.0, bounds="0 to 100 m")

AT_START_M = 0.1  # a robot this close to the path's start starts the path from the beginning
RESUME_SAMPLES = 4000  # path samples searched for the point nearest the robot
HEADING_WEIGHT_M = 0.2  # m: how much a heading mismatch counts against a near point
NEAR_TIE_M = 0.01  # m: points this much farther than the nearest count as as near (earliest)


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


LEAD_STEPS = 256  # path samples per lead searched (bounded work)


def time_ahead(path: Path, tau: float, distance: float, t_end: float) -> float:
    """The first path time after ``tau`` (at most ``t_end``, the path's end) whose point is
    ``distance`` [m] from the point at ``tau``: the carrot's start ``lead`` ahead. A distance,
    not an arc length, so that ``e_l(0) = d - rho = 0`` exactly for ``lead = rho`` (the two
    differ by ``lead^3 kappa^2 / 24``: 1.3 um for 5 cm on a 2 m circle). Samples
    ``LEAD_STEPS`` per lead at the path's peak speed (``sample_many``: the same numbers as
    ``sample``), then bisection in the crossing step. Paths are frozen: the answer is kept (a
    run asks twice, for its start pose and its carrot; a sweep's runs share it)."""
    try:
        hash(path)
    except TypeError:  # a path with a list in it
        return _time_ahead(path, tau, distance, t_end)
    return _kept_time_ahead(path, tau, distance, t_end)


def _time_ahead(path: Path, tau: float, distance: float, t_end: float) -> float:
    if distance <= 0.0 or tau >= t_end:
        return min(tau, t_end)
    x0, y0 = path.sample(tau)[1:3]

    def reached(x: float, y: float) -> bool:
        return math.hypot(x - x0, y - y0) - distance >= 0.0

    dt = distance / max(path.peak_speed, 1e-9) / LEAD_STEPS
    t = tau
    for _ in range(100):  # the carrot may be slower than its peak
        times = [t]
        while len(times) <= LEAD_STEPS and times[-1] < t_end:  # the next steps, sampled at once
            times.append(min(times[-1] + dt, t_end))
        xy = path.sample_many(np.array(times[1:]))[:, :2].tolist()
        for t_next, (x, y) in zip(times[1:], xy, strict=True):
            if reached(x, y):
                lo, hi = t, t_next
                for _ in range(60):
                    mid = 0.5 * (lo + hi)
                    lo, hi = (lo, mid) if reached(*path.sample(mid)[1:3]) else (mid, hi)
                return hi
            t = t_next
        if t >= t_end:
            break
    return t


_kept_time_ahead = functools.lru_cache(maxsize=8)(_time_ahead)  # a few paths: plans are big


@kernel("(f8, f8)")
def warp(tau: float, ramp: float) -> tuple[float, float]:
    """(path time since the start, its rate) at ``tau`` seconds after the carrot set off: over
    the first ``ramp`` seconds the carrot accelerates uniformly from rest to the path's own
    timing (``s = tau^2 / (2 ramp)``, rate ``tau / ramp``), then keeps it (``s = tau - ramp/2``)."""
    if ramp <= 0.0 or tau >= ramp:
        return tau - 0.5 * max(ramp, 0.0), 1.0
    return 0.5 * tau * tau / ramp, tau / ramp


@kernel("(f8[::1], f8)")
def _warp_many(taus: np.ndarray, ramp: float) -> tuple[np.ndarray, np.ndarray]:
    """:func:`warp` at each of ``taus``."""
    s, rate = np.empty(len(taus)), np.empty(len(taus))
    for k in range(len(taus)):
        s[k], rate[k] = warp(taus[k], ramp)
    return s, rate


def carrot_at(path: Path, tau: float, t: float, offset: float = 0.0, ramp: float = 0.0,
              corners: CornerSchedule | None = None) -> CarrotPoint:
    """The carrot ``tau`` seconds after it set off from path time ``offset``, stamped ``t``:
    before ``tau = 0`` at rest at ``offset``'s point; for ``tau < ramp`` speeding up
    (:func:`warp`: position at the warped path time, velocity and heading rate scaled by the
    rate, the curvature kept); with ``corners``, slowed where the path turns fast
    (:class:`CornerSchedule`, the rates multiplied)."""
    if tau < 0.0:
        start = path.sample(offset)
        return CarrotPoint(t, start.x, start.y, 0.0, 0.0)
    path_time, rate = path_time_at(tau, offset, ramp, corners)
    p = path.sample(path_time)
    if rate == 1.0:
        return p._replace(t=t)
    return CarrotPoint(t, p.x, p.y, p.vx * rate, p.vy * rate, p.omega * rate)


def carrots_at(path: Path, taus: np.ndarray, offset: float = 0.0, ramp: float = 0.0,
               corners: CornerSchedule | None = None) -> np.ndarray:
    """:func:`carrot_at` for many ``taus >= 0`` at once: an (n, 5) array of x, y, vx, vy, omega
    (the batch loop's open-loop carrot; the same path, warp and corner code)."""
    taus = np.asarray(taus, dtype=np.float64)
    if len(taus) and not taus.min() >= 0.0:
        raise ValueError("carrots_at: every tau must be >= 0")
    path_time, rate = path_times_at(taus, offset, ramp, corners)
    out = path.sample_many(path_time)
    out[:, 2:] *= rate[:, None]  # vx, vy, omega (x 1.0 where the rate is the path's own)
    return out


def path_times_at(taus: np.ndarray, offset: float, ramp: float,
                  corners: CornerSchedule | None = None) -> tuple[np.ndarray, np.ndarray]:
    """:func:`path_time_at` for many ``taus >= 0``: (path times, rates)."""
    s, rate = _warp_many(np.asarray(taus, dtype=np.float64), float(ramp))
    if corners is None:
        return offset + s, rate
    path_time, share = corners.path_times(corners.nominal_time(offset) + s)
    return path_time, rate * share


def path_time_at(tau: float, offset: float, ramp: float, corners: CornerSchedule | None = None
                 ) -> tuple[float, float]:
    """(path time, its rate) ``tau`` seconds after the carrot set off from path time
    ``offset`` (see :func:`carrot_at`); ``offset`` before it sets off."""
    if tau < 0.0:
        return offset, 0.0
    s, rate = warp(float(tau), float(ramp))
    if corners is None:
        return offset + s, rate
    path_time, share = corners.path_time(corners.nominal_time(offset) + s)
    return path_time, rate * share


@dataclass(frozen=True)
class ReplanBlend:
    """A replan's move from where the carrot was onto the new path, spread over the next
    ``span`` of path time from path time ``p0`` (a distance along the path, not a time: a slow
    carrot moves sideways as gently as a fast one). The carrot is the new path's point plus an
    offset that goes from ``(dx, dy)`` to 0 along a cubic Hermite curve in ``u = (p - p0) /
    span``, leaving with slope ``(mx, my)`` per unit ``u``: the carrot's velocity at the replan
    (the path's and any earlier blend's) is kept, so position, velocity and heading are
    continuous through any number of replans; its heading rate is the blended velocity's."""

    dx: float
    dy: float
    mx: float
    my: float
    p0: float
    span: float

    @staticmethod
    def start(old: CarrotPoint, new: CarrotPoint, path_time: float, rate: float,
              span: float) -> ReplanBlend | None:
        """The blend from the carrot ``old`` (as it was, moving) to ``new`` (the new path's
        point at ``path_time``, advancing at ``rate``); None when ``span`` is 0."""
        if span <= 0.0:
            return None
        du = rate / span  # du/dt
        mx = (old.vx - new.vx) / du if du > 1e-9 else 0.0
        my = (old.vy - new.vy) / du if du > 1e-9 else 0.0
        return ReplanBlend(old.x - new.x, old.y - new.y, mx, my, path_time, span)

    def apply(self, c: CarrotPoint, path_time: float, rate: float) -> CarrotPoint:
        """The carrot ``c`` of the new path at ``path_time`` (advancing at ``rate`` path
        seconds per second), moved by what is left of the blend."""
        u = min(max((path_time - self.p0) / self.span, 0.0), 1.0)
        if u >= 1.0:
            return c
        u2, u3 = u * u, u * u * u
        h, g = 2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u  # Hermite basis: value, slope at 0
        dh, dg = 6 * u2 - 6 * u, 3 * u2 - 4 * u + 1
        ddh, ddg = 12 * u - 6, 6 * u - 4
        du = rate / self.span  # du/dt (the rate's own change left out)
        vx = c.vx + (self.dx * dh + self.mx * dg) * du
        vy = c.vy + (self.dy * dh + self.my * dg) * du
        ax = -c.omega * c.vy + (self.dx * ddh + self.mx * ddg) * du * du  # path's turn + blend
        ay = c.omega * c.vx + (self.dy * ddh + self.my * ddg) * du * du
        speed2 = vx * vx + vy * vy
        omega = (vx * ay - vy * ax) / speed2 if speed2 > 1e-12 else 0.0
        return CarrotPoint(c.t, c.x + self.dx * h + self.mx * g, c.y + self.dy * h + self.my * g,
                           vx, vy, omega)


def blend_span(distance: float, speed: float, path_time: float, duration: float) -> float:
    """The path time a replan's blend spans: ``distance`` (``replan_blend``) at the path's
    ``speed``, but no more than the path left after ``path_time`` (a blend longer than what is
    left would leave the carrot off the path's end, still carrying the offset)."""
    return max(min(distance / max(speed, 1e-9), duration - path_time), 0.0)


def replan_offset(tau: float, ramp: float, path_time: float,
                  corners: CornerSchedule | None = None) -> float:
    """The offset (:func:`path_time_at`) that puts a carrot ``tau`` seconds after it set off
    at ``path_time`` of a new path (its ``corners``) with its pace kept (the start ramp's phase
    too): a replan moves the reference only as far as the new geometry does, and never stops
    it. ``corners``' maps extend as identity below 0, so any ``path_time`` is reached."""
    s, _ = warp(max(float(tau), 0.0), float(ramp))
    if corners is None:
        return path_time - s
    return corners.path_time(corners.nominal_time(path_time) - s)[0]


def nearest_time_between(path: Path, lo: float, hi: float, x: float, y: float,
                         samples: int = 64) -> float:
    """Path time in ``[lo, hi]`` of the sample nearest ``(x, y)`` (``samples`` + 1 samples,
    then the nearest point of the segments beside it): a robot's progress along the stretch of
    path behind its carrot."""
    if not hi > lo:
        return float(lo)
    times = np.linspace(lo, hi, samples + 1)
    pts = path.sample_many(times)
    d2 = (pts[:, 0] - x) ** 2 + (pts[:, 1] - y) ** 2
    k = int(np.argmin(d2))
    best_t, best = float(times[k]), float(d2[k])
    for j in (k - 1, k):  # the segments on either side of the nearest sample
        if 0 <= j < samples:
            ax, ay, bx, by = pts[j, 0], pts[j, 1], pts[j + 1, 0], pts[j + 1, 1]
            dx, dy = bx - ax, by - ay
            length2 = dx * dx + dy * dy
            if length2 > 0.0:
                u = min(max(((x - ax) * dx + (y - ay) * dy) / length2, 0.0), 1.0)
                d = (ax + u * dx - x) ** 2 + (ay + u * dy - y) ** 2
                if d < best:
                    best, best_t = d, float(times[j] + u * (times[j + 1] - times[j]))
    return best_t


def nearest_time(path: Path, t_end: float, x: float, y: float, heading: float) -> float:
    """Path time in ``[0, t_end]`` of the point nearest ``(x, y)`` whose direction of travel is
    closest to ``heading`` (a figure eight crosses itself: the heading picks the branch), the
    earliest of near-equal ones (a closed path's start, not its end). Bounded work:
    ``RESUME_SAMPLES`` samples, then a golden-section refinement."""

    def cost(t: float) -> float:
        c = path.sample(t)
        mismatch = 1.0 - math.cos(c.heading - heading) if c.speed > 1e-9 else 0.0
        return (c.x - x) ** 2 + (c.y - y) ** 2 + HEADING_WEIGHT_M ** 2 * mismatch

    times = np.linspace(0.0, t_end, RESUME_SAMPLES)
    costs = np.array([cost(t) for t in times])
    # the earliest of near-equal minima (a closed path's start, not its end): the best sample
    # of the first run of samples within the tie of the best
    near = costs <= costs.min() + NEAR_TIE_M ** 2
    first = int(np.argmax(near))
    run = int(np.argmin(near[first:])) or len(near) - first  # its length (to the end: all)
    k = first + int(np.argmin(costs[first:first + run]))
    lo, hi = times[max(k - 1, 0)], times[min(k + 1, len(times) - 1)]
    ratio = (math.sqrt(5) - 1) / 2
    for _ in range(40):
        a, b = hi - ratio * (hi - lo), lo + ratio * (hi - lo)
        if cost(a) < cost(b):
            hi = b
        else:
            lo = a
    return float((lo + hi) / 2)


@dataclass(frozen=True)
class CornerParams(ParamGroup):
    """The carrot slowing where the path turns fast (as Nav2's Regulated Pure Pursuit regulates
    its speed by curvature): off by default."""

    prefix = "corner"

    min_radius: float = param(0.0, "m", "the carrot slows to min(1, R / min_radius) of the "
                              "path's speed where the path's turn radius R, seen over "
                              "+-window (window / the heading change weighted by a triangle), "
                              "is below it; 0: off",
                              "off (the paper's timing)", minimum=0.0, maximum=100.0,
                              bounds="0 (off) to 100 m")
    window: float = param(0.25, "m", "half the arc length over which the heading change is "
                          "measured (a corner is seen this far before and after it)",
                          "design value: about 2 rho + the robot's overshoot", minimum=0.01,
                          maximum=10.0, bounds="1 cm to 10 m")
    min_share: float = param(0.2, "1", "the slowest the carrot gets, as a share of the path's "
                             "speed", "design value", minimum=0.01, maximum=1.0,
                             bounds="(0, 1]: the carrot never stops")


CORNER_STEP_M = 0.002  # m of path between the schedule's samples
MAX_CORNER_SAMPLES = 2_000_000


class CornerSchedule:
    """Path time ``tau = S(u)`` from nominal time ``u`` (what the path's own timing would be)
    with ``dS/du = share(tau)``, the carrot's speed share: ``min(1, R / min_radius)`` (at least
    ``min_share``) with ``R = window / sum |dpsi| (1 - |s' - s| / window)``, the heading turns
    ``dpsi`` of the path within ``window`` of arc length ``s`` weighted by a triangle (``1 /
    kappa`` on a circle; a corner's turn ramps in and out, so the speed changes continuously).
    A table over ``[0, t_end]``, linear between samples; past its end the path's own timing."""

    def __init__(self, path: Path, params: CornerParams, t_end: float) -> None:
        speed = max(path.peak_speed, 1e-9)
        n = int(min(max(t_end * speed / CORNER_STEP_M, 2), MAX_CORNER_SAMPLES))
        tau = np.linspace(0.0, t_end, n + 1)
        pts = [path.sample(t) for t in tau]
        xy = np.array([(p.x, p.y) for p in pts])
        arc = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(xy, axis=0).T))))
        step = np.diff(xy, axis=0)
        moving = np.hypot(*step.T) > 0
        heading = np.arctan2(step[:, 1], step[:, 0])
        heading = np.unwrap(np.where(moving, heading, np.nan)[moving]) if moving.any() else (
            np.zeros(0))
        mid = 0.5 * (arc[:-1] + arc[1:])[moving]
        if len(mid) < 2 or arc[-1] <= 0.0:
            share = np.ones_like(tau)
        else:
            # the heading on a uniform arc grid, its turn per sample, and the turn seen
            # through a triangle of half-width `window` (a corner's turn ramps in and out)
            grid = np.arange(0.0, arc[-1] + CORNER_STEP_M, CORNER_STEP_M)
            turn = np.abs(np.diff(np.interp(grid, mid, heading), prepend=heading[0]))
            half = max(int(round(params.window / CORNER_STEP_M)), 1)
            kernel = 1.0 - np.abs(np.arange(-half, half + 1)) / (half + 1)
            seen = np.convolve(turn, kernel, mode="same")
            radius = params.window / np.maximum(np.interp(arc, grid, seen), 1e-300)
            share = np.clip(radius / params.min_radius, params.min_share, 1.0)
        self.tau = tau
        self.share = share
        # du = dtau / share, trapezoid in 1 / share
        inv = 1.0 / share
        self.u = np.concatenate(([0.0], np.cumsum(0.5 * (inv[1:] + inv[:-1]) * np.diff(tau))))

    def path_time(self, u: float) -> tuple[float, float]:
        """(path time, its rate dtau/du) at nominal time ``u``."""
        tau, share = self.path_times(np.array([u], dtype=np.float64))
        return float(tau[0]), float(share[0])

    def path_times(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`path_time` at each of the nominal times ``u``: (path times, rates)."""
        after, before = u >= self.u[-1], u <= 0.0
        tau = np.where(after, self.tau[-1] + (u - self.u[-1]),
                       np.where(before, u, np.interp(u, self.u, self.tau)))
        share = np.where(after, 1.0, np.where(before, self.share[0],
                                              np.interp(u, self.u, self.share)))
        return tau, share

    def nominal_time(self, tau: float) -> float:
        """Inverse of :meth:`path_time`."""
        if tau >= self.tau[-1]:
            return float(self.u[-1] + (tau - self.tau[-1]))
        return float(np.interp(tau, self.tau, self.u)) if tau > 0.0 else tau

    def extra_time(self, t_end: float) -> float:
        """How much longer than the path's own timing the carrot takes to reach ``t_end``."""
        return self.nominal_time(t_end) - t_end


def resume_time(path: Path, t_end: float, robot: Pose) -> float | None:
    """Where a (re)started carrot picks the path up for a robot already on its way: None for a
    robot at the path's start (start it), else the path time nearest the robot."""
    start = path.sample(0.0)
    if math.hypot(robot.x - start.x, robot.y - start.y) <= AT_START_M:
        return None
    return nearest_time(path, t_end, robot.x, robot.y, robot.theta)
