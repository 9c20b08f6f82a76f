"""The one wheel-pair type: a value per wheel, named, right first.

The core (plant, PID, FBL outputs, validation, sensors) passes wheel pairs as ``WheelPair``;
only a JointState's arrays are left first (its joints are named ``left_wheel_joint``,
``right_wheel_joint`` in that order): :meth:`WheelPair.joint_order` and :meth:`from_joint_order`
are the only places that order is written.
"""

from __future__ import annotations

from typing import NamedTuple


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
