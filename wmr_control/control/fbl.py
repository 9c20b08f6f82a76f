"""Outer loop: input-output feedback linearisation of Follow-the-Carrot (eq. 8-14).

Corrections from docs/errata.md that this module follows:

* eq. 8 uses ``atan2(e_y, e_x)`` and wraps ``e_theta`` to (-pi, pi];
* eq. 9-12 divide by the distance ``d = sqrt(e_x^2 + e_y^2)``, not by ``e_l = d - rho``, so the
  closed loop is exactly ``de/dt = K e`` (eq. 14) for any gap ``rho``;
* (``as_printed``, ``base.as_printed.AsPrinted``: ``wmr paper``'s demonstrations of the two
  corrections above, 0 everywhere else);
* eq. 13 is singular where ``det f_2 = -2 A r / b = 0``: with ``A = (r/2) cos(e_theta)`` that is
  the carrot abeam (``e_theta = +-pi/2``), and ``d -> 0``. Within ``|cos e_theta| < min_cos`` the
  factor ``1/cos e_theta`` becomes ``cos e_theta / min_cos^2`` (continuous, zero abeam: the robot
  turns toward the carrot), and ``d`` is kept at least ``min_distance``. The law stays bounded, is
  unchanged outside these bands, and so recovers as soon as the geometry allows;
* the wheel-speed references stay within ``wheel_speed_limit``: the catch-up ``K_l e_l`` may
  change a wheel's reference by a share (``catch_up_share``) of the headroom the carrot's own
  motion leaves, then the references are scaled down together (same turn radius) where they
  still exceed the limit (:func:`limit_catch_up_first`). Scaled as one alone, the catch-up of
  a robot left behind the carrot pinned a wheel at the limit and locked the heading loop into
  a sustained limit cycle (docs/convergence.md). Where the catch-up stays within its share
  and nothing reaches the limit, the law is the paper's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from wmr_control.base.as_printed import AsPrinted
from wmr_control.base.jit import hypot, kernel
from wmr_control.base.spec import ParameterError, ParamGroup, non_negative, param, positive
from wmr_control.model.plant import Pose, wrap_angle
from wmr_control.paths.reference import CarrotPoint, carrot_curvature, carrot_heading, carrot_speed

CATCH_UP_SHARES = (0.25, 0.6)  # fbl.catch_up_share's range where every start of the map
# converged (docs/convergence.md); 0 switches the bound off


@dataclass(frozen=True)
class FblParams(ParamGroup):
    """Gains and limits of the feedback-linearised carrot law."""

    prefix = "fbl"

    k_l: float = param(-40.0, "1/s", "K_l: linear-error gain of eq. 13 (negative)",
                       "paper Fig. 6-9", minimum=-1e4, maximum=0.0, max_exclusive=True,
                       bounds="negative; |K| < 2 fbl.rate <= 2e4 (checked)")
    k_theta: float = param(-60.0, "1/s", "K_theta: heading-error gain of eq. 13 (negative)",
                           "paper Fig. 6-9", minimum=-1e4, maximum=0.0, max_exclusive=True,
                           bounds="negative; |K| < 2 fbl.rate <= 2e4 (checked)")
    rho: float = non_negative(0.05, "m", "distance gap rho of eq. 8 (keeps d away from 0)",
                              "design value; the paper gives none", maximum=10.0,
                              bounds="0 or at least fbl.min_distance (checked), at most 10 m")
    rate: float = param(200.0, "Hz", "outer-loop rate (the Euler loop is unstable at or "
                        "below 30 Hz for K_theta = -60)",
                        "design value: 5 ms, much faster than the 17 ms of K_theta = -60",
                        minimum=30.0, maximum=10000.0, min_exclusive=True,
                        bounds="above 30 Hz (stability), at most 10 kHz")
    wheel_speed_limit: float = positive(8.0, "rad/s", "largest |wheel-speed reference|",
                                        "docs/errata.md: top speed about 0.8 m/s = 8 rad/s x r",
                                        maximum=1e6, bounds="at most 1e6 rad/s (in effect "
                                        "no limit)")
    catch_up_share: float = param(
        0.5, "1", "share of the wheel-speed headroom left by the carrot's own motion by which "
        "the catch-up (eq. 13's K_l e_l) may change a wheel's reference, either way; the rest "
        "stays for steering (0: off, the references are only scaled together, which can lock "
        "a start with a heading error into a limit cycle)", "design value: every start of the "
        "region-of-attraction map converges from 0.25 to 0.6 (docs/convergence.md)",
        minimum=0.0, maximum=CATCH_UP_SHARES[1],
        bounds="0 (off) or 0.25 to 0.6 (checked): above, the limit cycle returns (at 0.75 on "
        "the line); below, the catch-up is too slow to close the gap")
    min_cos: float = param(0.1, "1", "smallest |cos e_theta| used in f_2^-1 (abeam singularity)",
                           "design value", minimum=0.0, maximum=1.0, min_exclusive=True,
                           bounds="a cosine: (0, 1]")
    min_distance: float = positive(0.01, "m", "smallest d used in eq. 9-12 (d -> 0 singularity)",
                                   "design value", minimum=1e-6, maximum=10.0,
                                   bounds="1 um (1 / d^2 stays finite) to 10 m")
    curvature_compensation: float = param(
        0.0, "1", "0: the paper's law (e_theta -> 0); 1: e_theta -> asin(rho kappa / 2), the "
        "bearing of the carrot seen from a robot on the path (removes the rho^2 kappa / 2 "
        "inward offset)", "0: the paper as it is", minimum=0.0, maximum=1.0,
        bounds="a share: [0, 1]")
    chord_goal: float = param(
        0.0, "1", "1: the improved law: e_theta -> the chord angle of the path from the robot to "
        "the carrot, (2/3)(theta_c - theta) - asin(rho kappa_c / 2) / 3 from the carrot's "
        "heading theta_c and curvature kappa_c (exact on circles, to third order in rho where the "
        "curvature changes; replaces curvature_compensation)", "0: the paper",
        minimum=0.0, maximum=1.0, integer=True, bounds="0 or 1")
    goal_blend_speed: float = non_negative(
        0.1, "m/s", "carrot speed at and above which the heading goal of chord_goal or "
        "curvature_compensation is fully on; below it the goal is blended in proportionally "
        "from the paper's (e_theta -> 0) at rest, so the law is continuous in the carrot's "
        "speed and a start from rest turns while moving instead of spinning in place (0: a "
        "switch at rest)",
        "design value: below every path's speed after the 1 s start ramp", maximum=10.0,
        bounds="0 to 10 m/s")

    @property
    def period(self) -> float:
        """Outer-loop sample time [s]."""
        return 1.0 / self.rate

    def check_consistency(self) -> None:
        if self.rate <= -0.5 * self.k_theta or self.rate <= -0.5 * self.k_l:
            raise ParameterError(
                f"{self.key('rate')} ({self.rate:g} Hz) must exceed |K|/2 = "
                f"{-0.5 * min(self.k_l, self.k_theta):g} Hz, or the discrete loop is unstable")
        low, high = CATCH_UP_SHARES
        if self.catch_up_share and not low <= self.catch_up_share <= high:
            raise ParameterError(
                f"{self.key('catch_up_share')} ({self.catch_up_share:g}) must be 0 (off) or "
                f"from {low:g} to {high:g}: above, a start with a heading error can lock into "
                "the limit cycle again; below, the robot never closes a gap")
        if self.rho and self.rho < self.min_distance:
            raise ParameterError(
                f"{self.key('rho')} ({self.rho:g} m) must be 0 or at least "
                f"{self.key('min_distance')} ({self.min_distance:g} m)")


_EQ8_ATAN = int(AsPrinted.EQ8_ATAN)  # the flags as plain numbers, for the compiled law
_EQ9_12_E_L = int(AsPrinted.EQ9_12_E_L)

CHORD_ALPHA = 2.0 / 3.0  # weight of the heading difference in the chord goal (see fbl_law)
CHORD_MAX_TURN = 0.1  # rad: M, the smooth bound (M tanh(x / M)) on the heading difference
# beyond an arc's, x = theta_c - theta - 2 asin(rho kappa_c / 2), that the chord goal follows


class TrackingErrors(NamedTuple):
    """Eq. 8 and the geometry eq. 9-12 need."""

    e_x: float
    e_y: float
    distance: float  # d, the true distance to the carrot
    e_l: float  # d - rho
    e_theta: float  # wrapped to (-pi, pi]


def tracking_errors(pose: Pose, carrot: CarrotPoint, rho: float) -> TrackingErrors:
    """Eq. 8 with ``atan2`` (docs/errata.md)."""
    return TrackingErrors(*_tracking_errors(pose.x, pose.y, pose.theta, carrot.x, carrot.y,
                                            rho, False))


@kernel("(f8, f8, f8, f8, f8, f8, b1)")
def _tracking_errors(x: float, y: float, theta: float, c_x: float, c_y: float,
                     rho: float, printed_atan: bool) -> tuple[float, float, float, float, float]:
    """:func:`tracking_errors` on plain numbers: (e_x, e_y, d, e_l, e_theta); ``printed_atan``:
    eq. 8 as printed, ``tan^-1(e_y / e_x)`` (``AsPrinted.EQ8_ATAN``)."""
    e_x, e_y = c_x - x, c_y - y
    d = hypot(e_x, e_y)
    if not d > 0.0:  # at the carrot (or a NaN pose: e_l says so)
        bearing = theta
    elif printed_atan:
        bearing = math.atan(e_y / e_x) if e_x != 0.0 else math.copysign(0.5 * math.pi, e_y)
    else:
        bearing = math.atan2(e_y, e_x)
    return e_x, e_y, d, d - rho, wrap_angle(bearing - theta)


class FblOutput(NamedTuple):
    """Wheel-speed references [rad/s] and the errors that produced them."""

    omega_r_ref: float
    omega_l_ref: float
    e_l: float
    e_theta: float
    singular: bool  # a regularisation of eq. 13 was active
    limited: bool  # the references were scaled to the wheel-speed limit


Matrix2 = tuple[tuple[float, float], tuple[float, float]]


def jacobians(pose: Pose, carrot: CarrotPoint, wheel_radius: float, track_width: float
              ) -> tuple[Matrix2, Matrix2]:
    """``(f_1R, f_2)`` of eq. 11-12 with the corrected denominators ``d`` and ``d^2``."""
    return jacobians_at(carrot.x - pose.x, carrot.y - pose.y, pose.theta, wheel_radius,
                        track_width)


@kernel("(f8, f8, f8, f8, f8)")
def jacobians_at(e_x: float, e_y: float, theta: float, wheel_radius: float,
                 track_width: float) -> tuple[Matrix2, Matrix2]:
    """:func:`jacobians` from the errors ``(e_x, e_y)`` of eq. 8 and the heading."""
    d2 = e_x * e_x + e_y * e_y
    return jacobians_over(e_x, e_y, theta, wheel_radius, track_width, math.sqrt(d2), d2)


@kernel("(f8, f8, f8, f8, f8, f8, f8)")
def jacobians_over(e_x: float, e_y: float, theta: float, wheel_radius: float,
                   track_width: float, d: float, d2: float) -> tuple[Matrix2, Matrix2]:
    """Eq. 11-12 over the denominators ``d`` and ``d2``: the distance and its square
    (:func:`jacobians_at`), or ``e_l`` and ``e_l^2`` as printed (``AsPrinted.EQ9_12_E_L``:
    infinite at ``e_l = 0``)."""
    if d == 0.0:
        inf = math.inf
        return ((inf, inf), (inf, inf)), ((inf, inf), (inf, inf))
    r, b = wheel_radius, track_width
    c, s = math.cos(theta), math.sin(theta)
    frak_a = r / (2 * d) * (e_x * c + e_y * s)  # eq. 12
    frak_b = r / (2 * d2) * (e_x * s - e_y * c)
    f_1r = ((e_x / d, e_y / d), (-e_y / d2, e_x / d2))  # eq. 11
    f_2 = ((-frak_a, -frak_a), (-frak_b - r / b, -frak_b + r / b))
    return f_1r, f_2


def fbl_law(params: FblParams, wheel_radius: float, track_width: float, pose: Pose,
            carrot: CarrotPoint, as_printed: AsPrinted = AsPrinted.NONE) -> FblOutput:
    """Eq. 13: ``omega_ref = f_2^-1 (K e - f_1R v_ref)``, regularised and limited (the
    compiled :func:`fbl_kernel`, which the batch loop calls too); ``as_printed``: only
    ``wmr paper``'s demonstrations set it."""
    p = params
    return FblOutput(*fbl_kernel(
        float(p.k_l), float(p.k_theta), float(p.rho), float(p.min_distance), float(p.min_cos),
        float(p.curvature_compensation), float(p.chord_goal), float(p.goal_blend_speed),
        float(p.wheel_speed_limit), float(p.catch_up_share), float(wheel_radius),
        float(track_width), float(pose.x), float(pose.y), float(pose.theta), float(carrot.x),
        float(carrot.y), float(carrot.vx), float(carrot.vy), float(carrot.omega),
        int(as_printed)))


@kernel("(f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, f8, i8)")
def fbl_kernel(k_l: float, k_theta: float, rho: float, min_distance: float, min_cos: float,
               curvature_compensation: float, chord_goal: float, goal_blend_speed: float,
               wheel_speed_limit: float, catch_up_share: float, r: float, b: float, x: float,
               y: float, theta: float,
               c_x: float, c_y: float, c_vx: float, c_vy: float, c_omega: float, printed: int
               ) -> tuple[float, float, float, float, bool, bool]:
    """:func:`fbl_law` on plain numbers (FblParams' fields, the pose, the carrot, the
    ``AsPrinted`` flags): the fields of FblOutput."""
    e_x0, e_y0, distance, e_l, e_theta = _tracking_errors(
        x, y, theta, c_x, c_y, rho, (printed & _EQ8_ATAN) != 0)
    c_speed = carrot_speed(c_vx, c_vy)
    singular = False
    d = distance
    if d < min_distance:
        # Direction to the carrot is ill-defined: look along the line of sight, else the heading.
        singular = True
        if d > 0.0:
            ux, uy = e_x0 / d, e_y0 / d
        else:
            ux, uy = math.cos(theta), math.sin(theta)
        d = min_distance
        e_x, e_y = ux * d, uy * d
    else:
        e_x, e_y = e_x0, e_y0
    if printed & _EQ9_12_E_L:
        (f1_l, f1_t), f_2 = jacobians_over(e_x, e_y, theta, r, b, e_l, e_l * e_l)  # as printed
    else:
        (f1_l, f1_t), f_2 = jacobians_at(e_x, e_y, theta, r, b)  # eq. 11-12 (the tested ones)
    frak_a = -f_2[0][0]  # eq. 12: r/(2d) (e_x cos th + e_y sin th) = (r/2) cos e_theta
    frak_b = -0.5 * (f_2[1][0] + f_2[1][1])
    turn = 0.5 * (f_2[1][1] - f_2[1][0])  # r / b
    cos_e = 2.0 * frak_a / r
    c0 = min_cos
    if abs(cos_e) >= c0:
        inv_a = 1.0 / frak_a
    else:
        # Abeam band: 1/cos is replaced by cos/c0^2, continuous at |cos| = c0 and 0 at abeam,
        # so the robot turns toward the carrot instead of driving off at full speed.
        singular = True
        inv_a = 2.0 * cos_e / (r * c0 * c0)
    # Right-hand side of eq. 13: K e - f_1R v_ref (f_1R of eq. 11), with an optional heading
    # goal (the variants below).
    catch_up = k_l * e_l  # row 1 of K e: closing the gap to the carrot
    p = catch_up - (f1_l[0] * c_vx + f1_l[1] * c_vy)
    feed = f1_t[0] * c_vx + f1_t[1] * c_vy  # row 2 of f_1R v_ref
    w_sum = -p * inv_a
    catch_sum = -catch_up * inv_a  # the catch-up's part of w_sum (the law is affine in it)
    if chord_goal != 0.0 and c_speed > 1e-9:
        # The improved law: the output is y = e_theta - e_theta*, with e_theta* the angle from
        # the robot's heading to the chord of the path between the robot and the carrot, for a
        # robot on the path along its tangent. With the robot's heading theta, the carrot's
        # heading theta_c and curvature kappa_c (chord length L = rho):
        #   e_theta* = ALPHA wrap(theta_c - theta) + (1 - 2 ALPHA) asin(rho kappa_c / 2)
        # with ALPHA = 2/3. On a circle theta_c - theta = 2 asin(rho kappa / 2), so e_theta* is
        # asin(rho kappa / 2) exactly for any ALPHA. Where the curvature changes along the chord
        # (kappa = kappa_0 + kappa_1 s), the chord's angle from the robot's tangent is
        # kappa_0 rho / 2 + kappa_1 rho^2 / 6; the carrot's curvature alone (the
        # curvature compensation) gives kappa_0 rho / 2 + kappa_1 rho^2 / 2, off by
        # kappa_1 rho^2 / 3 (the lateral error rho kappa_1 rho^2 / 3 that remains with it);
        # ALPHA = 2/3 weighs the two ends' tangents and the carrot's curvature so that the
        # kappa_1 term is exact too (Simpson's rule): what is left is of third order in rho.
        #   dy/dt = de_theta/dt - ALPHA (omega_c - dtheta/dt)         (kappa_c's rate dropped)
        # so row 2 of f_2 carries (1 - ALPHA) r / b instead of r / b, and eq. 13 becomes
        #   -B w_sum - (1 - ALPHA)(r / b) w_diff = K_theta y - f_1R,2 v_ref + ALPHA omega_c.
        # Blended in with the carrot's speed: goal and alpha_rate scaled by the weight w of
        # goal_weight (the paper's law at rest).
        weight = _goal_weight(goal_blend_speed, c_speed)
        alpha = CHORD_ALPHA
        delta = wrap_angle(carrot_heading(c_vx, c_vy) - theta)
        curvature = carrot_curvature(c_vx, c_vy, c_omega)
        half_chord = math.asin(max(-1.0, min(1.0, 0.5 * rho * curvature)))
        expected = 2.0 * half_chord  # theta_c - theta for a robot on an arc of kappa_c
        # Beyond an arc's heading difference the chord is no arc of the path (a corner: the
        # carrot's heading has turned, the chord has not; or a robot far off the path's
        # heading): the excess is saturated smoothly, M tanh(x / M), and its slope carried
        # into row 2 (so the law stays the exact linearisation of the saturated goal).
        excess = (delta - expected) / CHORD_MAX_TURN
        squash = math.tanh(excess)
        delta = expected + CHORD_MAX_TURN * squash
        alpha_rate = weight * alpha * (1.0 - squash * squash)
        goal = weight * (alpha * delta + (1.0 - 2.0 * alpha) * half_chord)
        heading_fb = k_theta * wrap_angle(e_theta - goal)
        q = heading_fb - feed + alpha_rate * c_omega
        row_2 = (1.0 - alpha_rate) * turn
        w_diff = -(q + frak_b * w_sum) / row_2
    else:
        e_theta_goal = 0.0
        if curvature_compensation != 0.0:
            chord = max(-1.0, min(1.0, 0.5 * rho * carrot_curvature(c_vx, c_vy, c_omega)))
            e_theta_goal = (curvature_compensation * _goal_weight(goal_blend_speed, c_speed)
                            * math.asin(chord))
        heading_fb = k_theta * (e_theta - e_theta_goal)
        q = heading_fb - feed
        # f_2^-1 in closed form: row 1 of f_2 fixes the sum, row 2 then the difference.
        row_2 = turn
        w_diff = -(q + frak_b * w_sum) / row_2
    omega_r, omega_l = 0.5 * (w_sum + w_diff), 0.5 * (w_sum - w_diff)
    # The law is affine in both rows of K e: their parts of the references, each with the
    # difference that keeps e_theta's row exact (w_diff depends on w_sum through B).
    catch_diff = -frak_b * catch_sum / row_2
    heading_diff = -heading_fb / row_2
    omega_r, omega_l, limited = limit_catch_up_first(
        omega_r, omega_l, 0.5 * (catch_sum + catch_diff), 0.5 * (catch_sum - catch_diff),
        0.5 * heading_diff, -0.5 * heading_diff, wheel_speed_limit, catch_up_share)
    return omega_r, omega_l, e_l, e_theta, singular, limited


def goal_weight(params: FblParams, speed: float) -> float:
    """Share ``w = min(1, |v_c| / goal_blend_speed)`` of the variants' heading goal at carrot
    speed ``speed`` (1 with no blend): the law is continuous in the carrot's speed, the
    paper's at rest. From rest, a robot heading at the carrot would otherwise see the goal
    step by asin(rho kappa / 2) (the chord goal: by (1 - ALPHA) of it) and spin at the current
    limit for ~30 ms (circle of 2 m: +6 % energy). dw/dt is not fed forward: it lasts only the
    start ramp, over which the goal's step becomes a ramp."""
    return _goal_weight(float(params.goal_blend_speed), float(speed))


@kernel("(f8, f8)")
def _goal_weight(blend: float, speed: float) -> float:
    """:func:`goal_weight` for the blend speed ``blend`` [m/s]."""
    return min(1.0, speed / blend) if blend > 0.0 else 1.0


@kernel("(f8, f8, f8, f8, f8, f8, f8, f8)")
def limit_catch_up_first(omega_r: float, omega_l: float, catch_r: float, catch_l: float,
                         heading_r: float, heading_l: float, limit: float, share: float
                         ) -> tuple[float, float, bool]:
    """Eq. 13's references within ``limit``, the catch-up bounded first (docs/convergence.md).

    The references are ``f + c + h``: ``c = (catch_r, catch_l)`` is what the linear error's
    feedback ``K_l e_l`` asks, ``h = (heading_r, heading_l)`` what the heading feedback
    ``K_theta e_theta`` asks, and ``f`` the rest, the carrot's own motion (``f_1R v_ref``).
    The catch-up is scaled by ``lambda = min(1, share (limit - peak(f)) / peak(c))``: it may
    change a wheel's reference by at most that share of the headroom the carrot's motion
    leaves (none where ``f`` alone is at the limit), either way, so the rest is kept for
    steering and noise on ``e_l`` is clipped without a bias. Then, as before, ``f + lambda c +
    h`` is scaled as one onto the limit where it exceeds it (the curvature kept). Unscaled,
    both errors obey eq. 14: ``de_theta/dt = K_theta e_theta`` and ``de_l/dt = lambda K_l
    e_l``. With ``share <= 0``: the paper's law scaled as one (:func:`limit_wheel_speeds`),
    which locked a robot left behind the carrot into a limit cycle."""
    if share <= 0.0:
        return limit_wheel_speeds(omega_r, omega_l, limit)
    feed_r, feed_l = omega_r - catch_r - heading_r, omega_l - catch_l - heading_l
    room = share * max(limit - max(abs(feed_r), abs(feed_l)), 0.0)
    catch_peak = max(abs(catch_r), abs(catch_l))
    lam = 1.0 if catch_peak <= room else room / catch_peak
    omega_r, omega_l, scaled = limit_wheel_speeds(feed_r + lam * catch_r + heading_r,
                                                  feed_l + lam * catch_l + heading_l, limit)
    return omega_r, omega_l, scaled or lam < 1.0


@kernel("(f8, f8, f8)")
def limit_wheel_speeds(omega_r: float, omega_l: float, limit: float) -> tuple[float, float, bool]:
    """Scale both references by one factor so that neither exceeds ``limit`` (keeps curvature)."""
    peak = max(abs(omega_r), abs(omega_l))
    if peak <= limit:
        return omega_r, omega_l, False
    k = limit / peak
    return omega_r * k, omega_l * k, True
