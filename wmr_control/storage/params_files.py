"""ROS params files, read as rcl reads them: YAML typed as rcl types scalars (``1e-6`` a float,
``1:30`` a string), sections per node name, refused aliases and depth, bounded size; the robot
loaded from one; ``KEY=VALUE`` assignments typed the same way."""

from __future__ import annotations

import math
import os
import re
import stat
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import yaml

from wmr_control.base.names import SECTION_TOKEN
from wmr_control.base.spec import ParameterError, flatten, nest, short_repr
from wmr_control.model.robot import RobotParams

MAX_PARAMS_FILE_BYTES = 1 << 20  # a params file is text of a few kB; 1 MiB is plenty
MAX_YAML_DEPTH = 64  # nesting of mappings and sequences (ROS params files use a few levels)


INT64 = 2 ** 63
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
                SECTION_TOKEN.match(t) for t in key.strip("/").split("/")):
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
