"""Time-parametrised reference paths for the carrot point C_p (paper Section III-B, IV).

Each path gives the carrot's position and analytic velocity at time ``t`` in ``odom``
(x_ref, y_ref, x_ref_dot, y_ref_dot of eq. 8-13). The paper gives no numbers; the shapes below
are this package's exact definitions of its experiments (ERRATA.md, "What the paper does not give"):

============  ==================================================================================
line          ``p(t) = v t (cos psi, sin psi)``
circle        radius ``R`` about ``(0, R)``, counter-clockwise from the origin at speed ``v``
square        side ``s`` from the origin, counter-clockwise, sharp corners, speed ``v``
mixed         Fig. 6-7: ``x = v t``, ``y = A asin(k sin(2 pi t / P)) / asin(k)``: straight
              flanks, rounded but sharp turns at the peaks: ``t = 5, 15, 25, 35 s`` (``P = 20 s``)
lemniscate    Fig. 8-9: lemniscate of Gerono ``x = a sin(w t)``, ``y = a sin(w t) cos(w t)``,
              ``w = 2 pi / P``; eight full cycles in 360 s for ``P = 45 s``
waypoints     a polyline through given points at constant speed (optionally closed)
============  ==================================================================================

After a finite path's end (line excepted) the carrot stays at the last point with zero velocity.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import numpy as np

from .params import ParameterError, ParamGroup, numeric_fields, param, positive


class CarrotPoint(NamedTuple):
    """The carrot at one instant: position [m] and velocity [m/s] in ``odom``."""

    t: float
    x: float
    y: float
    vx: float
    vy: float
    omega: float = 0.0  # heading rate of the reference [rad/s]: speed times path curvature

    @property
    def heading(self) -> float:
        """Direction of travel [rad] (0 when at rest)."""
        return math.atan2(self.vy, self.vx)

    def at(self, t: float) -> CarrotPoint:
        """The carrot moved on at its velocity to time ``t`` (first-order; for a carrot sample
        slightly older than the feedback it is compared with)."""
        dt = t - self.t
        return CarrotPoint(t, self.x + self.vx * dt, self.y + self.vy * dt, self.vx, self.vy,
                           self.omega)

    @property
    def speed(self) -> float:
        return math.hypot(self.vx, self.vy)

    @property
    def curvature(self) -> float:
        """Signed curvature of the path at the carrot [1/m] (0 at rest)."""
        v = self.speed
        return self.omega / v if v > 1e-9 else 0.0


class Path(ParamGroup):
    """A time-parametrised path. Subclasses are frozen dataclasses of their parameters."""

    name: ClassVar[str] = ""
    default_duration: ClassVar[float] = 0.0

    def sample(self, t: float) -> CarrotPoint:
        raise NotImplementedError

    def polyline(self, t_end: float, spacing: float = 0.005) -> np.ndarray:
        """Geometric path traced over ``[0, t_end]`` as an (n, 2) array, points ``spacing`` m apart
        or closer (corners included)."""
        speed = max(self.max_speed(t_end), 1e-6)
        n = int(math.ceil(t_end * speed / spacing)) + 1
        times = np.union1d(np.linspace(0.0, t_end, max(n, 2)), self.corner_times(t_end))
        return np.array([(p.x, p.y) for p in map(self.sample, times)])

    def max_speed(self, t_end: float) -> float:
        times = np.linspace(0.0, t_end, 2001)
        return max(math.hypot(p.vx, p.vy) for p in map(self.sample, times))

    def corner_times(self, t_end: float) -> np.ndarray:
        """Times of velocity discontinuities in ``[0, t_end]``."""
        return np.empty(0)


@dataclass(frozen=True)
class Line(Path):
    name = prefix = "line"
    default_duration = 20.0
    speed: float = positive(0.5, "m/s", "carrot speed", "design value")
    heading: float = param(0.0, "rad", "direction of the line", "design value")

    def sample(self, t: float) -> CarrotPoint:
        c, s = math.cos(self.heading), math.sin(self.heading)
        v = self.speed
        return CarrotPoint(t, v * t * c, v * t * s, v * c, v * s)


@dataclass(frozen=True)
class Circle(Path):
    name = prefix = "circle"
    default_duration = 2 * math.pi * 2.0 / 0.5
    radius: float = positive(2.0, "m", "circle radius", "design value")
    speed: float = positive(0.5, "m/s", "carrot speed", "design value")

    def sample(self, t: float) -> CarrotPoint:
        w = self.speed / self.radius
        a = w * t
        return CarrotPoint(t, self.radius * math.sin(a), self.radius * (1 - math.cos(a)),
                           self.speed * math.cos(a), self.speed * math.sin(a), w)


@dataclass(frozen=True)
class Waypoints(Path):
    """Constant-speed polyline through ``points`` (a tuple of (x, y)); ``closed`` returns home."""

    name = prefix = "waypoints"
    default_duration = 0.0
    speed: float = positive(0.5, "m/s", "carrot speed", "design value")
    points: tuple[tuple[float, float], ...] = ((0.0, 0.0), (1.0, 0.0))
    closed: bool = False

    def __post_init__(self) -> None:
        pts = tuple((float(x), float(y)) for x, y in self.points)
        if len(pts) < 2:
            raise ParameterError("waypoints.points: need at least two waypoints")
        if not all(math.isfinite(c) for p in pts for c in p):
            raise ParameterError("waypoints.points: waypoints must be finite")
        if self.closed and pts[0] != pts[-1]:
            pts = pts + (pts[0],)
        object.__setattr__(self, "points", pts)
        object.__setattr__(self, "closed", bool(self.closed))
        super().__post_init__()
        seg = np.diff(np.array(pts), axis=0)
        lengths = np.hypot(seg[:, 0], seg[:, 1])
        if np.any(lengths <= 0):
            raise ParameterError("waypoints.points: consecutive waypoints must differ")
        object.__setattr__(self, "_times", np.concatenate(([0.0], np.cumsum(lengths))) / self.speed)

    @property
    def duration(self) -> float:
        return float(self._times[-1])  # type: ignore[attr-defined]

    def sample(self, t: float) -> CarrotPoint:
        times = self._times  # type: ignore[attr-defined]
        if t >= times[-1]:
            x, y = self.points[-1]
            return CarrotPoint(t, x, y, 0.0, 0.0)
        t_clamped = max(t, 0.0)
        k = min(int(np.searchsorted(times, t_clamped, side="right")) - 1, len(times) - 2)
        (x0, y0), (x1, y1) = self.points[k], self.points[k + 1]
        span = times[k + 1] - times[k]
        s = (t_clamped - times[k]) / span
        return CarrotPoint(t, x0 + s * (x1 - x0), y0 + s * (y1 - y0), (x1 - x0) / span,
                           (y1 - y0) / span)

    def corner_times(self, t_end: float) -> np.ndarray:
        times = self._times  # type: ignore[attr-defined]
        return times[times <= t_end]


@dataclass(frozen=True)
class Square(Path):
    name = prefix = "square"
    default_duration = 4 * 4.0 / 0.5
    side: float = positive(4.0, "m", "side length", "design value")
    speed: float = positive(0.5, "m/s", "carrot speed", "design value")

    @property
    def _polygon(self) -> Waypoints:
        s = self.side
        return Waypoints(speed=self.speed, points=((0, 0), (s, 0), (s, s), (0, s)), closed=True)

    def sample(self, t: float) -> CarrotPoint:
        return self._polygon.sample(t)

    def corner_times(self, t_end: float) -> np.ndarray:
        return self._polygon.corner_times(t_end)


@dataclass(frozen=True)
class Mixed(Path):
    name = prefix = "mixed"
    default_duration = 40.0
    speed: float = positive(0.4, "m/s", "forward speed v along x", "design value")
    amplitude: float = positive(1.5, "m", "lateral amplitude A", "design value")
    period: float = positive(20.0, "s", "period P: sharp turns at t = P/4 + k P/2",
                             "paper Fig. 7: sharper near t = 5, 15, 25, 35 s")
    sharpness: float = param(0.98, "1", "k in (0, 1): 0 is a sine, 1 a triangle wave",
                             "design value: turn radius 0.47 m at the peaks",
                             minimum=0.0, maximum=1.0, min_exclusive=True, max_exclusive=True)

    def sample(self, t: float) -> CarrotPoint:
        w = 2 * math.pi / self.period
        k = self.sharpness
        s, c = math.sin(w * t), math.cos(w * t)
        scale = self.amplitude / math.asin(k)
        y = scale * math.asin(k * s)
        g = 1 - (k * s) ** 2
        vy = scale * k * w * c / math.sqrt(g)
        ay = scale * k * w * w * s * (k * k - 1) / g ** 1.5
        return CarrotPoint(t, self.speed * t, y, self.speed, vy, heading_rate(self.speed, vy,
                                                                              0.0, ay))


@dataclass(frozen=True)
class Lemniscate(Path):
    name = prefix = "lemniscate"
    default_duration = 360.0
    size: float = positive(2.5, "m", "half-width a of the figure eight", "design value")
    period: float = positive(45.0, "s", "time of one cycle", "paper Fig. 8: 8 cycles in 360 s")

    def sample(self, t: float) -> CarrotPoint:
        w = 2 * math.pi / self.period
        a = self.size
        s, c = math.sin(w * t), math.cos(w * t)
        vx, vy = a * w * c, a * w * (c * c - s * s)
        ax, ay = -a * w * w * s, -4 * a * w * w * s * c
        return CarrotPoint(t, a * s, a * s * c, vx, vy, heading_rate(vx, vy, ax, ay))


def heading_rate(vx: float, vy: float, ax: float, ay: float) -> float:
    """d/dt atan2(vy, vx) [rad/s] from velocity and acceleration."""
    v2 = vx * vx + vy * vy
    return (vx * ay - vy * ax) / v2 if v2 > 1e-18 else 0.0


PATHS: dict[str, type[Path]] = {cls.name: cls for cls in (Line, Circle, Square, Mixed, Lemniscate)}


def make_path(name: str, overrides: Mapping[str, Any] | None = None) -> Path:
    """A named path with ``<name>.*`` overrides (``lemniscate.size``), validated."""
    try:
        cls = PATHS[name]
    except KeyError:
        raise ParameterError(
            f"unknown trajectory {name!r} (choose from {', '.join(PATHS)})") from None
    return cls().replace(dict(overrides or {}))


def path_from_points(points: Sequence[Sequence[float]], speed: float,
                     closed: bool = False) -> Waypoints:
    """A waypoint path (for a planner's nav_msgs/Path, later)."""
    return Waypoints(speed=speed, points=tuple((float(p[0]), float(p[1])) for p in points),
                     closed=closed)


def path_fields(name: str) -> list[str]:
    return [f"{name}.{f.name}" for f in numeric_fields(PATHS[name])]
