"""Wheel odometry: the pose dead-reckoned from the wheel angles (eq. 1-3), as a real robot
has it, and its drift against the simulated truth (no ROS).

Each pair of wheel angles moves the pose by the arc that the wheel increments give: the
distance ``r (dphi_r + dphi_l) / 2`` and the turn ``r (dphi_r - dphi_l) / b`` (eq. 1-2),
integrated exactly over the sample as eq. 3 is by the plant (``arc_step``), so without slip
the odometry follows the truth. Its pose covariance grows with the distance travelled, unless
a fixed one is given (diff_drive_controller's ``pose_covariance_diagonal``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wmr_control.base.spec import ParamGroup, non_negative
from wmr_control.model.plant import Pose, arc_step, wrap_angle


@dataclass(frozen=True)
class OdometryParams(ParamGroup):
    """How uncertain the wheel odometry says it is (``wheel_odom`` covariance)."""

    prefix = "odom"

    position_variance_rate: float = non_negative(
        1e-4, "m^2/m", "x and y variance added per metre travelled",
        "assumed: 1 cm standard deviation after 1 m", maximum=1e3, bounds="at most 1e3 m^2/m")
    heading_variance_rate: float = non_negative(
        4e-4, "rad^2/m", "heading variance added per metre travelled",
        "assumed: 0.02 rad standard deviation after 1 m", maximum=1e3,
        bounds="at most 1e3 rad^2/m")


@dataclass(frozen=True)
class SlipParams(ParamGroup):
    """Simulated wheel slip (``sim_plant``): the wheels turn by more or less than the ground
    they roll over, so the wheel angles drift from the motion (0: no slip)."""

    prefix = "slip"

    wheel_std: float = non_negative(0.0, "rad", "per sample, a random extra wheel turn (standard "
                                    "deviation) added to the published wheel angles",
                                    "off by default", maximum=10.0, bounds="at most 10 rad")
    seed: float = non_negative(0, "1", "random seed of the slip", "default 0",
                               maximum=2**32 - 1, integer=True)


class WheelSlip:
    """Accumulated slip of each wheel [rad] (a random walk of ``wheel_std`` per sample)."""

    def __init__(self, params: SlipParams) -> None:
        self.params = params
        self._rng = np.random.default_rng(int(params.seed))
        self.right = self.left = 0.0

    def sample(self) -> tuple[float, float]:
        """(right, left) slip after one more sample."""
        std = self.params.wheel_std
        if std:
            dr, dl = self._rng.normal(0.0, std, 2)
            self.right += dr
            self.left += dl
        return self.right, self.left

    def reset(self) -> None:
        self.right = self.left = 0.0


JUMP_WHEEL_SPEED = 1e3  # rad/s: a faster wheel increment is an encoder reset, not motion
UNKNOWN_VARIANCE = 1e6  # z, roll, pitch of a planar robot (REP-105's odometry is 2D)


class WheelOdometry:
    """Dead reckoning from wheel angles [rad] stamped in nanoseconds."""

    def __init__(self, wheel_radius: float, track_width: float, pose: Pose | None = None
                 ) -> None:
        self.r, self.b = wheel_radius, track_width
        self.pose = pose or Pose()
        self.distance = 0.0  # m travelled (each wheel increment counts, back or forth)
        self.v = self.omega = 0.0  # body velocity of the last sample
        self.resets = 0  # encoder jumps ignored
        self._last: tuple[int, float, float] | None = None

    def update(self, stamp_ns: int, phi_r: float, phi_l: float) -> bool:
        """Move by the wheel increments since the last sample; False when nothing moved (the
        first sample, an old stamp, or a jump of the wheel angles: re-anchored there)."""
        last = self._last
        if last is not None and stamp_ns <= last[0]:
            if stamp_ns < last[0]:
                self._last = (stamp_ns, phi_r, phi_l)  # time went back: start again here
            return False
        self._last = (stamp_ns, phi_r, phi_l)
        if last is None:
            return False
        dt = (stamp_ns - last[0]) * 1e-9
        d_r, d_l = phi_r - last[1], phi_l - last[2]
        if max(abs(d_r), abs(d_l)) > JUMP_WHEEL_SPEED * dt:
            self.resets += 1
            return False
        ds = 0.5 * self.r * (d_r + d_l)  # eq. 1
        dtheta = self.r * (d_r - d_l) / self.b  # eq. 2
        self.pose = arc_step(self.pose, ds, dtheta, 1.0)  # eq. 3 over the sample
        self.distance += abs(ds) + 0.5 * self.b * abs(dtheta)
        self.v, self.omega = ds / dt, dtheta / dt
        return True

    def reset(self, pose: Pose | None = None) -> None:
        self.pose = pose or Pose()
        self.distance = 0.0
        self.v = self.omega = 0.0
        self._last = None

    def variances(self, params: OdometryParams, floor: float = 1e-12) -> tuple[float, float]:
        """(x and y variance [m^2], heading variance [rad^2]) after the distance travelled."""
        return (max(params.position_variance_rate * self.distance, floor),
                max(params.heading_variance_rate * self.distance, floor))

    def pose_diagonal(self, params: OdometryParams, given: tuple[float, ...] = ()
                      ) -> tuple[float, ...]:
        """The pose covariance's diagonal (x, y, z, roll, pitch, yaw): ``given`` where it is
        (six values: diff_drive_controller's fixed ``pose_covariance_diagonal``), else the
        growth with the distance travelled (:meth:`variances`), z, roll and pitch unknown."""
        if given:
            return tuple(given)
        pos_var, heading_var = self.variances(params)
        return (pos_var, pos_var, UNKNOWN_VARIANCE, UNKNOWN_VARIANCE, UNKNOWN_VARIANCE,
                heading_var)


def wheel_angles(t: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """A wheel's angle [rad] at each sample from its sampled speed [rad/s] at times ``t`` [s]:
    trapezoidal from 0 (what the plant's step turns a wheel by: its mean speed times the
    step)."""
    t, omega = np.asarray(t, float), np.asarray(omega, float)
    return np.concatenate(([0.0], np.cumsum(0.5 * (omega[1:] + omega[:-1]) * np.diff(t))))


def dead_reckon(stamps_ns: np.ndarray, phi_r: np.ndarray, phi_l: np.ndarray,
                wheel_radius: float, track_width: float, pose: Pose | None = None
                ) -> np.ndarray:
    """:meth:`WheelOdometry.update` over every sample at once (strictly increasing stamps):
    the ``(n, 3)`` poses (x, y, theta) after each sample, from ``pose`` at the first; a jump of
    the wheel angles is skipped as there."""
    stamps = np.asarray(stamps_ns, dtype=np.int64)
    phi_r, phi_l = np.asarray(phi_r, float), np.asarray(phi_l, float)
    start = pose or Pose()
    n = len(stamps)
    if phi_r.shape != (n,) or phi_l.shape != (n,):
        raise ValueError("stamps and wheel angles must be 1-D arrays of equal length")
    if n and not np.all(np.diff(stamps) > 0):
        raise ValueError("dead_reckon needs strictly increasing stamps")
    dt = np.diff(stamps) * 1e-9
    d_r, d_l = np.diff(phi_r), np.diff(phi_l)
    moved = ~(np.maximum(np.abs(d_r), np.abs(d_l)) > JUMP_WHEEL_SPEED * dt)
    ds = np.where(moved, 0.5 * wheel_radius * (d_r + d_l), 0.0)  # eq. 1
    dtheta = np.where(moved, wheel_radius * (d_r - d_l) / track_width, 0.0)  # eq. 2
    theta = start.theta + np.concatenate(([0.0], np.cumsum(dtheta)))  # unwrapped
    before, after = theta[:-1], theta[1:]
    straight = np.abs(dtheta) < 1e-9
    radius = ds / np.where(straight, 1.0, dtheta)
    dx = np.where(straight, ds * np.cos(before + 0.5 * dtheta),
                  radius * (np.sin(after) - np.sin(before)))  # eq. 3 over the sample
    dy = np.where(straight, ds * np.sin(before + 0.5 * dtheta),
                  -radius * (np.cos(after) - np.cos(before)))
    out = np.empty((n, 3))
    if n:
        out[:, 0] = np.cumsum(np.concatenate(([start.x], dx)))
        out[:, 1] = np.cumsum(np.concatenate(([start.y], dy)))
        wrapped = theta - 2.0 * math.pi * np.round(theta / (2.0 * math.pi))
        out[:, 2] = np.where(wrapped == -math.pi, math.pi, wrapped)
    return out


def relative_drift(truth: np.ndarray, odom: np.ndarray) -> dict[str, float]:
    """Drift of dead-reckoned poses against the truth, both ``(n, 3)`` arrays of (x, y,
    theta) at the same instants: the odometry is aligned with the truth at the first sample
    (a real robot's odometry starts at its own origin), then compared pose by pose.

    Returns the final and largest position error [m], the final heading error [rad], and the
    final position error per metre travelled by the truth (``nan`` before any travel)."""
    truth, odom = np.asarray(truth, float), np.asarray(odom, float)
    if truth.shape != odom.shape or truth.ndim != 2 or truth.shape[1] != 3 or not len(truth):
        raise ValueError("truth and odometry must be (n, 3) arrays of equal length, n > 0")
    rot = truth[0, 2] - odom[0, 2]
    c, s = math.cos(rot), math.sin(rot)
    dx, dy = odom[:, 0] - odom[0, 0], odom[:, 1] - odom[0, 1]
    x = truth[0, 0] + c * dx - s * dy
    y = truth[0, 1] + s * dx + c * dy
    err = np.hypot(x - truth[:, 0], y - truth[:, 1])
    heading = wrap_angle(float(odom[-1, 2] + rot - truth[-1, 2]))
    travelled = float(np.sum(np.hypot(np.diff(truth[:, 0]), np.diff(truth[:, 1]))))
    return {"wheel_odom_drift_m": float(err[-1]), "wheel_odom_drift_max_m": float(err.max()),
            "wheel_odom_heading_drift_rad": heading,
            "wheel_odom_drift_per_m": float(err[-1] / travelled) if travelled > 0 else math.nan}
