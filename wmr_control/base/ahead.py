"""The blocks compiled ahead of time: the extension module ``wmr_control/_blocks_<digest>`` that
the set-up builds (:mod:`wmr_control.sim.warm`, numba's ``pycc``), found here without importing
numba, and each of its entry points behind a check of its arguments that accepts and refuses
what numba's dispatcher does (the entry points themselves check nothing: a list, an int64 or a
strided array would be read as float64 memory). :mod:`wmr_control.base.jit` runs a block from
here where the module holds it.

The module's name carries the digest of every module a block can read anything from: by the
layer rule (``test/test_layers.py``) a block's module imports only from its own subpackage and
those below it, so the package's ``__init__`` and every module of :data:`CORE_LAYERS` (numba
freezes the globals a block reads, a flag or a constant, into its machine code).
So it is used only for the very sources it was built from: an edit there, a checkout, and
numba's JIT runs again until the set-up builds it anew. ``WMR_CONTROL_AOT=0`` (or
``NUMBA_DISABLE_JIT=1``) leaves it unused.
"""

from __future__ import annotations

import hashlib
import importlib.machinery
import importlib.util
import os
import re
import sys
import threading
import warnings
from collections.abc import Callable
from typing import Any

import numpy as np

PACKAGE_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
AHEAD_PREFIX = "_blocks_"
AHEAD_ENV = "WMR_CONTROL_AOT"  # "0": numba's JIT even where the module exists
#: the subpackages a module that defines blocks may import from (``sim`` and those below it)
CORE_LAYERS = ("base", "model", "paths", "control", "storage", "analysis", "sim")
BLOCK_LINE = re.compile(rb"^@kernel\(", re.MULTILINE)  # a line that starts a block's decorator
_digest: str | None = None
_ahead: Any = None
_ahead_looked = False
_lock = threading.Lock()


_MODULE_FILE = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\.py")  # a file Python imports as a module


def _regular(path: str) -> bool:
    """A regular file, not a link (an editor's lock file ``.#plant.py`` is a dangling one)."""
    return os.path.isfile(path) and not os.path.islink(path)


def source_digest(root: str) -> str:
    """sha256 of the modules of the package at ``root`` that blocks can read: its
    ``__init__.py`` and every module file under :data:`CORE_LAYERS` (a regular file named as
    a module: no editor's ``.#x.py`` nor a link; ``__pycache__`` left out),
    in the order of their paths relative to ``root``, each as the path, a NUL and the text
    (``tools/venv_setup.sh`` computes the same in bash)."""
    found = []
    if os.path.isfile(os.path.join(root, "__init__.py")):
        found.append("__init__.py")
    for layer in CORE_LAYERS:
        for folder, dirs, files in os.walk(os.path.join(root, layer)):
            dirs[:] = [d for d in dirs if d != "__pycache__"]
            found += [os.path.relpath(os.path.join(folder, name), root) for name in files
                      if _MODULE_FILE.fullmatch(name)
                      and _regular(os.path.join(folder, name))]
    digest = hashlib.sha256()
    for rel in sorted(found):
        with open(os.path.join(root, rel), "rb") as source:
            digest.update(rel.encode() + b"\0" + source.read())
    return digest.hexdigest()


def package_digest() -> str:
    """:func:`source_digest` of the package, once per process."""
    global _digest
    if _digest is None:
        _digest = source_digest(PACKAGE_ROOT)
    return _digest


def ahead_module_name(digest: str) -> str:
    """The ahead-of-time module built from the sources of this digest."""
    return f"{AHEAD_PREFIX}{digest[:16]}"


def entry_name(fn: Callable[..., Any]) -> str | None:
    """The name of ``fn``'s entry point in the ahead-of-time module (a block of the package's
    own; None for any other)."""
    module = fn.__module__
    if not module.startswith("wmr_control.") or "<" in fn.__qualname__:
        return None
    return (module[len("wmr_control."):] + "." + fn.__qualname__).replace(".", "__")


def ahead_module() -> Any:
    """The ahead-of-time module built from the package's present sources, or None (none built
    for them, ``WMR_CONTROL_AOT=0``, ``NUMBA_DISABLE_JIT=1``); looked for once per process."""
    global _ahead, _ahead_looked
    if not _ahead_looked:
        with _lock:  # a second thread's first call waits for the first one's look
            if not _ahead_looked:
                if os.environ.get(AHEAD_ENV, "1") != "0" and os.environ.get(
                        "NUMBA_DISABLE_JIT", "0") in ("", "0"):
                    try:
                        name = ahead_module_name(package_digest())
                    except OSError:  # a source that cannot be read: no module is its own
                        name = None
                    _ahead = _load(PACKAGE_ROOT, name) if name else None
                _ahead_looked = True
    return _ahead


def _load(folder: str, name: str) -> Any:
    """The extension module ``name`` from ``folder`` itself, or None: not through the import
    system, which finds a ``wmr_control.<name>`` elsewhere too (an installed copy of the
    package found the venv's editable one)."""
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        path = os.path.join(folder, name + suffix)
        if os.path.isfile(path):
            if not _whole(path):  # dlopen of a file cut short dies of SIGBUS: not tried
                warnings.warn(f"wmr_control: {path} is damaged (cut short): numba's JIT runs "
                              "the blocks (the set-up builds the module again once it is "
                              "removed)", stacklevel=2)
                return None
            spec = importlib.util.spec_from_file_location(f"wmr_control.{name}", path)
            if spec is None or spec.loader is None:
                return None
            try:  # the library is loaded (dlopen) in module_from_spec already
                module = importlib.util.module_from_spec(spec)
                spec.loader.exec_module(module)
            except (ImportError, OSError) as exc:  # damaged, or for another interpreter
                warnings.warn(f"wmr_control: {path} cannot be loaded ({exc}): numba's JIT "
                              "runs the blocks (the set-up builds the module again once it "
                              "is removed)", stacklevel=2)
                return None
            sys.modules[spec.name] = module
            return module
    return None


def _whole(path: str) -> bool:
    """Whether an ELF file (64-bit, little-endian: what the set-up builds here) is as long as
    its own header says (its section headers come last); other formats are not checked."""
    try:
        with open(path, "rb") as f:
            head = f.read(64)
            size = os.fstat(f.fileno()).st_size
    except OSError:
        return False
    if head[:4] != b"\x7fELF":
        return _foreign(head)
    if len(head) < 64 or head[4] != 2 or head[5] != 1:
        return False
    shoff = int.from_bytes(head[0x28:0x30], "little")
    shentsize = int.from_bytes(head[0x3A:0x3C], "little")
    shnum = int.from_bytes(head[0x3C:0x3E], "little")
    return shoff + shentsize * shnum <= size


def _foreign(head: bytes) -> bool:
    """Another platform's extension (Mach-O, PE): left to the loader."""
    return head[:4] in (b"\xcf\xfa\xed\xfe", b"\xce\xfa\xed\xfe", b"\xca\xfe\xba\xbe") or (
        head[:2] == b"MZ")


def ahead_function(fn: Callable[..., Any], signature: str) -> Callable[..., Any] | None:
    """``fn``'s machine code from the ahead-of-time module behind a check of its arguments, or
    None where there is none."""
    name = entry_name(fn)
    module = ahead_module() if name is not None else None
    entry = getattr(module, name, None) if module is not None and name else None
    spec = argument_types(signature) if entry is not None else None
    if entry is None or spec is None:
        return None
    return _checked(entry, spec, fn.__qualname__)


_SCALAR = re.compile(r"(f8|i8|b1)")
_ARRAY = re.compile(r"(f8|i8)\[((?:\s*:\s*,)*)\s*(:|::1)\s*\]")
_DTYPES = {"f8": np.dtype(np.float64), "i8": np.dtype(np.int64)}
_REAL = (bool, int, float, np.bool_, np.integer, np.floating)
_NOT_REAL = (np.timedelta64, np.longdouble)  # numpy's, but numba takes neither for a number
_PLAIN = frozenset({float, int, bool, np.float64, np.int64, np.bool_})  # the fast check's


def argument_types(signature: str) -> list[tuple[str, int, bool]] | None:
    """The arguments of a signature in the notation the blocks use, each (type, dimensions,
    C-contiguous): ``"(f8[:, ::1], i8)"`` -> ``[("f8", 2, True), ("i8", 0, False)]``; None for
    any other notation (such a block runs on numba only)."""
    text = signature.strip()
    if not (text.startswith("(") and text.endswith(")")):
        return None
    parts, depth, start = [], 0, 1
    for i, c in enumerate(text[1:-1], 1):
        depth += (c == "[") - (c == "]")
        if c == "," and depth == 0:
            parts.append(text[start:i])
            start = i + 1
    last = text[start:-1]
    if last.strip():
        parts.append(last)
    found = []
    for part in (p.strip() for p in parts):
        if _SCALAR.fullmatch(part):
            found.append((part, 0, False))
        elif (m := _ARRAY.fullmatch(part)) is not None:
            found.append((m.group(1), m.group(2).count(":") + 1, m.group(3) == "::1"))
        else:
            return None
    return found


def _checked(entry: Callable[..., Any], spec: list[tuple[str, int, bool]],
             name: str) -> Callable[..., Any]:
    """``entry`` behind the checks numba's dispatcher makes of its arguments: a number (or bool)
    for a scalar, an aligned writable array of the dtype, dimensions and contiguity for an
    array; anything else a TypeError (the entry itself would read it as whatever it is). The
    check is one expression written for the signature (as ``dataclasses`` writes its methods):
    a loop over checks cost four times the call."""
    names = [f"a{j}" for j in range(len(spec))]
    tests = []
    for a, (t, ndim, contiguous) in zip(names, spec, strict=True):
        if ndim == 0:
            tests.append(f"type({a}) in PLAIN")
            continue
        layout = f" and {a}.flags.c_contiguous" if contiguous else ""
        tests.append(f"(type({a}) is ndarray and ({a}.dtype is {t.upper()} or {a}.dtype == "
                     f"{t.upper()}) and {a}.ndim == {ndim} and {a}.flags.writeable and "
                     f"{a}.flags.aligned{layout})")
    arguments = ", ".join(names)
    source = (f"def run({arguments}):\n"
              f"    if {' and '.join(tests) or 'True'}:\n"
              f"        return entry({arguments})\n"
              f"    return checked(entry, name, ({arguments}{',' if names else ''}), spec)\n")
    scope = {"PLAIN": _PLAIN, "ndarray": np.ndarray, "F8": _DTYPES["f8"], "I8": _DTYPES["i8"],
             "entry": entry, "checked": _check_slowly, "name": name, "spec": spec}
    exec(source, scope)  # noqa: S102 - text built above from the parsed signature only
    run = scope["run"]
    run.__qualname__ = run.__name__ = name
    return run


def _check_slowly(entry: Callable[..., Any], name: str, args: tuple[Any, ...],
                  spec: list[tuple[str, int, bool]]) -> Any:
    """The arguments failed the fast check, which takes Python's and numpy's own float, int and
    bool and exact ndarrays only: any other real number numba takes (numpy's other integer and
    float kinds) or an ndarray subclass passes here; anything else is a TypeError, as numba's
    dispatcher raises (its words differ)."""
    for a, (t, ndim, contiguous) in zip(args, spec, strict=True):
        if ndim == 0:
            ok = isinstance(a, _REAL) and not isinstance(a, _NOT_REAL)
        else:
            ok = (isinstance(a, np.ndarray) and a.dtype == _DTYPES[t] and a.ndim == ndim
                  and (a.flags.c_contiguous or not contiguous) and a.flags.writeable
                  and a.flags.aligned)
        if not ok:
            raise TypeError(f"No matching definition for argument type(s) of {name}: "
                            f"{', '.join(_described(x) for x in args)}")
    return entry(*args)


_NAMES = {bool: "bool", int: "int64", float: "float64", complex: "complex128", str:
          "unicode_type", type(None): "none"}


def _described(a: Any) -> str:
    """``a``'s type, named as numba names it where it is a common one."""
    if isinstance(a, np.ndarray):
        layout = "C" if a.flags.c_contiguous else "F" if a.flags.f_contiguous else "A"
        ro = "" if a.flags.writeable else "readonly "
        return f"{ro}array({a.dtype}, {a.ndim}d, {layout})"
    if isinstance(a, np.generic):
        return str(a.dtype)
    return _NAMES.get(type(a), type(a).__name__)
