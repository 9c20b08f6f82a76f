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
import os
import re
import reprlib
import stat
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
    bounds: str = ""  # why the range is what it is


def param(default: float, unit: str, description: str, source: str, *, minimum: float = -math.inf,
          maximum: float = math.inf, min_exclusive: bool = False, max_exclusive: bool = False,
          integer: bool = False, bounds: str = "") -> Any:
    """A dataclass field carrying its :class:`Spec` in the metadata."""
    spec = Spec(unit, description, source, minimum, maximum, min_exclusive, max_exclusive, integer,
                bounds)
    return field(default=default, metadata={"spec": spec})


def positive(default: float, unit: str, description: str, source: str, **kw: Any) -> Any:
    """A parameter that must be strictly positive (or at least ``minimum`` if given)."""
    if "minimum" in kw:
        return param(default, unit, description, source, **kw)
    return param(default, unit, description, source, minimum=0.0, min_exclusive=True, **kw)


def non_negative(default: float, unit: str, description: str, source: str, **kw: Any) -> Any:
    """A parameter that must be zero or positive (0 switches the effect off)."""
    return param(default, unit, description, source, minimum=0.0, **kw)


def spec_of(f: dataclasses.Field) -> Spec:
    return f.metadata["spec"]


def short_repr(value: Any, limit: int = 60) -> str:
    """``repr(value)`` cut to ``limit`` characters (an error line stays one short line)."""
    r = reprlib.Repr()
    r.maxstring = r.maxother = limit
    r.maxlist = r.maxtuple = r.maxdict = 6
    r.maxlevel = 2
    text = r.repr(value)
    return text if len(text) <= limit else text[:limit - 3] + "..."


def with_unit(value: float, unit: str) -> str:
    """``5 m``; a dimensionless value (unit ``1``) is shown without its unit."""
    return f"{value:g}" if unit in ("", "1") else f"{value:g} {unit}"


def check_value(key: str, value: Any, spec: Spec) -> float:
    """Return ``value`` as a float, or raise :class:`ParameterError` naming ``key``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{key}: expected a number, got {short_repr(value)}")
    try:
        value = float(value)
    except OverflowError:
        digits = int(value.bit_length() * math.log10(2)) + 1
        raise ParameterError(f"{key}: must be finite, got an integer of about {digits} "
                             "digits") from None
    if not math.isfinite(value):
        raise ParameterError(f"{key}: must be finite, got {value}")
    low_ok = value > spec.minimum if spec.min_exclusive else value >= spec.minimum
    if not low_ok:
        op = ">" if spec.min_exclusive else ">="
        raise ParameterError(f"{key}: must be {op} {with_unit(spec.minimum, spec.unit)}, "
                             f"got {value:g}")
    high_ok = value < spec.maximum if spec.max_exclusive else value <= spec.maximum
    if not high_ok:
        op = "<" if spec.max_exclusive else "<="
        raise ParameterError(f"{key}: must be {op} {with_unit(spec.maximum, spec.unit)}, "
                             f"got {value:g}")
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
                raise ParameterError(f"unknown parameter {short_repr(key)}")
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
    """Chassis geometry and mass properties (paper Section II, Fig. 1).

    The bounds hold any wheeled robot from a 0.1 kg desk toy to a 10 t vehicle; beyond them
    the model's numbers (and the simulation's conditioning) are not those of a robot.
    """

    prefix = "chassis"

    mass: float = positive(80.0, "kg", "chassis mass M (whole vehicle)",
                           "ERRATA.md: the DTU vehicle weighs about 80 kg",
                           minimum=0.1, maximum=1e4, bounds="a 0.1 kg toy to a 10 t vehicle")
    inertia: float = positive(4.9333, "kg*m^2", "yaw moment of inertia I about the centre of mass",
                              "uniform box l x b: M (l^2 + b^2) / 12",
                              minimum=1e-6, maximum=1e6,
                              bounds="M (l^2 + b^2) / 12 over the mass and size bounds")
    com_offset: float = param(0.15, "m",
                              "h: centre of mass ahead of the axle midpoint R (along X_R)",
                              "centre of mass at the chassis centre: h = d_f - l/2",
                              minimum=-10.0, maximum=10.0,
                              bounds="|h| below chassis.length (checked), at most 10 m")
    track_width: float = positive(0.5, "m", "b: distance between the wheels (eq. 2)",
                                  "design value for an 80 kg AGV", minimum=0.01, maximum=10.0,
                                  bounds="1 cm to 10 m: any wheeled robot")
    wheel_radius: float = positive(0.1, "m", "r: wheel radius (eq. 1-3)",
                                   "design value for an 80 kg AGV", minimum=1e-3, maximum=5.0,
                                   bounds="1 mm to 5 m: any wheel")
    length: float = positive(0.7, "m", "l: chassis length (Fig. 1)", "design value",
                             minimum=0.01, maximum=20.0, bounds="1 cm to 20 m: any robot")
    front_distance: float = non_negative(0.5, "m", "d_f: distance from the wheel axis to the front",
                                         "design value", maximum=20.0,
                                         bounds="within chassis.length (checked)")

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
    """One DC motor with its gear (the same on both sides; Fig. 2, eq. 5-6).

    The bounds hold any brushed DC drive from a 1 W micromotor to a 100 kW traction motor.
    The lower bounds of ``armature_inductance`` and the upper one of ``armature_resistance``
    keep the electrical time constant ``L_a / R_a >= 1 ns``: the plant's exact (matrix
    exponential) discretisation stays accurate to about 1e-7 at any step up to 1 s there.
    """

    prefix = "motor"

    gear_ratio: float = positive(
        90.0, "1", "N: motor turns per wheel turn (omega_m = N omega)",
        "sized to the top speed: no-load 48 V / K_e / N = 8.8 rad/s = 0.88 m/s at the wheel",
        minimum=0.1, maximum=1e4, bounds="an overdrive of 10:1 to a 10000:1 gear train")
    torque_constant: float = positive(0.0603, "N*m/A", "K_t = T_m / i_a", _DATASHEET,
                                      minimum=1e-4, maximum=100.0,
                                      bounds="micromotors (1 mN m/A) to traction motors")
    back_emf_constant: float = positive(0.0604386, "V*s/rad", "K_e = e / omega_m",
                                        _DATASHEET + ": speed constant 158 rpm/V",
                                        minimum=1e-4, maximum=100.0,
                                        bounds="as K_t, which it equals in SI units (checked "
                                        "within a factor 2)")
    armature_resistance: float = positive(1.16, "ohm", "R_a", _DATASHEET, minimum=1e-3,
                                          maximum=1e3, bounds="1 mohm to 1 kohm")
    armature_inductance: float = positive(0.33e-3, "H", "L_a", _DATASHEET, minimum=1e-6,
                                          maximum=10.0,
                                          bounds="1 uH (L_a / R_a >= 1 ns) to 10 H")
    rotor_inertia: float = positive(
        1.4635e-5, "kg*m^2", "J_r: rotor, gear and wheel inertia referred to the motor shaft",
        _DATASHEET + ": rotor 1.34e-5, plus a 2 kg wheel disc (0.01 kg m^2) / N^2",
        minimum=1e-9, maximum=10.0, bounds="a 6 mm micromotor to a large traction motor")
    viscous_friction: float = non_negative(
        1.0e-6, "N*m*s/rad", "b_m: viscous friction at the motor shaft",
        "assumed: 0.8 mN m of the no-load friction at 7580 rpm", maximum=10.0,
        bounds="at most 10 N m per rad/s")
    coulomb_friction: float = non_negative(
        3.37e-3, "N*m", "tau_c: Coulomb friction at the motor shaft",
        _DATASHEET + ": K_t * no-load current 69 mA - b_m * no-load speed", maximum=1e3,
        bounds="at most 1 kN m at the shaft")
    stiction_torque: float = non_negative(
        5.0e-3, "N*m",
        "T_s: breakaway torque; a shaft at rest stays at rest below it (Karnopp stick-slip)",
        "assumed 1.5 x tau_c (Armstrong-Helouvry et al. 1994, ref. [20])", maximum=1e3,
        bounds="0 or at least tau_c (checked), at most 1 kN m")
    current_limit: float = non_negative(
        6.0, "A", "armature current saturation |i| <= i_max (0: no limit)",
        "assumed drive peak limit, about 2 x the 3.12 A nominal current", maximum=1e4,
        bounds="at most 10 kA")
    supply_voltage: float = positive(48.0, "V", "motor supply: commands are clamped to +-this",
                                     _DATASHEET + ": nominal voltage", minimum=0.1,
                                     maximum=1e4, bounds="0.1 V to 10 kV")
    dead_zone: float = non_negative(
        0.5, "V", "start dead zone of the drive: |u| below it gives 0 V at the armature",
        "assumed H-bridge dead band, about 1 % of the supply", maximum=1e4, max_exclusive=True,
        bounds="below the supply (checked)")

    def check_consistency(self) -> None:
        if self.dead_zone >= self.supply_voltage:
            raise ParameterError(
                f"motor.dead_zone ({self.dead_zone:g} V) must be below motor.supply_voltage "
                f"({self.supply_voltage:g} V)")
        if 0.0 < self.stiction_torque < self.coulomb_friction:
            raise ParameterError(
                f"motor.stiction_torque ({self.stiction_torque:g} N*m) must be 0 (off) or at least "
                f"motor.coulomb_friction ({self.coulomb_friction:g} N*m)")
        ratio = self.torque_constant / self.back_emf_constant
        if not 0.5 <= ratio <= 2.0:
            raise ParameterError(
                f"motor.torque_constant ({self.torque_constant:g} N*m/A) and "
                f"motor.back_emf_constant ({self.back_emf_constant:g} V*s/rad) are one constant "
                f"in SI units: they may differ by a factor of 2 at most")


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
                raise ParameterError(f"unknown parameter {short_repr(key)}")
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


MAX_PARAMS_FILE_BYTES = 1 << 20  # a params file is text of a few kB; 1 MiB is plenty
MAX_YAML_DEPTH = 64  # nesting of mappings and sequences (ROS params files use a few levels)


_RCL_TRUE = frozenset("Y y yes Yes YES true True TRUE on On ON".split())
_RCL_FALSE = frozenset("N n no No NO false False FALSE off Off OFF".split())
_RCL_INT = re.compile(r"[-+]?(?:0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)\Z")  # strtol(s, 0)
_RCL_FLOAT = re.compile(r"""[-+]?(?:(?:[0-9]+\.?[0-9]*|\.[0-9]+)(?:[eE][-+]?[0-9]+)?
                             |0[xX](?:[0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)(?:[pP][-+]?[0-9]+)?
                             |inf(?:inity)?|nan)\Z""", re.X | re.I)  # strtod(s)
_RCL_YAML_FLOAT = {**{f"{sign}.{w}": sign + "inf" for sign in ("", "+", "-")
                      for w in ("inf", "Inf", "INF")},
                   ".nan": "nan", ".NaN": "nan", ".NAN": "nan"}  # rcl's own spellings
_RCL_TAG = "tag:wmr_control,2026:rcl"


def rcl_scalar(text: str) -> Any:
    """A plain (unquoted) YAML scalar as rcl's params parser reads it
    (``rcl_yaml_param_parser``'s ``get_value``): a bool from its list of words, else an integer
    as C's ``strtol(text, 0)`` reads the whole text (``0x1A`` hex, ``010`` octal; an integer
    beyond 64 bits falls through), else a float as ``strtod`` reads the whole text (``1e-6``,
    ``inf``), else the string itself. So ``1:30`` is the string ``"1:30"`` (YAML 1.1: 90),
    ``1_000`` and ``0o17`` are strings, and ``~`` or ``null`` is the string, not null."""
    if text in _RCL_TRUE:
        return True
    if text in _RCL_FALSE:
        return False
    if text in _RCL_YAML_FLOAT:
        return float(_RCL_YAML_FLOAT[text])
    if _RCL_INT.match(text):
        body = text.lstrip("+-")
        base = 16 if body[:2] in ("0x", "0X") else 8 if len(body) > 1 and body[0] == "0" else 10
        value = int(text, base)
        if -INT64 <= value < INT64:
            return value
    if _RCL_FLOAT.match(text):
        body = text.lstrip("+-")
        if body[:2] in ("0x", "0X"):
            value = float.fromhex(text)
        else:
            value = float(text)
        if not math.isinf(value) or "inf" in text.lower():  # strtod: ERANGE on overflow
            return value
    return text


class _RclLoader(yaml.SafeLoader):
    """SafeLoader that types plain scalars as rcl does (:func:`rcl_scalar`: YAML 1.2-ish, so
    ``1e-6`` is a float, ``1:30`` a string), and refuses what rcl's parser refuses or what
    could not end: aliases (rcl: "Will not support aliasing"; they make alias bombs), nesting
    deeper than ``MAX_YAML_DEPTH`` and an empty value (rcl: "No value")."""

    def resolve(self, kind: Any, value: Any, implicit: Any) -> str:
        if kind is yaml.ScalarNode and implicit[0] and value != "":
            return _RCL_TAG
        return super().resolve(kind, value, implicit)

    def construct_rcl(self, node: Any) -> Any:
        return rcl_scalar(self.construct_scalar(node))

    def construct_mapping(self, node: Any, deep: bool = False) -> Any:
        """Keys are names (rcl never types them: a parameter ``y`` stays ``"y"``)."""
        for key_node, _ in node.value:
            if key_node.tag == _RCL_TAG:
                key_node.tag = "tag:yaml.org,2002:str"
        return super().construct_mapping(node, deep)

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(
                None, None, "aliases (*name) are not supported in ROS params files",
                event.start_mark)
        depth = getattr(self, "_wmr_depth", 0)
        if depth >= MAX_YAML_DEPTH:
            raise yaml.composer.ComposerError(
                None, None, f"nested more than {MAX_YAML_DEPTH} levels deep",
                self.peek_event().start_mark)
        self._wmr_depth = depth + 1
        try:
            return super().compose_node(parent, index)
        finally:
            self._wmr_depth = depth


_RclLoader.add_constructor(_RCL_TAG, _RclLoader.construct_rcl)


def yaml_error_line(exc: Exception) -> str:
    """One line for a YAML error: ``line L, column C: problem``."""
    mark = getattr(exc, "problem_mark", None) or getattr(exc, "context_mark", None)
    problem = getattr(exc, "problem", None) or getattr(exc, "context", None) or str(exc)
    problem = " ".join(str(problem).split())[:120]
    if mark is None:
        return problem
    return f"line {mark.line + 1}, column {mark.column + 1}: {problem}"


def load_yaml(text: str) -> Any:
    """Parse YAML as plain data (never objects), scalars typed as rcl types them. Raises
    ``yaml.YAMLError`` for anything that is not such data (also too deep or too large)."""
    try:
        return yaml.load(text, Loader=_RclLoader)  # noqa: S506 - a SafeLoader subclass
    except (RecursionError, ValueError) as exc:  # ValueError: an integer of > 4300 digits
        raise yaml.YAMLError(" ".join(str(exc).split())[:120]) from None


def read_text_file(path: str | Path, max_bytes: int = MAX_PARAMS_FILE_BYTES) -> str:
    """A small regular text file's contents, or :class:`ParameterError` naming the file (not a
    regular file, larger than ``max_bytes``, not UTF-8, unreadable)."""
    path = Path(path)
    try:
        if not stat.S_ISREG(os.stat(path).st_mode):  # before opening: a FIFO's open blocks
            if path.is_dir():
                raise IsADirectoryError
            raise ParameterError(f"{path}: not a regular file")
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK)  # a FIFO swapped in meanwhile
        with open(fd, "rb") as f:
            info = os.fstat(f.fileno())
            if not stat.S_ISREG(info.st_mode):
                raise ParameterError(f"{path}: not a regular file")
            if info.st_size > max_bytes:
                raise ParameterError(f"{path}: {info.st_size} bytes is too large for a params "
                                     f"file (at most {max_bytes})")
            data = f.read(max_bytes + 1)
    except IsADirectoryError:
        raise ParameterError(f"{path}: is a directory, not a params file") from None
    except OSError as exc:
        raise ParameterError(f"{path}: cannot read: {exc.strerror}") from None
    if len(data) > max_bytes:
        raise ParameterError(f"{path}: too large for a params file (at most {max_bytes} bytes)")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ParameterError(f"{path}: not a text file (invalid UTF-8 at byte {exc.start})"
                             ) from None


_NAME_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_SECTION_TOKEN = re.compile(r"(?:[A-Za-z_][A-Za-z0-9_]*|\*\*?)\Z")
INT64 = 2 ** 63


def namespace_problem(namespace: str) -> str | None:
    """Why ``namespace`` is not a valid ROS namespace (rcl's rules: tokens of letters, digits
    and underscores, not starting with a digit, separated by single ``/``), or None. ``""``
    and ``"/"`` are the root; a relative name gets a leading ``/``."""
    if namespace in ("", "/"):
        return None
    if len(namespace) > 200:  # rcl allows 245; the graph's topic names need the rest
        return f"namespace is longer than 200 characters ({len(namespace)})"
    body = namespace[1:] if namespace.startswith("/") else namespace
    for token in body.split("/"):
        if not token:
            return f"invalid namespace {short_repr(namespace)}: empty name between '/'"
        if not _NAME_TOKEN.match(token):
            which = "" if token == namespace else f" (in {short_repr(namespace)})"
            return (f"invalid namespace {short_repr(token)}{which}: a name is letters, digits "
                    "and '_', not starting with a digit")
    return None


_FRAME_TOKEN = re.compile(r"[A-Za-z0-9_.-]+\Z")


def frame_id_problem(frame: str, prefix: bool = False) -> str | None:
    """Why ``frame`` is not a tf2 frame id (names of letters, digits, ``_``, ``-`` and ``.``
    separated by single ``/``; no leading ``/``, as tf2 wants), or None. ``prefix``: a frame
    prefix, which may also be ``""`` (none) or ``"~"`` (the namespace), and may have one ``/``
    at each end (``/robot1/``, as a namespace is written)."""
    if prefix:
        if frame in ("", "~"):
            return None
        body = frame[1:] if frame.startswith("/") else frame
        body = body[:-1] if body.endswith("/") else body
    else:
        body = frame
    if len(frame) > 200:
        return f"frame id is longer than 200 characters ({len(frame)})"
    if not body:
        return "empty frame id"
    tokens = body.split("/")
    if not all(tokens):
        return f"invalid frame id {short_repr(frame)}: empty name between '/'"
    bad = next((t for t in tokens if not _FRAME_TOKEN.match(t)), None)
    if bad is not None:
        return (f"invalid frame id {short_repr(frame)}: a name is letters, digits, '_', '-' "
                "and '.'")
    return None


def ros_value_problem(value: Any) -> str | None:
    """Why ``value`` cannot be a ROS parameter value (what rcl's params parser and rclpy
    accept: a bool, an int64, a float, a string, or a non-empty list of one of these types),
    or None."""
    def scalar(v: Any) -> str | None:
        if isinstance(v, bool):
            return "bool"
        if isinstance(v, int):
            return "int" if -INT64 <= v < INT64 else None
        if isinstance(v, (float, str)):
            return type(v).__name__
        return None

    if isinstance(value, list):
        if not value:
            return "an empty list has no type"
        kinds = {scalar(v) for v in value}
        if None in kinds:
            return "list items must be bools, 64-bit integers, floats or strings"
        if len(kinds) > 1:
            return f"list items must all have one type, got {', '.join(sorted(kinds))}"
        return None
    if value is None:
        return "no value"
    if isinstance(value, int) and not isinstance(value, bool) and scalar(value) is None:
        return "integer out of the 64-bit range"
    if scalar(value) is None:
        return f"not a ROS parameter value ({type(value).__name__})"
    return None


def _check_sections(path: Path, doc: Mapping[Any, Any], where: str = "") -> None:
    """Every section of a ROS params file: node names, ``ros__parameters``, and values."""
    for key, body in doc.items():
        name = f"{where}/{key}" if where else str(key)
        if not isinstance(key, str) or not all(
                _SECTION_TOKEN.match(t) for t in key.strip("/").split("/")):
            raise ParameterError(f"{path}: invalid node name {short_repr(key)}")
        if not isinstance(body, dict):
            raise ParameterError(f"{path}: section {short_repr(name)} has no 'ros__parameters'")
        if "ros__parameters" not in body:
            _check_sections(path, body, name)  # a namespace: ns: {node: {ros__parameters}}
            continue
        if len(body) > 1:
            raise ParameterError(f"{path}: section {short_repr(name)} has keys besides "
                                 "'ros__parameters'")
        params = body["ros__parameters"] or {}
        if not isinstance(params, dict):
            raise ParameterError(f"{path}: {name}.ros__parameters must be a mapping")
        for pkey, value in flatten(params).items():
            problem = ros_value_problem(value)
            if problem:
                raise ParameterError(f"{path}: {name}: {pkey}: {problem}")


def read_ros_params(path: str | Path, node_name: str = "/**") -> dict[str, Any]:
    """Flat parameters that a ROS params file gives ``node_name`` (``/**`` first, then the node).

    The file is parsed as data only (a ``yaml.SafeLoader``) and checked as a whole as rcl would
    (every section, every value), so what passes here also passes ``--params-file``; errors are
    one line naming the file (and the line and column, or the section and key).
    """
    path = Path(path)
    try:
        doc = load_yaml(read_text_file(path))
    except yaml.YAMLError as exc:
        raise ParameterError(f"{path}: not valid YAML: {yaml_error_line(exc)}") from None
    if doc is None:
        return {}
    if not isinstance(doc, dict):
        raise ParameterError(f"{path}: expected a mapping of node names to 'ros__parameters'")
    _check_sections(path, doc)
    out: dict[str, Any] = {}
    for section in ("/**", node_name.lstrip("/"), "/" + node_name.lstrip("/")):
        body = doc.get(section)
        if body is None:
            continue
        out.update(flatten(body["ros__parameters"] or {}))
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
