"""The one wheel-pair type: a value per wheel, named, right first.

The core (plant, PID, FBL outputs, validation, sensors) passes wheel pairs as ``WheelPair``;
only a JointState's arrays are left first (its joints are named ``left_wheel_joint``,
``right_wheel_joint`` in that order): :meth:`WheelPair.joint_order` and :meth:`from_joint_order`
are the only places that order is written.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from typing import NamedTuple

from wmr_control.base.numerics import finite


class WheelPair(NamedTuple):
    """(right, left) for one quantity (speed [rad/s], voltage [V], torque [N m], angle [rad])."""

    right: float
    left: float

    def joint_order(self) -> list[float]:
        """The values in JointState order (left joint first), as floats."""
        return [float(self.left), float(self.right)]

    @classmethod
    def from_joint_order(cls, values: tuple[float, float] | list[float]) -> WheelPair:
        """From two values in JointState order (left first)."""
        left, right = values
        return cls(right, left)


LEFT_JOINT, RIGHT_JOINT = "left_wheel_joint", "right_wheel_joint"


def wheel_pair(names: Sequence[str], values: Sequence[float], field: str,
               bound: float = math.inf, unit: str = "") -> tuple[WheelPair | None, str | None]:
    """``(WheelPair(right, left), None)`` from a JointState field, or ``(None, reason)``; a
    value beyond ``bound`` (a physical bound, :func:`wheel_speed_bound` ...) is refused as a
    non-finite one is."""
    names = list(names)
    if len(set(names)) != len(names):  # O(n): a huge message costs no more than its size
        repeated = sorted(j for j, n in Counter(names).items() if n > 1)
        return None, f"joint names repeat {repeated[:5]}"
    missing = [j for j in (LEFT_JOINT, RIGHT_JOINT) if j not in names]
    if missing:
        return None, f"no {' or '.join(missing)} in joint names {names}"
    if len(values) != len(names):
        return None, f"{field} has {len(values)} values for {len(names)} joints"
    right, left = values[names.index(RIGHT_JOINT)], values[names.index(LEFT_JOINT)]
    if not finite(right, left):
        return None, f"{field} is not finite ({right}, {left})"
    if not (abs(right) <= bound and abs(left) <= bound):
        return None, (f"{field} ({right:.3g}, {left:.3g}) is beyond the physical bound "
                      f"+-{bound:.3g} {unit}".rstrip())
    return WheelPair(float(right), float(left)), None


def wheel_speeds(wheel_radius: float, track_width: float, v: float, omega: float
                 ) -> tuple[float, float]:
    """Inverse of eq. 1-2: (v [m/s], omega [rad/s]) -> (omega_r, omega_l) [rad/s]."""
    half = 0.5 * track_width * omega
    return (v + half) / wheel_radius, (v - half) / wheel_radius
