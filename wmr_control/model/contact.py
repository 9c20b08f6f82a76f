"""Wheels that slip: Dugoff's friction curve at each driven wheel, and the floor's friction map.

Per wheel j (``contact.model: 1``), with the wheel's surface speed ``r omega_j`` and its contact
point's velocity ``(v_xj, v_y)`` in the body frame::

    kappa_j  = (r omega_j - v_xj) / max(|r omega_j|, |v_xj|, v_0)      longitudinal slip ratio
    tan a_j  = v_y / max(|v_xj|, v_0)                                 lateral slip angle
    F_lin    = hypot(C_x kappa_j, C_a tan a_j),   lambda = mu F_z / (2 F_lin)
    f        = 1 if lambda >= 1 else lambda (2 - lambda)
    F_xj     = C_x kappa_j f,   F_yj = -C_a tan a_j f

Dugoff, Fancher & Segel (1970), "An analysis of tire traction properties and their influence on
vehicle dynamic performance", SAE 700377, in the common form without the ``1 / (1 + kappa)``
factor and the speed-dependent friction (as given in Rajamani, *Vehicle Dynamics and Control*,
2nd ed., ch. 13): linear (``C_x kappa``, ``C_a tan a``) while the combined force is below half
of ``mu F_z``, then saturating smoothly (C1) towards ``mu F_z``; ``v_0``
(``contact.slip_speed_floor``) keeps the slips finite at rest.

The floor: ``contact.friction`` everywhere, except where a :class:`Patch` (a rectangle in
``odom``, for a time window) says otherwise; the last patch that holds a wheel's contact point
wins. A patch without bounds is the whole floor (a timed fault: ``friction=0.2 t=10:20``).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from wmr_control.base.jit import kernel
from wmr_control.base.spec import ParameterError, short_repr

PATCH_SIZE = 7  # floats per patch in the plant's parameters: x0, x1, y0, y1, t0, t1, mu
MAX_PATCHES = 64
MAX_FRICTION = 3.0  # as contact.friction's bound


@kernel("(f8, f8, f8, f8, f8, f8, f8)")
def dugoff_slopes(spin: float, v_x: float, v_y: float, mu_load: float, c_x: float, c_a: float,
                  floor: float) -> tuple[float, float]:
    """(s_x, s_y) [N s/m] of one wheel: its forces per unit slip velocity, ``F_x = s_x (spin -
    v_x)``, ``F_y = -s_y v_y`` (the curve's secants, never negative). ``spin`` = r omega [m/s],
    contact-point velocity ``v_x``, ``v_y`` [m/s] (body frame), ``mu_load`` = mu F_z [N],
    stiffnesses ``c_x`` [N per unit slip], ``c_a`` [N/rad], slip speed floor ``floor`` [m/s]."""
    if mu_load <= 0.0:
        return 0.0, 0.0
    den_x = max(abs(spin), abs(v_x), floor)
    den_y = max(abs(v_x), floor)
    linear = math.hypot(c_x * (spin - v_x) / den_x, c_a * v_y / den_y)
    shape = 1.0
    if linear > 0.0:
        lam = mu_load / (2.0 * linear)
        if lam < 1.0:
            shape = lam * (2.0 - lam)
    return c_x * shape / den_x, c_a * shape / den_y


@kernel("(f8, f8, f8, f8, f8, f8, f8)")
def dugoff_force(spin: float, v_x: float, v_y: float, mu_load: float, c_x: float, c_a: float,
                 floor: float) -> tuple[float, float]:
    """(F_x, F_y) [N] of one wheel (arguments as :func:`dugoff_slopes`'s)."""
    s_x, s_y = dugoff_slopes(spin, v_x, v_y, mu_load, c_x, c_a, floor)
    return s_x * (spin - v_x), -s_y * v_y


@kernel("(f8[::1], i8, i8, f8, f8, f8, f8)")
def friction_at(p: np.ndarray, first: int, count: int, default: float, x: float, y: float,
                t: float) -> float:
    """mu at ``(x, y)`` [m] in ``odom`` at plant time ``t`` [s]: the last of the ``count``
    patches stored from ``p[first]`` (``PATCH_SIZE`` floats each) that holds it, or
    ``default``."""
    mu = default
    for k in range(count):
        q = first + PATCH_SIZE * k
        if p[q] <= x <= p[q + 1] and p[q + 2] <= y <= p[q + 3] and p[q + 4] <= t < p[q + 5]:
            mu = p[q + 6]
    return mu


@dataclass(frozen=True)
class Patch:
    """A region of the floor with its own friction: ``x0 <= x <= x1``, ``y0 <= y <= y1`` [m] in
    ``odom``, from ``t0`` to ``t1`` [s] of plant time; unbounded by default (everywhere,
    always)."""

    friction: float
    x0: float = -math.inf
    x1: float = math.inf
    y0: float = -math.inf
    y1: float = math.inf
    t0: float = -math.inf
    t1: float = math.inf

    def __post_init__(self) -> None:
        if not (isinstance(self.friction, (int, float)) and 0.0 <= self.friction <= MAX_FRICTION):
            raise ParameterError(f"surface friction must be from 0 to {MAX_FRICTION:g}, got "
                                 f"{short_repr(self.friction)}")
        for low, high, name in ((self.x0, self.x1, "x"), (self.y0, self.y1, "y"),
                                (self.t0, self.t1, "t")):
            if math.isnan(low) or math.isnan(high) or not low < high:
                raise ParameterError(f"surface {name}={low:g}:{high:g}: the range must be "
                                     "non-empty (low < high)")

    def floats(self) -> tuple[float, ...]:
        return (self.x0, self.x1, self.y0, self.y1, self.t0, self.t1, float(self.friction))

    def text(self) -> str:
        """The patch in :func:`parse_patch`'s syntax."""
        parts = [f"friction={self.friction!r}"]
        for low, high, name in ((self.x0, self.x1, "x"), (self.y0, self.y1, "y"),
                                (self.t0, self.t1, "t")):
            if math.isfinite(low) or math.isfinite(high):
                parts.append(f"{name}={_bound(low)}:{_bound(high)}")
        return " ".join(parts)


def _bound(value: float) -> str:
    return "" if math.isinf(value) else repr(float(value))


def parse_patch(text: str) -> Patch:
    """``friction=MU [x=X0:X1] [y=Y0:Y1] [t=T0:T1]`` (metres in ``odom``, seconds; an end left
    out is open: ``t=10:`` from 10 s on) -> :class:`Patch`; ParameterError naming what is
    wrong."""
    values: dict[str, float] = {}
    for item in text.replace(",", " ").split():
        key, sep, value = item.partition("=")
        if not sep or key not in ("friction", "x", "y", "t") or key in values or (
                key + "0") in values:
            raise ParameterError(f"surface patch {short_repr(text)}: expected friction=MU "
                                 f"[x=X0:X1] [y=Y0:Y1] [t=T0:T1], got {short_repr(item)}")
        if key == "friction":
            values[key] = _number(text, value)
            continue
        low, colon, high = value.partition(":")
        if not colon:
            raise ParameterError(f"surface patch {short_repr(text)}: {key} is a range "
                                 f"LOW:HIGH, got {short_repr(value)}")
        values[key + "0"] = _number(text, low) if low else -math.inf
        values[key + "1"] = _number(text, high) if high else math.inf
    if "friction" not in values:
        raise ParameterError(f"surface patch {short_repr(text)}: friction=MU is required")
    try:
        return Patch(**values)
    except ParameterError as exc:
        raise ParameterError(f"surface patch {short_repr(text)}: {exc}") from None


_NUMBER = re.compile(r"[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?")


def _number(text: str, value: str) -> float:
    number = float(value) if _NUMBER.fullmatch(value) else math.nan  # no 1_0, no other digits
    if not math.isfinite(number):
        raise ParameterError(f"surface patch {short_repr(text)}: {short_repr(value)} is not a "
                             "finite number")
    return number


def parse_surface(text: str) -> tuple[Patch, ...]:
    """Patches separated by ``;`` (a ROS string parameter, a sweep's row) -> a surface."""
    parts = [part for part in text.split(";") if part.strip()]
    if len(parts) > MAX_PATCHES:  # before parsing any: a huge string costs nothing
        raise ParameterError(f"a surface has at most {MAX_PATCHES} patches, got {len(parts)}")
    return tuple(parse_patch(part) for part in parts)


def surface_text(surface: tuple[Patch, ...]) -> str:
    return "; ".join(p.text() for p in surface)


def surface_floats(surface: tuple[Patch, ...]) -> list[float]:
    """The patches as the plant stores them (``PATCH_SIZE`` floats each)."""
    return [v for patch in surface for v in patch.floats()]
