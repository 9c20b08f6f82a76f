"""Time-parametrised reference paths for the carrot point C_p (paper Section III-B, IV).

Each path gives the carrot's position and analytic velocity at time ``t`` in ``odom``
(x_ref, y_ref, x_ref_dot, y_ref_dot of eq. 8-13). The paper gives no numbers; the shapes below
are this package's exact definitions of its experiments (docs/errata.md, "What the paper does
not give"):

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

import functools
import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import numpy as np

from wmr_control.base.jit import hypot, kernel
from wmr_control.base.spec import ParameterError, ParamGroup, numeric_fields, param, positive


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
        return carrot_heading(self.vx, self.vy)

    def at(self, t: float) -> CarrotPoint:
        """The carrot moved on at its velocity to time ``t`` (first-order; for a carrot sample
        slightly older than the feedback it is compared with)."""
        dt = t - self.t
        return CarrotPoint(t, self.x + self.vx * dt, self.y + self.vy * dt, self.vx, self.vy,
                           self.omega)

    @property
    def speed(self) -> float:
        return carrot_speed(self.vx, self.vy)

    @property
    def curvature(self) -> float:
        """Signed curvature of the path at the carrot [1/m] (0 at rest)."""
        return carrot_curvature(self.vx, self.vy, self.omega)


@kernel("(f8, f8)")
def carrot_heading(vx: float, vy: float) -> float:
    """The carrot's direction of travel [rad] (0 at rest)."""
    return math.atan2(vy, vx)


@kernel("(f8, f8)")
def carrot_speed(vx: float, vy: float) -> float:
    return hypot(vx, vy)


@kernel("(f8, f8, f8)")
def carrot_curvature(vx: float, vy: float, omega: float) -> float:
    """Signed curvature [1/m] of a carrot moving at (vx, vy) turning at omega (0 at rest)."""
    v = carrot_speed(vx, vy)
    return omega / v if v > 1e-9 else 0.0


#: a path sample's fields after t: x, y, vx, vy, omega (CarrotPoint's order)
SAMPLE_FIELDS = 5


MAX_SPEED = 10.0  # m/s: ten times a fast indoor robot; every path's carrot stays below it
MIN_SPEED = 1e-3  # m/s: a path's speed parameter is at least 1 mm/s
MAX_ACCELERATION = 100.0  # m/s^2 (about 10 g): the carrot's peak acceleration on smooth paths
MAX_EXTENT = 1e6  # m: |x|, |y| of any waypoint (and the size of any closed path, 1000 km)
MAX_WAYPOINTS = 100_000
MAX_LENGTH = 1e7  # m: total length of a waypoint path
MAX_POLYLINE_POINTS = 20_000  # what ``polyline`` returns at most (the spacing grows if needed)
MIN_PERIOD = 1.0  # s: shortest cycle of a periodic path
MAX_PERIOD = 1e6  # s: about 12 days


def _speed(default: float, description: str = "carrot speed") -> Any:
    return positive(default, "m/s", description, "design value", minimum=MIN_SPEED,
                    maximum=MAX_SPEED, bounds="1 mm/s to 10 m/s (ten times a fast robot)")


def _size(default: float, description: str, source: str = "design value") -> Any:
    return positive(default, "m", description, source, minimum=0.01, maximum=1000.0,
                    bounds="1 cm to 1 km")


def _period(default: float, description: str, source: str) -> Any:
    return positive(default, "s", description, source, minimum=MIN_PERIOD, maximum=MAX_PERIOD,
                    bounds="1 s to 1e6 s; the carrot's peak speed and acceleration are checked")


class Path(ParamGroup):
    """A time-parametrised path. Subclasses are frozen dataclasses of their parameters.

    ``duration`` is the path's natural run time from its own fields (one lap, one cycle set);
    ``peak_speed`` and ``peak_acceleration`` bound the carrot over the whole path, analytically
    (cheap), and validation keeps them below ``MAX_SPEED`` and ``MAX_ACCELERATION``.
    """

    name: ClassVar[str] = ""

    @property
    def duration(self) -> float:
        """The path's own run time [s] (from its parameters)."""
        raise NotImplementedError

    @property
    def default_duration(self) -> float:
        """Alias of :attr:`duration` (the run time ``wmr simulate`` uses without --duration)."""
        return self.duration

    @property
    def peak_speed(self) -> float:
        """The carrot's largest speed on the path [m/s]."""
        raise NotImplementedError

    @property
    def peak_acceleration(self) -> float:
        """The carrot's largest acceleration between corners [m/s^2]."""
        return 0.0

    def check_consistency(self) -> None:
        keys = ", ".join(f"{k} = {v:g}" for k, v in self.to_dict().items())
        if self.peak_speed > MAX_SPEED * (1 + 1e-12):
            raise ParameterError(
                f"{keys}: the carrot's peak speed would be {self.peak_speed:.3g} m/s, above "
                f"{MAX_SPEED:g} m/s ({self._speed_hint()})")
        if self.peak_acceleration > MAX_ACCELERATION:
            raise ParameterError(
                f"{keys}: the carrot's peak acceleration would be "
                f"{self.peak_acceleration:.3g} m/s^2, above {MAX_ACCELERATION:g} m/s^2 "
                f"({self._speed_hint()})")

    def _speed_hint(self) -> str:
        return "lower the speed or enlarge the path"

    def sample(self, t: float) -> CarrotPoint:
        raise NotImplementedError

    def sample_many(self, times: np.ndarray) -> np.ndarray:
        """:meth:`sample` at each of ``times``: an (n, 5) array of x, y, vx, vy, omega (the
        batch loop's carrot; paths compute it with the same compiled function as
        :meth:`sample`)."""
        return np.array([self.sample(float(t))[1:] for t in times]).reshape(len(times),
                                                                             SAMPLE_FIELDS)

    def polyline(self, t_end: float, spacing: float = 0.005,
                 max_points: int = MAX_POLYLINE_POINTS) -> np.ndarray:
        """Geometric path traced over ``[0, t_end]`` as an (n, 2) array, points ``spacing`` m apart
        or closer (corners included), but never more than ``max_points`` points: the spacing
        grows as needed (and corners beyond the cap are dropped evenly)."""
        if not (t_end >= 0.0 and math.isfinite(t_end)):
            raise ValueError(f"polyline: t_end must be finite and >= 0, got {t_end}")
        max_points = max(int(max_points), 2)
        corners = self.corner_times(t_end)
        if len(corners) > max_points // 2:
            corners = corners[np.linspace(0, len(corners) - 1, max_points // 2).astype(int)]
        budget = max_points - len(corners)
        speed = max(self.peak_speed, 1e-6)
        wanted = t_end * speed / spacing if spacing > 0 else math.inf
        n = int(min(math.ceil(wanted), budget - 1)) + 1 if math.isfinite(wanted) else budget
        times = np.union1d(np.linspace(0.0, t_end, max(min(n, budget), 2)), corners)
        return np.ascontiguousarray(self.sample_many(times)[:, :2])

    def max_speed(self, t_end: float) -> float:
        """The carrot's largest speed [m/s] (over the whole path: an upper bound on any span)."""
        return self.peak_speed

    def corner_times(self, t_end: float) -> np.ndarray:
        """Times of velocity discontinuities in ``[0, t_end]``."""
        return np.empty(0)


@dataclass(frozen=True)
class Line(Path):
    name = prefix = "line"
    speed: float = _speed(0.5)
    heading: float = param(0.0, "rad", "direction of the line", "design value",
                           minimum=-2 * math.pi, maximum=2 * math.pi,
                           bounds="one turn either way")

    @property
    def duration(self) -> float:
        """20 s (a line has no end of its own)."""
        return 20.0

    @property
    def peak_speed(self) -> float:
        return self.speed

    def sample(self, t: float) -> CarrotPoint:
        return CarrotPoint(t, *_line(self.speed, self.heading, float(t)))

    def sample_many(self, times: np.ndarray) -> np.ndarray:
        return _line_many(self.speed, self.heading, np.asarray(times, dtype=np.float64))


@dataclass(frozen=True)
class Circle(Path):
    name = prefix = "circle"
    radius: float = _size(2.0, "circle radius")
    speed: float = _speed(0.5)

    @property
    def duration(self) -> float:
        """One lap: ``2 pi R / v``."""
        return 2 * math.pi * self.radius / self.speed

    @property
    def peak_speed(self) -> float:
        return self.speed

    @property
    def peak_acceleration(self) -> float:
        return self.speed ** 2 / self.radius

    def sample(self, t: float) -> CarrotPoint:
        return CarrotPoint(t, *_circle(self.radius, self.speed, float(t)))

    def sample_many(self, times: np.ndarray) -> np.ndarray:
        return _circle_many(self.radius, self.speed, np.asarray(times, dtype=np.float64))


def _coordinate(value: Any, index: int, axis: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ParameterError(f"waypoints.points: waypoint {index}: {axis} is not a number")
    try:
        value = float(value)
    except OverflowError:
        value = math.inf
    if not math.isfinite(value):
        raise ParameterError(f"waypoints.points: waypoint {index}: {axis} must be finite")
    if abs(value) > MAX_EXTENT:
        raise ParameterError(f"waypoints.points: waypoint {index}: |{axis}| = {abs(value):g} m "
                             f"is beyond {MAX_EXTENT:g} m")
    return value


@dataclass(frozen=True)
class Waypoints(Path):
    """Constant-speed polyline through ``points`` (a tuple of (x, y)); ``closed`` returns home.

    Coordinates are bounded (``|x|, |y| <= MAX_EXTENT``), so are the number of points and the
    total length; sampling looks the segment up by bisection (no per-metre arrays)."""

    name = prefix = "waypoints"
    speed: float = _speed(0.5)
    points: tuple[tuple[float, float], ...] = ((0.0, 0.0), (1.0, 0.0))
    closed: bool = False

    def __post_init__(self) -> None:
        if len(self.points) > MAX_WAYPOINTS:
            raise ParameterError(f"waypoints.points: {len(self.points)} waypoints, at most "
                                 f"{MAX_WAYPOINTS}")
        pts = []
        for k, point in enumerate(self.points):
            try:
                x, y = point
            except (TypeError, ValueError):
                raise ParameterError(f"waypoints.points: waypoint {k} is not an (x, y) pair"
                                     ) from None
            pts.append((_coordinate(x, k, "x"), _coordinate(y, k, "y")))
        if len(pts) < 2:
            raise ParameterError("waypoints.points: need at least two waypoints")
        if self.closed and pts[0] != pts[-1]:
            pts.append(pts[0])
        object.__setattr__(self, "points", tuple(pts))
        object.__setattr__(self, "closed", bool(self.closed))
        seg = np.diff(np.array(pts), axis=0)
        lengths = np.hypot(seg[:, 0], seg[:, 1])
        if np.any(lengths <= 0):
            raise ParameterError("waypoints.points: consecutive waypoints must differ")
        total = float(np.sum(lengths))
        if total > MAX_LENGTH:
            raise ParameterError(f"waypoints.points: the path is {total:g} m long, at most "
                                 f"{MAX_LENGTH:g} m")
        super().__post_init__()
        object.__setattr__(self, "_times", np.concatenate(([0.0], np.cumsum(lengths))) / self.speed)
        object.__setattr__(self, "_xy", np.array(pts, dtype=np.float64))

    @property
    def duration(self) -> float:
        """Length / speed."""
        return float(self._times[-1])  # type: ignore[attr-defined]

    @property
    def peak_speed(self) -> float:
        return self.speed

    def sample(self, t: float) -> CarrotPoint:
        return CarrotPoint(t, *_polyline(self._times, self._xy, float(t)))  # type: ignore[attr-defined]

    def sample_many(self, times: np.ndarray) -> np.ndarray:
        return _polyline_many(self._times, self._xy,  # type: ignore[attr-defined]
                              np.asarray(times, dtype=np.float64))

    def corner_times(self, t_end: float) -> np.ndarray:
        times = self._times  # type: ignore[attr-defined]
        return times[times <= t_end]


@dataclass(frozen=True)
class Square(Path):
    name = prefix = "square"
    side: float = _size(4.0, "side length")
    speed: float = _speed(0.5)

    @property
    def duration(self) -> float:
        """One lap: ``4 s / v``."""
        return 4 * self.side / self.speed

    @property
    def peak_speed(self) -> float:
        return self.speed

    @functools.cached_property
    def polygon(self) -> Waypoints:
        """The square as a closed waypoint path (built once per Square)."""
        s = self.side
        return Waypoints(speed=self.speed, points=((0, 0), (s, 0), (s, s), (0, s)), closed=True)

    def sample(self, t: float) -> CarrotPoint:
        return self.polygon.sample(t)

    def sample_many(self, times: np.ndarray) -> np.ndarray:
        return self.polygon.sample_many(times)

    def corner_times(self, t_end: float) -> np.ndarray:
        return self.polygon.corner_times(t_end)


@dataclass(frozen=True)
class Mixed(Path):
    name = prefix = "mixed"
    speed: float = _speed(0.4, "forward speed v along x")
    amplitude: float = _size(1.5, "lateral amplitude A")
    period: float = _period(20.0, "period P: sharp turns at t = P/4 + k P/2",
                            "paper Fig. 7: sharper near t = 5, 15, 25, 35 s")
    sharpness: float = param(0.98, "1", "k in (0, 1): 0 is a sine, 1 a triangle wave",
                             "design value: turn radius v^2 / |a_y| = 0.30 m at the "
                             "peaks (defaults)",
                             minimum=0.0, maximum=0.9999, min_exclusive=True,
                             bounds="(0, 0.9999]: at k -> 1 the turns become corners (unbounded "
                             "acceleration)")

    @property
    def duration(self) -> float:
        """Two periods (the paper's 40 s at ``P = 20 s``)."""
        return 2 * self.period

    def _peak_lateral(self) -> tuple[float, float]:
        """(peak |vy|, peak |ay|): ``|vy| = S k w sqrt((1 - s^2) / (1 - k^2 s^2))`` is largest
        on the flanks (``s = 0``), ``|ay| = S k w^2 (1 - k^2) |s| / (1 - k^2 s^2)^1.5`` at the
        turns (``s = +-1``); ``S = A / asin k``, ``s = sin(w t)``."""
        w = 2 * math.pi / self.period
        k = self.sharpness
        scale = self.amplitude / math.asin(k)
        return scale * k * w, scale * k * w * w / math.sqrt(1 - k * k)

    @property
    def peak_speed(self) -> float:
        return math.hypot(self.speed, self._peak_lateral()[0])

    @property
    def peak_acceleration(self) -> float:
        return self._peak_lateral()[1]

    def _speed_hint(self) -> str:
        return "lower the speed or the amplitude, a longer period or a smaller sharpness"

    def sample(self, t: float) -> CarrotPoint:
        return CarrotPoint(t, *_mixed(self.speed, self.amplitude, self.period, self.sharpness,
                                      float(t)))

    def sample_many(self, times: np.ndarray) -> np.ndarray:
        return _mixed_many(self.speed, self.amplitude, self.period, self.sharpness,
                           np.asarray(times, dtype=np.float64))


@dataclass(frozen=True)
class Lemniscate(Path):
    name = prefix = "lemniscate"
    size: float = _size(2.5, "half-width a of the figure eight")
    period: float = _period(45.0, "time of one cycle", "paper Fig. 8: 8 cycles in 360 s")

    @property
    def duration(self) -> float:
        """Eight cycles (the paper's 360 s at ``P = 45 s``)."""
        return 8 * self.period

    @property
    def peak_speed(self) -> float:
        """``a w sqrt(2)``, at the crossing (``|v|^2 = a^2 w^2 (cos^2 + cos^2 2)``)."""
        return self.size * 2 * math.pi / self.period * math.sqrt(2)

    @property
    def peak_acceleration(self) -> float:
        """``|a|^2 = a^2 w^4 s^2 (1 + 16 c^2)``, largest at ``s^2 = 17/32``."""
        w = 2 * math.pi / self.period
        return self.size * w * w * math.sqrt(17 / 32 * (17 - 16 * 17 / 32))

    def _speed_hint(self) -> str:
        return "a longer period or a smaller size"

    def sample(self, t: float) -> CarrotPoint:
        return CarrotPoint(t, *_lemniscate(self.size, self.period, float(t)))

    def sample_many(self, times: np.ndarray) -> np.ndarray:
        return _lemniscate_many(self.size, self.period, np.asarray(times, dtype=np.float64))


# The paths' samples, compiled (``sample`` and ``sample_many`` of the classes above call them):
# (x, y, vx, vy, omega) at path time t.
Sample = tuple[float, float, float, float, float]


@kernel("(f8, f8, f8, f8)")
def heading_rate(vx: float, vy: float, ax: float, ay: float) -> float:
    """d/dt atan2(vy, vx) [rad/s] from velocity and acceleration."""
    v2 = vx * vx + vy * vy
    return (vx * ay - vy * ax) / v2 if v2 > 1e-18 else 0.0


@kernel("(f8, f8, f8)")
def _line(speed: float, heading: float, t: float) -> Sample:
    c, s = math.cos(heading), math.sin(heading)
    v = speed
    return v * t * c, v * t * s, v * c, v * s, 0.0


@kernel("(f8, f8, f8)")
def _circle(radius: float, speed: float, t: float) -> Sample:
    w = speed / radius
    a = w * t
    return (radius * math.sin(a), radius * (1 - math.cos(a)), speed * math.cos(a),
            speed * math.sin(a), w)


@kernel("(f8[::1], f8[:, ::1], f8)")
def _polyline(times: np.ndarray, xy: np.ndarray, t: float) -> Sample:
    """Constant speed along the polyline ``xy`` reached at ``times``; at rest at its end."""
    n = len(times)
    if t >= times[n - 1]:
        return xy[n - 1, 0], xy[n - 1, 1], 0.0, 0.0, 0.0
    t_clamped = max(t, 0.0)
    k = min(np.searchsorted(times, t_clamped, side="right") - 1, n - 2)
    x0, y0, x1, y1 = xy[k, 0], xy[k, 1], xy[k + 1, 0], xy[k + 1, 1]
    span = times[k + 1] - times[k]
    s = (t_clamped - times[k]) / span
    return x0 + s * (x1 - x0), y0 + s * (y1 - y0), (x1 - x0) / span, (y1 - y0) / span, 0.0


@kernel("(f8, f8, f8, f8, f8)")
def _mixed(speed: float, amplitude: float, period: float, sharpness: float, t: float) -> Sample:
    w = 2 * math.pi / period
    k = sharpness
    s, c = math.sin(w * t), math.cos(w * t)
    scale = amplitude / math.asin(k)
    y = scale * math.asin(k * s)
    g = 1 - (k * s) ** 2
    vy = scale * k * w * c / math.sqrt(g)
    ay = scale * k * w * w * s * (k * k - 1) / g ** 1.5
    return speed * t, y, speed, vy, heading_rate(speed, vy, 0.0, ay)


@kernel("(f8, f8, f8)")
def _lemniscate(size: float, period: float, t: float) -> Sample:
    w = 2 * math.pi / period
    a = size
    s, c = math.sin(w * t), math.cos(w * t)
    vx, vy = a * w * c, a * w * (c * c - s * s)
    ax, ay = -a * w * w * s, -4 * a * w * w * s * c
    return a * s, a * s * c, vx, vy, heading_rate(vx, vy, ax, ay)


@kernel("(f8, f8, f8[::1])")
def _line_many(speed: float, heading: float, times: np.ndarray) -> np.ndarray:
    out = np.empty((len(times), SAMPLE_FIELDS))
    for k in range(len(times)):
        out[k, 0], out[k, 1], out[k, 2], out[k, 3], out[k, 4] = _line(speed, heading, times[k])
    return out


@kernel("(f8, f8, f8[::1])")
def _circle_many(radius: float, speed: float, times: np.ndarray) -> np.ndarray:
    out = np.empty((len(times), SAMPLE_FIELDS))
    for k in range(len(times)):
        out[k, 0], out[k, 1], out[k, 2], out[k, 3], out[k, 4] = _circle(radius, speed, times[k])
    return out


@kernel("(f8[::1], f8[:, ::1], f8[::1])")
def _polyline_many(path_times: np.ndarray, xy: np.ndarray, times: np.ndarray) -> np.ndarray:
    out = np.empty((len(times), SAMPLE_FIELDS))
    for k in range(len(times)):
        out[k, 0], out[k, 1], out[k, 2], out[k, 3], out[k, 4] = _polyline(path_times, xy,
                                                                          times[k])
    return out


@kernel("(f8, f8, f8, f8, f8[::1])")
def _mixed_many(speed: float, amplitude: float, period: float, sharpness: float,
                times: np.ndarray) -> np.ndarray:
    out = np.empty((len(times), SAMPLE_FIELDS))
    for k in range(len(times)):
        out[k, 0], out[k, 1], out[k, 2], out[k, 3], out[k, 4] = _mixed(
            speed, amplitude, period, sharpness, times[k])
    return out


@kernel("(f8, f8, f8[::1])")
def _lemniscate_many(size: float, period: float, times: np.ndarray) -> np.ndarray:
    out = np.empty((len(times), SAMPLE_FIELDS))
    for k in range(len(times)):
        out[k, 0], out[k, 1], out[k, 2], out[k, 3], out[k, 4] = _lemniscate(size, period,
                                                                            times[k])
    return out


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


def check_path_keys(values: Mapping[str, Any]) -> None:
    """Validate the keys of every path named in ``values`` (``circle.radius`` is checked even
    when another trajectory runs): ParameterError for the first bad one."""
    for name in PATHS:
        own = {k: v for k, v in values.items() if k.split(".", 1)[0] == name}
        if own:
            make_path(name, own)


def tangent_headings(points: np.ndarray) -> np.ndarray:
    """The path's direction of travel at each point of an (n, 2) polyline [rad]: central
    differences (one-sided at the ends)."""
    if len(points) < 2:
        return np.zeros(len(points))
    ahead = np.vstack([points[1:], points[-1:]])
    behind = np.vstack([points[:1], points[:-1]])
    d = ahead - behind
    return np.arctan2(d[:, 1], d[:, 0])


def path_fields(name: str) -> list[str]:
    return [f"{name}.{f.name}" for f in numeric_fields(PATHS[name])]
