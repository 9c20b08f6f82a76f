"""ROS parameters from the core's dataclasses: declared with their units, ranges and
descriptions, validated as a whole before any applies (:class:`ParamBinding`), and the frame
names and prefixes the nodes take."""

from __future__ import annotations

import array
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import yaml
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from wmr_control.base.names import frame_id_problem
from wmr_control.base.spec import ParameterError, ParamGroup, spec_of
from wmr_control.base.spec import numeric_fields as _numeric_fields
from wmr_control.graph.conventions import Convention, paired
from wmr_control.model.robot import ChassisParams, MotorParams, RobotParams
from wmr_control.storage.params_files import load_yaml

ROBOT_GROUPS: dict[str, type[ParamGroup]] = {"chassis": ChassisParams, "motor": MotorParams}


# Parameters ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class Extra:
    """A non-numeric parameter (bool, string; a tuple default: a double array): default,
    meaning, and an optional check that returns the accepted value or raises ParameterError."""

    default: Any
    description: str
    check: Callable[[Any], Any] | None = None
    read_only: bool = False


def _descriptor(spec: Any, source: str, with_range: bool = True) -> ParameterDescriptor:
    lo, hi = spec.minimum, spec.maximum
    bounds = []
    number = (lambda v: f"{int(v)}") if spec.integer else (lambda v: f"{v:g}")
    if math.isfinite(lo):
        bounds.append(f"{'>' if spec.min_exclusive else '>='} {number(lo)}")
    if math.isfinite(hi):
        bounds.append(f"{'<' if spec.max_exclusive else '<='} {number(hi)}")
    unit = f" [{spec.unit}]" if spec.unit != "1" else ""
    text = f"{spec.description}{unit}" + (f"; {', '.join(bounds)}" if bounds else "")
    desc = ParameterDescriptor(description=f"{text}. Default: {source}", dynamic_typing=True)
    # A FloatingPointRange is inclusive at both ends: advertise one only where the bounds are
    # (an exclusive bound is stated in the description and enforced by the validation).
    if with_range and _inclusive_range(spec):
        desc.floating_point_range = [FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]
    if with_range and _integer_range(spec):  # a count or a seed: every whole number in it
        desc.integer_range = [IntegerRange(from_value=math.ceil(lo), to_value=math.floor(hi),
                                           step=1)]
    return desc


def _inclusive_range(spec: Any) -> bool:
    return (math.isfinite(spec.minimum) and math.isfinite(spec.maximum) and not spec.integer
            and not spec.min_exclusive and not spec.max_exclusive)


def _integer_range(spec: Any) -> bool:
    """An integer parameter's range (both ends finite; an exclusive end is the next whole
    number in, which is not advertised: it is stated and checked like a double's)."""
    return (spec.integer and math.isfinite(spec.minimum) and math.isfinite(spec.maximum)
            and not spec.min_exclusive and not spec.max_exclusive)


def as_integer(param: Parameter) -> Parameter:
    """A whole number given for an integer parameter, as an integer: a double with no
    fraction (``noise.seed: 0.0``, what config files before integer parameters wrote, or
    ``wmr bringup``'s values) or a string that reads as one. A fraction (``2.5``) or anything
    else is left to validation, which refuses it with the reason."""
    value = param.value
    if isinstance(value, str):
        try:
            value = load_yaml(value)
        except yaml.YAMLError:
            return param
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return param
    if isinstance(value, float) and not (math.isfinite(value) and value.is_integer()):
        return param
    return Parameter(param.name, Parameter.Type.INTEGER, int(value))


def as_double(param: Parameter) -> Parameter:
    """A number given for a double parameter, as a double: an integer (``ros2 param set ... -20``)
    or a string that reads as a float in YAML 1.2 (``ros2 param dump`` writes ``1e-06``, which
    ``ros2 param load``'s YAML 1.1 reads back as a string). Anything else is left to validation."""
    value = param.value
    if isinstance(value, int) and not isinstance(value, bool):
        return Parameter(param.name, Parameter.Type.DOUBLE, float(value))
    if isinstance(value, str):
        try:
            number = load_yaml(value)
        except yaml.YAMLError:
            return param
        if isinstance(number, float) or (isinstance(number, int)
                                         and not isinstance(number, bool)):
            return Parameter(param.name, Parameter.Type.DOUBLE, float(number))
    return param


def as_doubles(value: Any) -> Any:
    """A list of numbers given for a double array, as doubles (integers; strings that read as
    floats, as :func:`as_double`; an empty list of any type: ``ros2 param load`` of a dumped
    ``[]``; ``None``: what rcl makes of a params file's ``[]``). Anything else is left to
    validation."""
    if value is None:
        return []
    if not isinstance(value, (list, tuple, array.array)):  # rclpy: array('d') from a message
        return value
    out = [as_double(Parameter("item", value=v)).value
           if isinstance(v, (int, str)) and not isinstance(v, bool) else v for v in value]
    return out if all(isinstance(v, float) for v in out) else list(value)


class ParamBinding:
    """Declares parameter groups (and extras) on a node; validate, then apply.

    Initial values are validated at construction (a bad params file raises ParameterError and
    the node stops). A set-parameters request is checked as a whole against the current values:
    one invalid value rejects the request with its reason and nothing changes; a valid one is
    applied after it is accepted (``on_apply``), so it takes effect from the next cycle on.

    ``deferred`` (a managed node): the values are declared but validated only by :meth:`load`
    (at configure); until then, and again after :meth:`unload` (cleanup), ``settings`` is None,
    "read at start" values may change, and a request is refused only where it turns valid
    values invalid (configure says what is wrong with values that never were valid).

    A ``convention`` (``graph.conventions``) adds another package's names of some parameters
    (aliases: declared too, always holding the same value, so ``ros2 param get`` of either says
    the value in use) and its spelling of values (converted to ours before anything is stored
    or checked). A request that sets one name sets both; one that gives both, or a params file
    that does, with different values is refused with the reason (by :meth:`load`: at
    construction, or at configure where ``deferred``).
    """

    def __init__(self, node: Node, groups: Mapping[str, type[ParamGroup]],
                 extras: Mapping[str, Extra] | None = None,
                 check: Callable[[SimpleNamespace], None] | None = None,
                 on_apply: Callable[[SimpleNamespace], None] | None = None,
                 deferred: bool = False,
                 convention: Convention | None = None) -> None:
        self._node = node
        self._groups = dict(groups)
        self._extras = dict(extras or {})
        self._check = check
        self._on_apply = on_apply
        self._names: set[str] = set()
        self._doubles: set[str] = set()
        self._integers: set[str] = set()  # counts and seeds: ROS integer parameters
        for cls in self._groups.values():
            for f in _numeric_fields(cls):
                name = cls.key(f.name)
                integer = spec_of(f).integer
                # declared without its range, so a bad initial value gets our message below
                node.declare_parameter(name, int(f.default) if integer else f.default,
                                       _descriptor(spec_of(f), spec_of(f).source,
                                                   with_range=False))
                self._names.add(name)
                (self._integers if integer else self._doubles).add(name)
        self._arrays: set[str] = set()  # double arrays (stored as such, whatever is given)
        for name, extra in self._extras.items():
            # "read at start" is enforced below rather than by a read-only descriptor, so
            # setting the value it already has (``ros2 param load`` of a dump) is accepted
            array = isinstance(extra.default, tuple)
            node.declare_parameter(name, list(extra.default) if array else extra.default,
                                   ParameterDescriptor(description=extra.description,
                                                       dynamic_typing=array))
            self._names.add(name)
            if array:
                self._arrays.add(name)
        self._convention = convention
        self._aliases = dict(convention.aliases) if convention else {}
        self._twins: dict[str, str] = {}  # twin added to a request -> the name it was given as
        for alias, ours in self._aliases.items():
            self._declare_alias(alias, ours)
        # initial values from a params file or overrides: in our spelling, stored as doubles
        # (an alias and its parameter given different values: load() says so)
        declared = {n: node.get_parameter(n).value for n in self._names}
        given = {n: declared[n] for n in _given(node, declared, self._default)}
        if convention:
            for line in convention.warnings(_overrides(node)):
                node.get_logger().warning(line)
        initial = {**declared, **self._translate(given, declared)}
        changed = [self._parameter(n, v) for n, v in sorted(initial.items())
                   if self._parameter(n, v).type_ != node.get_parameter(n).type_
                   or v != declared[n]]
        if changed:
            node.set_parameters(changed)
        self._values = initial
        self.settings: SimpleNamespace | None = None
        self._advertised = False
        self._pending: tuple[dict[str, Any], SimpleNamespace | None] | None = None
        if not deferred:
            self.load()
        node.add_pre_set_parameters_callback(self._coerce)
        node.add_on_set_parameters_callback(self._validate)
        node.add_post_set_parameters_callback(self._apply)

    def load(self) -> SimpleNamespace:
        """Validate the current values into ``settings`` (ParameterError says why not: a bad
        value, or an alias and its parameter at different values)."""
        self.settings = self._build(self._values)
        if not self._advertised:  # valid: now advertise the ranges
            self._advertised = True
            node = self._node
            for cls in self._groups.values():
                for f in _numeric_fields(cls):
                    if _inclusive_range(spec_of(f)) or _integer_range(spec_of(f)):
                        node.set_descriptor(cls.key(f.name), _descriptor(spec_of(f),
                                                                         spec_of(f).source))
            for alias, ours in self._aliases.items():  # an alias's too, as its parameter's
                if ours in self._doubles and _inclusive_range(self.specs[ours]):
                    desc = node.describe_parameter(alias)
                    desc.floating_point_range = node.describe_parameter(
                        ours).floating_point_range
                    node.set_descriptor(alias, desc)
        return self.settings

    def unload(self) -> None:
        """Back to declared-only values (a managed node's cleanup)."""
        self.settings = None

    def _build(self, values: Mapping[str, Any]) -> SimpleNamespace:
        if self._aliases:  # an alias and its parameter are one: at one value
            paired({n: values[n] for pair in self._aliases.items() for n in pair},
                   self._aliases, self._whose)
        out = SimpleNamespace()
        for attr, cls in self._groups.items():
            kwargs = {f.name: values[cls.key(f.name)] for f in _numeric_fields(cls)}
            setattr(out, attr, cls(**kwargs))
        for name, extra in self._extras.items():
            value = values[name]
            if isinstance(extra.default, tuple) and isinstance(value, (list, tuple,
                                                                       array.array)):
                pass  # a double array
            elif not isinstance(value, type(extra.default)):
                raise ParameterError(f"{name}: expected a {type(extra.default).__name__}, "
                                     f"got {value!r}")
            try:
                setattr(out, name, extra.check(value) if extra.check else value)
            except ParameterError as exc:
                raise ParameterError(f"{name}: {exc}") from None
        if self._check:
            self._check(out)
        return out

    def _coerce(self, params: list[Parameter]) -> list[Parameter]:
        """Before anything is stored: numbers for double parameters become doubles, so a
        parameter's type never changes; another package's spelling becomes ours, and an alias
        brings its twin (both are set together)."""
        request = {p.name: p.value for p in params if p.name in self._names}
        if not request:
            return params
        translated = self._translate(request, self._values)
        self._twins = {n: self._twin(n) for n in translated if n not in request}
        out = [p if p.name not in translated else self._parameter(p.name, translated[p.name])
               for p in params]
        return out + [self._parameter(n, translated[n]) for n in self._twins]

    def _translate(self, request: dict[str, Any], current: Mapping[str, Any]
                   ) -> dict[str, Any]:
        """``request`` as it is stored: doubles as doubles, the convention's spelling as ours,
        each alias with its twin (both given with different values: left as given, for
        ``_build`` to refuse, in a request or at :meth:`load`)."""
        out = {n: as_double(Parameter(n, value=v)).value if n in self._doubles
               and isinstance(v, (int, str)) and not isinstance(v, bool) else v
               for n, v in request.items()}
        for n in self._integers & set(out):
            out[n] = as_integer(Parameter(n, value=out[n])).value
        for n in self._arrays & set(out):
            out[n] = as_doubles(out[n])
        if self._convention:
            pending = {n: v for n, v in out.items() if n not in self._aliases}
            converted, notes = self._convention.convert(pending, current)
            out.update(converted)
            for note in notes:
                self._node.get_logger().info(note)
        return self._twinned(out)

    def _twinned(self, values: Mapping[str, Any]) -> dict[str, Any]:
        """``values`` with the twin of each alias or parameter given alone, at its value (both
        given: left as they are, ``_build`` checks they agree)."""
        out = dict(values)
        for alias, ours in self._aliases.items():
            if alias in values and ours not in values:
                out[ours] = values[alias]
            elif ours in values and alias not in values:
                out[alias] = values[ours]
        return out

    @property
    def _whose(self) -> str:
        """Whose names the aliases are (in the message refusing one at another value)."""
        return self._convention.name if self._convention else "another"

    def _twin(self, name: str) -> str:
        """The other name of an alias pair."""
        for alias, ours in self._aliases.items():
            if name in (alias, ours):
                return ours if name == alias else alias
        raise KeyError(name)

    def _declare_alias(self, alias: str, ours: str) -> None:
        """``alias`` declared like ``ours`` (its default, type and range), its description
        saying whose name it is."""
        whose = f"{self._convention.name} name of {ours}" if self._convention else ours
        specs = self.specs
        if ours in specs:
            desc = _descriptor(specs[ours], specs[ours].source, with_range=False)
            self._doubles.add(alias)
        else:
            desc = ParameterDescriptor(description=self._extras[ours].description)
        desc.description = f"{whose} (the same parameter): {desc.description}"
        self._node.declare_parameter(alias, self._default(ours), desc)
        self._names.add(alias)

    def _default(self, name: str) -> Any:
        """The declared default of one of our parameters (an alias: its twin's)."""
        name = self._aliases.get(name, name)
        if name in self._extras:
            return self._extras[name].default
        return next(f.default for cls in self._groups.values() for f in _numeric_fields(cls)
                    if cls.key(f.name) == name)

    def _parameter(self, name: str, value: Any) -> Parameter:
        if name in self._doubles and isinstance(value, float):
            return Parameter(name, Parameter.Type.DOUBLE, value)
        if name in self._integers and isinstance(value, int) and not isinstance(value, bool):
            return Parameter(name, Parameter.Type.INTEGER, value)
        if name in self._arrays and isinstance(value, list) and all(
                isinstance(v, float) for v in value):
            return Parameter(name, Parameter.Type.DOUBLE_ARRAY, value)
        return Parameter(name, value=value)

    @property
    def specs(self) -> dict[str, Any]:
        """The numeric parameters' specs by ROS name."""
        return {k: v for cls in self._groups.values() for k, v in cls.specs().items()}

    def _validate(self, params: list[Any]) -> SetParametersResult:
        ours = {p.name: p.value for p in params if p.name in self._names}
        self._pending = None
        if not ours:
            return SetParametersResult(successful=True)
        try:
            self._pending = self._candidate(ours)
        except (ParameterError, TypeError, ValueError) as exc:
            reason = str(exc)
            for twin, given in self._twins.items():
                if reason.startswith(f"{twin}:"):  # the name the request gave
                    reason += f" (given as {given}, the same parameter)"
            return SetParametersResult(successful=False, reason=reason)
        return SetParametersResult(successful=True)

    def _candidate(self, ours: dict[str, Any]) -> tuple[dict[str, Any], SimpleNamespace | None]:
        """The values and settings after ``ours``; ParameterError says why they are refused."""
        candidate = {**self._values, **self._twinned(ours)}
        if self.settings is None:  # not loaded (a managed node before configure)
            try:
                self._build(self._values)
            except (ParameterError, TypeError, ValueError):
                return candidate, None  # never valid yet: configure will say what is wrong
            self._build(candidate)  # valid values must stay valid
            return candidate, None
        fixed = [n for n, v in ours.items() if n in self._extras
                 and self._extras[n].read_only and v != self._values[n]]
        if fixed:
            raise ParameterError(f"{fixed[0]} is read at start: restart the node to change it")
        return candidate, self._build(candidate)

    def _apply(self, params: list[Any]) -> None:
        if self._pending is None or not any(p.name in self._names for p in params):
            return
        self._values, settings = self._pending
        self._pending = None
        if settings is None:  # declared only: configure validates and uses them
            return
        self.settings = settings
        if self._on_apply:
            self._on_apply(self.settings)


def _overrides(node: Node) -> dict[str, Any]:
    """The parameter values given to ``node`` at start (params files, ``-p``, the
    ``parameter_overrides`` of its constructor): rclpy keeps them in ``_parameter_overrides``
    (rclpy 7, Jazzy), which has no public accessor."""
    found = getattr(node, "_parameter_overrides", None)
    return {n: p.value for n, p in found.items()} if isinstance(found, dict) else {}


def _given(node: Node, declared: Mapping[str, Any], default: Callable[[str], Any]
           ) -> list[str]:
    """The names of ``declared`` that were given at start (where rclpy would not say: those
    whose value is not their ``default``)."""
    if isinstance(getattr(node, "_parameter_overrides", None), dict):
        return [n for n in _overrides(node) if n in declared]
    return [n for n, v in declared.items() if v != default(n)]


#: robot_of's robots by the identity of their (frozen) groups: a controller reads its robot
#: at every sample, and RobotParams validates itself (and a default contact) when built.
_ROBOTS: dict[tuple[int, int, int], tuple[Any, Any, Any, RobotParams]] = {}
_ROBOTS_KEPT = 64  # robots kept (a node keeps one per accepted parameter change)


def robot_of(settings: SimpleNamespace) -> RobotParams:
    """The robot of a node's settings (the wheels' contact where it declares one: sim_plant);
    the same (frozen) object again for the same groups."""
    chassis, motor = settings.chassis, settings.motor
    contact = getattr(settings, "contact", None)
    key = (id(chassis), id(motor), id(contact))
    kept = _ROBOTS.get(key)
    if kept is not None and kept[0] is chassis and kept[1] is motor and kept[2] is contact:
        return kept[3]
    robot = (RobotParams(chassis, motor) if contact is None
             else RobotParams(chassis, motor, contact))
    if len(_ROBOTS) >= _ROBOTS_KEPT:
        _ROBOTS.clear()
    _ROBOTS[key] = (chassis, motor, contact, robot)  # held: the ids stay theirs
    return robot


def one_of(*choices: str) -> Callable[[str], str]:
    def check(value: str) -> str:
        if value not in choices:
            raise ParameterError(f"expected one of {', '.join(choices)}, got {value!r}")
        return value
    return check


def frame_prefix(value: str) -> str:
    """A ``tf_frame_prefix`` (the rules of ``base.names.frame_id_problem``), or
    ParameterError: the same check at start, from a params file and at run time."""
    problem = frame_id_problem(value, prefix=True)
    if problem:
        raise ParameterError(problem)
    return value


TF_FRAME_PREFIX = Extra("~", "prefix of the frames this node names, as diff_drive_controller's "
                        "tf_frame_prefix: '~' is the node's namespace (robot1/odom), '' none",
                        frame_prefix)


def tf_frame(node: Node, name: str) -> str:
    """``name`` with the node's ``tf_frame_prefix`` (``~``: its namespace) before it, so two
    robots in two namespaces never share a frame."""
    prefix = node.params.settings.tf_frame_prefix
    prefix = (node.get_namespace() if prefix == "~" else prefix).strip("/")
    return f"{prefix}/{name}" if prefix else name


class FrameNames:
    """:func:`tf_frame` of a node's frame parameters, worked out again only when its settings
    change (they are a new object after every accepted parameter change)."""

    def __init__(self, node: Node) -> None:
        self._node = node
        self._settings: SimpleNamespace | None = None
        self._names: dict[str, str] = {}

    def __call__(self, name: str) -> str:
        settings = self._node.params.settings
        if settings is not self._settings:
            self._settings, self._names = settings, {}
        frame = self._names.get(name)
        if frame is None:
            frame = self._names[name] = tf_frame(self._node, name)
        return frame


def optional_frame_name(value: str) -> str:
    """A frame id parameter that may be empty (the feature off), or ParameterError."""
    return value if value == "" else frame_name(value)


def frame_name(value: str) -> str:
    """A frame id parameter (``base.names.frame_id_problem``), or ParameterError."""
    problem = frame_id_problem(value)
    if problem:
        raise ParameterError(problem)
    return value
