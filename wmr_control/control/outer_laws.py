"""Outer loops on the same plant, inner PID and limits: the paper's FBL carrot law (``fbl.py``)
and three classic baselines. Each maps (pose, carrot) to wheel-speed references.

* ``carrot`` — classic Follow-the-Carrot (Barton 2001, paper ref. [2]): steer proportionally to
  the bearing of the carrot, ``omega = k_heading e_theta``, and drive at the carrot's speed plus
  ``k_distance (d - rho)``.
* ``pure_pursuit`` — Coulter 1992 (paper ref. [3]): the arc through the goal point (the carrot),
  curvature ``gamma = 2 y / L^2`` with ``y`` its lateral offset in the robot frame and ``L`` its
  distance; speed as above with the lookahead distance in place of ``rho``; ``omega = v gamma``.
* ``kanayama`` — Kanayama, Kimura, Miyazaki, Noguchi, "A stable tracking control method for an
  autonomous mobile robot", ICRA 1990: with the posture error ``(e_x, e_y, e_theta)`` in the
  robot frame and the reference speed and turn rate ``(v_r, omega_r)``,
  ``v = v_r cos e_theta + K_x e_x`` and ``omega = omega_r + v_r (K_y e_y + K_theta sin e_theta)``.

All report ``e_l = d - rho`` (or ``d``) and their own angle error; only the FBL law is built on
those, so comparisons rank controllers by cross-track distance, lag and heading error instead.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from wmr_control.base.spec import ParamGroup, non_negative, positive
from wmr_control.control.fbl import (
    FblOutput,
    FblParams,
    fbl_law,
    limit_wheel_speeds,
    tracking_errors,
)
from wmr_control.model.plant import Pose, wrap_angle
from wmr_control.paths.reference import CarrotPoint


@dataclass(frozen=True)
class CarrotParams(ParamGroup):
    """Classic Follow-the-Carrot."""

    prefix = "carrot"

    k_heading: float = positive(16.0, "1/s", "turn rate per radian of carrot bearing",
                                "tuned on the mixed path (dynamic plant; 4-32 tried)",
                                maximum=1e4, bounds="at most 1e4 1/s")
    k_distance: float = non_negative(3.0, "1/s", "speed per metre of distance error",
                                     "tuned on the mixed path (dynamic plant)", maximum=1e4,
                                     bounds="at most 1e4 1/s")
    rho: float = non_negative(0.05, "m", "distance kept to the carrot", "as fbl.rho",
                              maximum=10.0, bounds="at most 10 m")


@dataclass(frozen=True)
class PurePursuitParams(ParamGroup):
    """Pure Pursuit toward the carrot."""

    prefix = "pure_pursuit"

    lookahead: float = positive(0.1, "m", "distance kept to the goal point (the carrot)",
                                "tuned on the mixed path (dynamic plant; 0.1-0.5 m tried)",
                                maximum=10.0, bounds="at most 10 m")
    k_distance: float = non_negative(3.0, "1/s", "speed per metre of distance error",
                                     "as carrot.k_distance", maximum=1e4,
                                     bounds="at most 1e4 1/s")
    min_distance: float = positive(0.05, "m", "smallest L used in 2 y / L^2", "design value",
                                   minimum=1e-6, maximum=10.0,
                                   bounds="1 um (1 / L^2 stays finite) to 10 m")


@dataclass(frozen=True)
class KanayamaParams(ParamGroup):
    """Kanayama et al. (1990) posture tracking of the carrot."""

    prefix = "kanayama"

    k_x: float = positive(10.0, "1/s", "K_x: along-track gain", "Kanayama et al. 1990",
                          maximum=1e4, bounds="at most 1e4 1/s")
    k_y: float = positive(64.0, "1/m^2", "K_y: cross-track gain", "Kanayama et al. 1990",
                          maximum=1e6, bounds="at most 1e6 1/m^2")
    k_theta: float = positive(16.0, "1/m", "K_theta: heading gain", "Kanayama et al. 1990",
                              maximum=1e4, bounds="at most 1e4 1/m")


def wheel_references(v: float, omega: float, wheel_radius: float, track_width: float,
                     limit: float) -> tuple[float, float, bool]:
    """Inverse of eq. 1-2, limited like the FBL law (same turn radius)."""
    return limit_wheel_speeds((v + 0.5 * track_width * omega) / wheel_radius,
                              (v - 0.5 * track_width * omega) / wheel_radius, limit)


def carrot_law(p: CarrotParams, fbl: FblParams, r: float, b: float, pose: Pose,
               carrot: CarrotPoint) -> FblOutput:
    err = tracking_errors(pose, carrot, p.rho)
    v = carrot.speed + p.k_distance * err.e_l
    omega = p.k_heading * err.e_theta
    w_r, w_l, limited = wheel_references(v, omega, r, b, fbl.wheel_speed_limit)
    return FblOutput(w_r, w_l, err.e_l, err.e_theta, False, limited)


def pure_pursuit_law(p: PurePursuitParams, fbl: FblParams, r: float, b: float, pose: Pose,
                     carrot: CarrotPoint) -> FblOutput:
    err = tracking_errors(pose, carrot, p.lookahead)
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    lateral = -s * err.e_x + c * err.e_y  # the goal point's y in the robot frame
    distance = max(err.distance, p.min_distance)
    gamma = 2.0 * lateral / (distance * distance)  # Coulter 1992
    v = carrot.speed + p.k_distance * err.e_l
    w_r, w_l, limited = wheel_references(v, v * gamma, r, b, fbl.wheel_speed_limit)
    return FblOutput(w_r, w_l, err.e_l, err.e_theta, err.distance < p.min_distance, limited)


def kanayama_law(p: KanayamaParams, fbl: FblParams, r: float, b: float, pose: Pose,
                 carrot: CarrotPoint) -> FblOutput:
    c, s = math.cos(pose.theta), math.sin(pose.theta)
    dx, dy = carrot.x - pose.x, carrot.y - pose.y
    e_x, e_y = c * dx + s * dy, -s * dx + c * dy
    e_theta = wrap_angle(carrot.heading - pose.theta) if carrot.speed > 1e-9 else 0.0
    v_r = carrot.speed
    v = v_r * math.cos(e_theta) + p.k_x * e_x
    omega = carrot.omega + v_r * (p.k_y * e_y + p.k_theta * math.sin(e_theta))
    w_r, w_l, limited = wheel_references(v, omega, r, b, fbl.wheel_speed_limit)
    return FblOutput(w_r, w_l, math.hypot(dx, dy), e_theta, False, limited)


OuterLaw = Callable[..., FblOutput]

#: name -> (parameter group, law(params, fbl_params, r, b, pose, carrot)); the one table of
#: the outer loops, dispatched by :func:`outer_law`
CONTROLLERS: dict[str, tuple[type[ParamGroup], OuterLaw]] = {
    "fbl": (FblParams, lambda p, fbl, r, b, pose, c: fbl_law(p, r, b, pose, c)),
    "carrot": (CarrotParams, carrot_law),
    "pure_pursuit": (PurePursuitParams, pure_pursuit_law),
    "kanayama": (KanayamaParams, kanayama_law),
}


def outer_law(controller: str, groups: Any, wheel_radius: float, track_width: float,
              pose: Pose, carrot: CarrotPoint) -> FblOutput:
    """The outer loop ``controller`` at one sample. ``groups`` holds each controller's
    parameters as attributes named as in :data:`CONTROLLERS` (``fbl``, ``carrot``, ...): a
    ``sim.config.LoopConfig`` or a node's settings. Every law also gets ``groups.fbl`` (the
    wheel-speed limit)."""
    _, law = CONTROLLERS[controller]
    return law(getattr(groups, controller), groups.fbl, wheel_radius, track_width, pose,
               carrot)
