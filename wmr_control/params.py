"""Robot and motor parameters: defined once, with units, sources and validation.

Every default below describes one physically consistent vehicle close to the paper's
(Nørgaard, Poulsen, Ravn, DTU: about 80 kg, top speed about 0.8 m/s; see
``shared/paper/ERRATA.md``), driven by two Maxon RE40 48 V motors (order no. 148867).

Parameters are addressed by dotted keys (``chassis.mass``, ``motor.gear_ratio``) that are also
the ROS parameter names, and they load from a ROS params file (``config/robot.yaml``: a
``/**:`` section with ``ros__parameters``). A value of 0 for a friction, saturation or dead-zone
parameter switches that effect off.
"""

from __future__ import annotations

import dataclasses
import math
import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

import yaml


class ParameterError(ValueError):
    """An invalid parameter key or value; the message names the parameter."""


@dataclass(frozen=True)
class Spec:
    """What a parameter means: unit, description, source of the default, allowed range."""

    unit: str
    description: str
    source: str
    minimum: float = -math.inf
    maximum: float = math.inf
    min_exclusive: bool = False
    max_exclusive: bool = False
    integer: bool = False


def param(default: float, unit: str, description: str, source: str, *, minimum: float = -math.inf,
          maximum: float = math.inf, min_exclusive: bool = False, max_exclusive: bool = False,
          integer: bool = False) -> Any:
    """A dataclass field carrying its :class:`Spec` in the metadata."""
    spec = Spec(unit, description, source, minimum, maximum, min_exclusive, max_exclusive, integer)
    return field(default=default, metadata={"spec": spec})


def positive(default: float, unit: str, description: str, source: str, **kw: Any) -> Any:
    """A parameter that must be strictly positive."""
    return param(default, unit, description, source, minimum=0.0, min_exclusive=True, **kw)


def non_negative(default: float, unit: str, description: str, source: str, **kw: Any) -> Any:
    """A parameter that must be zero or positive (0 switches the effect off)."""
    return param(default, unit, description, source, minimum=0.0, **kw)


def spec_of(f: dataclasses.Field) -> Spec:
    return f.metadata["spec"]


def check_value(key: str, value: Any, spec: Spec) -> float:
    """Return ``value`` as a float, or raise :class:`ParameterError` naming ``key``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{key}: expected a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ParameterError(f"{key}: must be finite, got {value}")
    low_ok = value > spec.minimum if spec.min_exclusive else value >= spec.minimum
    if not low_ok:
        op = ">" if spec.min_exclusive else ">="
        raise ParameterError(f"{key}: must be {op} {spec.minimum:g} {spec.unit}, got {value:g}")
    high_ok = value < spec.maximum if spec.max_exclusive else value <= spec.maximum
    if not high_ok:
        op = "<" if spec.max_exclusive else "<="
        raise ParameterError(f"{key}: must be {op} {spec.maximum:g} {spec.unit}, got {value:g}")
    if spec.integer and value != int(value):
        raise ParameterError(f"{key}: must be a whole number, got {value:g}")
    return value


T = TypeVar("T")


def numeric_fields(cls_or_obj: Any) -> list[dataclasses.Field]:
    """The dataclass fields that carry a :class:`Spec` (numeric parameters)."""
    return [f for f in dataclasses.fields(cls_or_obj) if "spec" in f.metadata]


class ParamGroup:
    """Mixin for a frozen dataclass of numeric parameters: validation and overrides."""

    def __post_init__(self) -> None:
        for f in numeric_fields(self):
            object.__setattr__(self, f.name, check_value(self.key(f.name), getattr(self, f.name),
                                                         spec_of(f)))
        self.check_consistency()

    prefix: str = ""

    @classmethod
    def key(cls, name: str) -> str:
        return f"{cls.prefix}.{name}" if cls.prefix else name

    def check_consistency(self) -> None:
        """Cross-parameter checks; override in groups that have them."""

    @classmethod
    def specs(cls) -> dict[str, Spec]:
        return {cls.key(f.name): spec_of(f) for f in numeric_fields(cls)}

    def to_dict(self) -> dict[str, float]:
        """Flat ``{dotted key: value}``."""
        return {self.key(f.name): getattr(self, f.name) for f in numeric_fields(self)}

    def replace(self: T, overrides: Mapping[str, Any]) -> T:
        """A validated copy with ``overrides`` (dotted keys of this group) applied."""
        known = {self.key(f.name): f.name for f in numeric_fields(self)}
        changes = {}
        for key, value in overrides.items():
            if key not in known:
                raise ParameterError(f"unknown parameter {key!r}")
            changes[known[key]] = value
        return dataclasses.replace(self, **changes)  # type: ignore[type-var]


def with_prefix(cls: type[T], prefix: str) -> type[T]:
    """The same parameter group addressed under another prefix (``""``: bare names), so a node
    can expose ``fbl.k_l`` as ``k_l`` and its errors still name what the user typed."""
    return type(cls.__name__, (cls,), {"prefix": prefix, "__doc__": cls.__doc__})


# --------------------------------------------------------------------------------------------
# The vehicle
# --------------------------------------------------------------------------------------------

_DATASHEET = "Maxon RE40 48 V (148867) datasheet"


@dataclass(frozen=True)
class ChassisParams(ParamGroup):
    """Chassis geometry and mass properties (paper Section II, Fig. 1)."""

    prefix = "chassis"

    mass: float = positive(80.0, "kg", "chassis mass M (whole vehicle)",
                           "ERRATA.md: the DTU vehicle weighs about 80 kg")
    inertia: float = positive(4.9333, "kg*m^2", "yaw moment of inertia I about the centre of mass",
                              "uniform box l x b: M (l^2 + b^2) / 12")
    com_offset: float = param(0.15, "m",
                              "h: centre of mass ahead of the axle midpoint R (along X_R)",
                              "centre of mass at the chassis centre: h = d_f - l/2")
    track_width: float = positive(0.5, "m", "b: distance between the wheels (eq. 2)",
                                  "design value for an 80 kg AGV")
    wheel_radius: float = positive(0.1, "m", "r: wheel radius (eq. 1-3)",
                                   "design value for an 80 kg AGV")
    length: float = positive(0.7, "m", "l: chassis length (Fig. 1)", "design value")
    front_distance: float = non_negative(0.5, "m", "d_f: distance from the wheel axis to the front",
                                         "design value")

    def check_consistency(self) -> None:
        if self.front_distance > self.length:
            raise ParameterError(
                f"chassis.front_distance ({self.front_distance:g} m) must not exceed "
                f"chassis.length ({self.length:g} m)")
        if abs(self.com_offset) >= self.length:
            raise ParameterError(
                f"chassis.com_offset: |h| = {abs(self.com_offset):g} m must be below "
                f"chassis.length ({self.length:g} m)")


@dataclass(frozen=True)
class MotorParams(ParamGroup):
    """One DC motor with its gear (the same on both sides; Fig. 2, eq. 5-6)."""

    prefix = "motor"

    gear_ratio: float = positive(
        90.0, "1", "N: motor turns per wheel turn (omega_m = N omega)",
        "sized to the top speed: no-load 48 V / K_e / N = 8.8 rad/s = 0.88 m/s at the wheel")
    torque_constant: float = positive(0.0603, "N*m/A", "K_t = T_m / i_a", _DATASHEET)
    back_emf_constant: float = positive(0.0604386, "V*s/rad", "K_e = e / omega_m",
                                        _DATASHEET + ": speed constant 158 rpm/V")
    armature_resistance: float = positive(1.16, "ohm", "R_a", _DATASHEET)
    armature_inductance: float = positive(0.33e-3, "H", "L_a", _DATASHEET)
    rotor_inertia: float = positive(
        1.4635e-5, "kg*m^2", "J_r: rotor, gear and wheel inertia referred to the motor shaft",
        _DATASHEET + ": rotor 1.34e-5, plus a 2 kg wheel disc (0.01 kg m^2) / N^2")
    viscous_friction: float = non_negative(
        1.0e-6, "N*m*s/rad", "b_m: viscous friction at the motor shaft",
        "assumed: 0.8 mN m of the no-load friction at 7580 rpm")
    coulomb_friction: float = non_negative(
        3.37e-3, "N*m", "tau_c: Coulomb friction at the motor shaft",
        _DATASHEET + ": K_t * no-load current 69 mA - b_m * no-load speed")
    stiction_torque: float = non_negative(
        5.0e-3, "N*m",
        "T_s: breakaway torque; a shaft at rest stays at rest below it (Karnopp stick-slip)",
        "assumed 1.5 x tau_c (Armstrong-Helouvry et al. 1994, ref. [20])")
    current_limit: float = non_negative(
        6.0, "A", "armature current saturation |i| <= i_max (0: no limit)",
        "assumed drive peak limit, about 2 x the 3.12 A nominal current")
    supply_voltage: float = positive(48.0, "V", "motor supply: commands are clamped to +-this",
                                     _DATASHEET + ": nominal voltage")
    dead_zone: float = non_negative(
        0.5, "V", "start dead zone of the drive: |u| below it gives 0 V at the armature",
        "assumed H-bridge dead band, about 1 % of the supply")

    def check_consistency(self) -> None:
        if self.dead_zone >= self.supply_voltage:
            raise ParameterError(
                f"motor.dead_zone ({self.dead_zone:g} V) must be below motor.supply_voltage "
                f"({self.supply_voltage:g} V)")
        if 0.0 < self.stiction_torque < self.coulomb_friction:
            raise ParameterError(
                f"motor.stiction_torque ({self.stiction_torque:g} N*m) must be 0 (off) or at least "
                f"motor.coulomb_friction ({self.coulomb_friction:g} N*m)")


@dataclass(frozen=True)
class RobotParams:
    """The whole vehicle: chassis plus the two (identical) motors."""

    chassis: ChassisParams = field(default_factory=ChassisParams)
    motor: MotorParams = field(default_factory=MotorParams)

    GROUPS = ("chassis", "motor")

    @classmethod
    def specs(cls) -> dict[str, Spec]:
        return {**ChassisParams.specs(), **MotorParams.specs()}

    def to_dict(self) -> dict[str, float]:
        return {**self.chassis.to_dict(), **self.motor.to_dict()}

    def replace(self, overrides: Mapping[str, Any]) -> RobotParams:
        """A validated copy with dotted-key overrides (``chassis.mass`` ...)."""
        by_group: dict[str, dict[str, Any]] = {g: {} for g in self.GROUPS}
        for key, value in overrides.items():
            group = key.split(".", 1)[0]
            if group not in by_group:
                raise ParameterError(f"unknown parameter {key!r}")
            by_group[group][key] = value
        return RobotParams(self.chassis.replace(by_group["chassis"]),
                           self.motor.replace(by_group["motor"]))

    # Derived quantities shared by plant and controllers ------------------------------------

    @property
    def max_wheel_speed(self) -> float:
        """No-load wheel speed at full supply voltage [rad/s] (steady state, friction included)."""
        m = self.motor
        drive = m.torque_constant * (m.supply_voltage - m.dead_zone) / m.armature_resistance
        damping = (m.viscous_friction
                   + m.torque_constant * m.back_emf_constant / m.armature_resistance)
        return max(drive - m.coulomb_friction, 0.0) / damping / m.gear_ratio

    def wheel_speed_gain(self) -> float:
        """Steady wheel speed per volt without Coulomb friction [rad/s/V] (ERRATA eq. 5-6 test)."""
        m = self.motor
        return m.torque_constant / (
            m.armature_resistance * m.viscous_friction + m.torque_constant * m.back_emf_constant
        ) / m.gear_ratio


# --------------------------------------------------------------------------------------------
# ROS params files
# --------------------------------------------------------------------------------------------

def nest(flat: Mapping[str, Any]) -> dict[str, Any]:
    """``{"a.b": 1}`` -> ``{"a": {"b": 1}}`` (the shape of a ROS params file)."""
    out: dict[str, Any] = {}
    for key, value in flat.items():
        node = out
        *parents, leaf = key.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = value
    return out


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Inverse of :func:`nest`."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        full = f"{prefix}.{key}" if prefix else str(key)
        if isinstance(value, Mapping):
            out.update(flatten(value, full))
        else:
            out[full] = value
    return out


class _Yaml12FloatLoader(yaml.SafeLoader):
    """SafeLoader that reads ``1e-6`` as a float, as ROS's params parser does (YAML 1.1 reads
    it as a string)."""


_Yaml12FloatLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"""^(?:[-+]?(?:[0-9][0-9_]*)\.[0-9_]*(?:[eE][-+]?[0-9]+)?
                   |[-+]?(?:[0-9][0-9_]*)(?:[eE][-+]?[0-9]+)
                   |\.[0-9_]+(?:[eE][-+][0-9]+)?
                   |[-+]?\.(?:inf|Inf|INF)
                   |\.(?:nan|NaN|NAN))$""", re.X),
    list("-+0123456789."))


def load_yaml(text: str) -> Any:
    """Parse YAML as plain data (never objects), floats as in YAML 1.2."""
    return yaml.load(text, Loader=_Yaml12FloatLoader)  # noqa: S506 - a SafeLoader subclass


def read_ros_params(path: str | Path, node_name: str = "/**") -> dict[str, Any]:
    """Flat parameters that a ROS params file gives ``node_name`` (``/**`` first, then the node).

    The file is parsed as data only (a ``yaml.SafeLoader``); errors name the file and the problem.
    """
    path = Path(path)
    try:
        doc = load_yaml(path.read_text())
    except OSError as exc:
        raise ParameterError(f"{path}: cannot read: {exc.strerror}") from exc
    except yaml.YAMLError as exc:
        raise ParameterError(f"{path}: not valid YAML: {exc}") from exc
    if doc is None:
        return {}
    if not isinstance(doc, dict):
        raise ParameterError(f"{path}: expected a mapping of node names to 'ros__parameters'")
    out: dict[str, Any] = {}
    for section in ("/**", node_name.lstrip("/"), "/" + node_name.lstrip("/")):
        body = doc.get(section)
        if body is None:
            continue
        if not isinstance(body, dict) or "ros__parameters" not in body:
            raise ParameterError(f"{path}: section {section!r} has no 'ros__parameters'")
        params = body["ros__parameters"] or {}
        if not isinstance(params, dict):
            raise ParameterError(f"{path}: {section}.ros__parameters must be a mapping")
        out.update(flatten(params))
    return out


def ros_params_yaml(flat: Mapping[str, Any], section: str = "/**") -> str:
    """Render flat parameters as a ROS params file."""
    return yaml.safe_dump({section: {"ros__parameters": nest(flat)}}, sort_keys=False)


def annotated_robot_yaml(robot: RobotParams) -> str:
    """``robot`` as a ROS params file (``/**`` section) with each value's unit and source."""
    specs = RobotParams.specs()
    lines = ["# wmr_control robot parameters (SI units). Every node reads this '/**' section.",
             "/**:", "  ros__parameters:"]
    for group in RobotParams.GROUPS:
        lines.append(f"    {group}:")
        for key, value in robot.to_dict().items():
            if key.startswith(group + "."):
                spec = specs[key]
                lines.append(f"      # {spec.description} [{spec.unit}]; {spec.source}")
                lines.append(f"      {key.split('.', 1)[1]}: {value!r}")
    return "\n".join(lines) + "\n"


def load_robot(path: str | Path | None = None, overrides: Mapping[str, Any] | None = None,
               ignore: Iterable[str] = ()) -> RobotParams:
    """Robot parameters: defaults, then a params file's robot keys, then ``overrides``."""
    values: dict[str, Any] = {}
    if path is not None:
        values.update({k: v for k, v in read_ros_params(path).items()
                       if k.split(".", 1)[0] in RobotParams.GROUPS and k not in set(ignore)})
    values.update(overrides or {})
    return RobotParams().replace(values)


def parse_assignment(text: str) -> tuple[str, Any]:
    """``"key=value"`` -> ``(key, value)`` with the value parsed as YAML data."""
    key, sep, raw = text.partition("=")
    key = key.strip()
    if not sep or not key:
        raise ParameterError(f"expected KEY=VALUE, got {text!r}")
    try:
        value = load_yaml(raw) if raw.strip() else None
    except yaml.YAMLError:
        value = raw
    if value is None:
        raise ParameterError(f"{key}: missing value")
    return key, value
