"""The parameters a ``diff_drive_controller`` user brings, as ``diff_drive`` takes them (no ROS).

The source is ros2_controllers' Jazzy branch, ``diff_drive_controller/src/
diff_drive_controller_parameter.yaml`` (commit ed360c9 of the ``jazzy`` branch, its
generate_parameter_library declaration) and its example file ``diff_drive_controller/test/
config/test_diff_drive_controller.yaml``; the limits' meaning is control_toolbox's
``RateLimiter`` (Jazzy), which its ``SpeedLimiter`` calls.

* Four of its names are **aliases** of ours (:data:`DIFF_DRIVE_ALIASES`): both are declared,
  always hold the same value, and a request or a params file that gives both with different
  values is refused (:func:`paired`).
* Names it shares with ours keep its **spelling** of values where it differs
  (:func:`limits_from_controller`): ``.NAN`` for "no limit", and ``max_deceleration`` written
  negative; they are stored in ours, so ``ros2 param get`` says the value in use.
* ``pose_covariance_diagonal`` and ``twist_covariance_diagonal`` are taken as there
  (:func:`covariance_diagonal`), but for one rule: no pose covariance given (``[]``, the
  default) is ours, growing with the distance travelled (``model/odometry.py``).
* The rest of its parameters are **not taken** (:data:`DIFF_DRIVE_NOT_TAKEN`, with the reason);
  one given with a value that changes its behaviour gets a warning at start
  (:func:`not_taken_warnings`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

from wmr_control.base.spec import ParameterError, short_repr
from wmr_control.control.speed_limiter import AngularLimits, LinearLimits

#: diff_drive_controller's name -> ours, where the two mean the same (the same unit too).
DIFF_DRIVE_ALIASES: dict[str, str] = {
    "wheel_separation": "chassis.track_width",  # "shortest distance between the wheels": b
    "wheel_radius": "chassis.wheel_radius",
    "odom_frame_id": "odom_frame",
    "base_frame_id": "base_frame",
}


def _nan(value: Any) -> bool:
    return isinstance(value, float) and math.isnan(value)


def _is(*neutral: Any) -> Callable[[Any], bool]:
    return lambda value: any(value == n or (_nan(n) and _nan(value)) for n in neutral)


def _any(value: Any) -> bool:
    return True


@dataclass(frozen=True)
class NotTaken:
    """A diff_drive_controller parameter that ``diff_drive`` does not take: why, and which
    values change nothing there (those given pass without a warning)."""

    reason: str
    neutral: Callable[[Any], bool] = field(default=_any)


_SYMMETRIC = ("ours are symmetric: reversing accelerates and decelerates within the forward "
              "limits, as diff_drive_controller's own default (.NAN) does")
_DEPRECATED = "deprecated in Jazzy (a limit of .NAN switches it off, as here)"
DIFF_DRIVE_NOT_TAKEN: dict[str, NotTaken] = {
    "left_wheel_names": NotTaken("the wheels are the joints left_wheel_joint and "
                                 "right_wheel_joint of joint_states",
                                 _is(["left_wheel_joint"])),
    "right_wheel_names": NotTaken("the wheels are the joints left_wheel_joint and "
                                  "right_wheel_joint of joint_states",
                                  _is(["right_wheel_joint"])),
    "wheel_separation_multiplier": NotTaken("calibrate chassis.track_width (wheel_separation) "
                                            "itself", _is(1.0)),
    "left_wheel_radius_multiplier": NotTaken("one wheel radius for both wheels "
                                             "(chassis.wheel_radius)", _is(1.0)),
    "right_wheel_radius_multiplier": NotTaken("one wheel radius for both wheels "
                                              "(chassis.wheel_radius)", _is(1.0)),
    "open_loop": NotTaken("wheel_odom is always dead-reckoned from the measured wheel angles",
                          _is(False)),
    "position_feedback": NotTaken("wheel_odom is always dead-reckoned from the wheel angles "
                                  "(joint_states position)", _is(True)),
    "velocity_rolling_window_size": NotTaken("the twist is the exact arc of the last sample "
                                             "(no rolling mean)"),
    "publish_rate": NotTaken("wheel_odom (and its tf) is published at every joint_states "
                             "sample that moved the wheels; rate bounds wheel_speed_ref",
                             lambda value: False),
    "tf_frame_prefix_enable": NotTaken("tf_frame_prefix alone decides: '' is no prefix here "
                                       "(diff_drive_controller: '' is the namespace, our '~')",
                                       _is(True)),
    "use_stamped_vel": NotTaken("removed before Jazzy; use_stamped_cmd_vel chooses the type "
                                "here", _is(True)),
    **{f"{axis}.{name}": NotTaken(_SYMMETRIC, _is(math.nan))
       for axis in ("linear.x", "angular.z")
       for name in ("max_acceleration_reverse", "max_deceleration_reverse", "min_jerk")},
    **{f"{axis}.{name}": NotTaken(_DEPRECATED, _is(True))
       for axis in ("linear.x", "angular.z")
       for name in ("has_velocity_limits", "has_acceleration_limits", "has_jerk_limits")},
    **{f"{axis}.min_acceleration": NotTaken(f"{_DEPRECATED}; use max_deceleration",
                                            _is(math.nan))
       for axis in ("linear.x", "angular.z")},
}


def paired(values: Mapping[str, Any], aliases: Mapping[str, str],
           other: str = "diff_drive_controller's") -> dict[str, Any]:
    """``values`` with each alias and its parameter holding the same value: one given, the
    other gets its value; both given with different values is a ParameterError that names
    both (nothing is guessed)."""
    out = dict(values)
    for alias, ours in aliases.items():
        if alias in values and ours in values:
            a, b = values[alias], values[ours]
            if a != b and not (_nan(a) and _nan(b)):
                raise ParameterError(
                    f"{alias} ({short_repr(a)}) and {ours} ({short_repr(b)}) are one "
                    f"parameter ({other} name and ours), given different values: give one "
                    "of them, or both the same value")
        elif alias in values:
            out[ours] = values[alias]
        elif ours in values:
            out[alias] = values[ours]
    return out


def limits_from_controller(values: Mapping[str, Any], current: Mapping[str, Any]
                           ) -> tuple[dict[str, Any], list[str]]:
    """The ``linear.x.*`` and ``angular.z.*`` limits of ``values`` in our spelling, and a note
    per conversion. diff_drive_controller (Jazzy) writes ``.NAN`` for "no limit" and its
    ``max_deceleration`` negative (control_toolbox's ``min_first_derivative_pos``: the lowest
    acceleration while moving forward); ours is the deceleration's size and 0 switches an
    acceleration or jerk limit off, while a velocity range always exists (the widest one we
    allow is "no limit": the wheel-speed limit still holds). A ``min_velocity`` of ``.NAN`` is
    ``-max_velocity``, as there. ``current`` holds the values not in ``values``. Anything
    else is left as given (to the validation)."""
    out = dict(values)
    notes: list[str] = []
    for group in (LinearLimits, AngularLimits):
        specs = group.specs()
        for name in ("max_acceleration", "max_deceleration", "max_jerk"):
            key = group.key(name)
            if _nan(out.get(key)):
                out[key] = 0.0
                notes.append(f"{key}: .nan (diff_drive_controller's 'no limit') stored as 0 "
                             "(ours: no limit)")
        key = group.key("max_deceleration")
        value = out.get(key)
        if isinstance(value, float) and value < 0:
            out[key] = -value
            notes.append(f"{key}: {value:g} (diff_drive_controller writes a deceleration "
                         f"negative) stored as {-value:g} {specs[key].unit} (ours: its size)")
        top, bottom = group.key("max_velocity"), group.key("min_velocity")
        if _nan(out.get(top)):
            out[top] = specs[top].maximum
            notes.append(f"{top}: .nan (diff_drive_controller's 'no limit') stored as "
                         f"{specs[top].maximum:g} {specs[top].unit}, the widest allowed")
        if _nan(out.get(bottom)):
            high = out.get(top, current.get(top))
            if isinstance(high, float) and math.isfinite(high):
                out[bottom] = max(-high, specs[bottom].minimum)
                notes.append(f"{bottom}: .nan (diff_drive_controller: -max_velocity) stored as "
                             f"{out[bottom]:g} {specs[bottom].unit}")
    return out, notes


COVARIANCE_AXES = ("x", "y", "z", "roll", "pitch", "yaw")  # diff_drive_controller's order


def covariance_diagonal(empty_allowed: bool) -> Callable[[Any], tuple[float, ...]]:
    """The check of a ``*_covariance_diagonal`` parameter: six variances (finite, >= 0; for
    x, y, z and roll, pitch, yaw, as diff_drive_controller reads them), or none where
    ``empty_allowed``; a ParameterError says why not."""
    def check(value: Any) -> tuple[float, ...]:
        values = list(value)
        if not values and empty_allowed:
            return ()
        if len(values) != 6:
            raise ParameterError(f"expected 6 variances ({', '.join(COVARIANCE_AXES)})"
                                 f"{' or none' if empty_allowed else ''}, got {len(values)}")
        for axis, v in zip(COVARIANCE_AXES, values, strict=True):
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or v < 0:
                raise ParameterError(f"the {axis} variance must be a finite number >= 0, got "
                                     f"{short_repr(v)}")
        return tuple(float(v) for v in values)

    return check


def not_taken_warnings(given: Mapping[str, Any]) -> list[str]:
    """One line per diff_drive_controller parameter in ``given`` that is not taken here and
    whose value would change something there."""
    return [f"{name}: {short_repr(value)} is not taken (diff_drive_controller's parameter): "
            f"{DIFF_DRIVE_NOT_TAKEN[name].reason}"
            for name, value in given.items()
            if name in DIFF_DRIVE_NOT_TAKEN and not DIFF_DRIVE_NOT_TAKEN[name].neutral(value)]


@dataclass(frozen=True)
class Convention:
    """Another package's parameter names and spellings that a node takes beside its own
    (``nodes.parameters.ParamBinding`` applies them at start and to every request)."""

    name: str  # whose: "diff_drive_controller's"
    aliases: Mapping[str, str]
    convert: Callable[[Mapping[str, Any], Mapping[str, Any]], tuple[dict[str, Any], list[str]]]
    warnings: Callable[[Mapping[str, Any]], list[str]]


DIFF_DRIVE_CONTROLLER = Convention("diff_drive_controller's", DIFF_DRIVE_ALIASES,
                                   limits_from_controller, not_taken_warnings)
