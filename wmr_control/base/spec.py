"""Parameters with units, sources and bounds: :class:`Spec` and the ``param`` / ``positive`` /
``non_negative`` fields of a :class:`ParamGroup` dataclass, validated before they apply.

Parameters are addressed by dotted keys (``chassis.mass``, ``motor.gear_ratio``) that are also
the ROS parameter names; :func:`split_groups` sorts keys by group, :func:`nest` and
:func:`flatten` turn them into a params file's shape and back.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import reprlib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any, TypeVar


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


def numeric_fields(cls_or_obj: Any) -> tuple[dataclasses.Field, ...]:
    """The dataclass fields that carry a :class:`Spec` (numeric parameters)."""
    return _numeric_fields(cls_or_obj if isinstance(cls_or_obj, type) else type(cls_or_obj))


@functools.cache
def _numeric_fields(cls: type) -> tuple[dataclasses.Field, ...]:
    """Once per class (``dataclasses.fields`` was a fifth of validating a sweep's runs)."""
    return tuple(f for f in dataclasses.fields(cls) if "spec" in f.metadata)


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
        """A validated copy with ``overrides`` (dotted keys of this group) applied (none: this
        group itself, frozen and validated already)."""
        if not overrides:
            return self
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




def ratio(long: float, short: float, long_name: str, short_name: str) -> int:
    """``long / short`` as a whole number, or a ParameterError."""
    n = round(long / short)
    if n < 1 or abs(n * short - long) > 1e-9 * long:
        raise ParameterError(f"{long_name} ({long:g} s) must be a whole multiple of "
                             f"{short_name} ({short:g} s)")
    return n


def group_of(key: str) -> str:
    """The part of a key before its first dot (``motor`` for ``motor.dead_zone``)."""
    return key.split(".", 1)[0]


def split_groups(values: Mapping[str, Any], groups: Iterable[str],
                 ignored: Iterable[str] = ()) -> dict[str, dict[str, Any]]:
    """``values`` by group (every group in ``groups`` present, maybe empty); keys of an
    ``ignored`` group are left out, any other key is a ParameterError naming it."""
    out: dict[str, dict[str, Any]] = {g: {} for g in groups}
    skip = set(ignored)
    for key, value in values.items():
        head = group_of(key)
        if head in out:
            out[head][key] = value
        elif head not in skip:
            raise ParameterError(f"unknown parameter {short_repr(key)}")
    return out
