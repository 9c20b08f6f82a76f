"""The one decorator of the compiled blocks: numba's ``njit`` with its on-disk cache.

Each block of the loop (the plant's step, the FBL law, the PID, the paths' samples) is written
once, as a ``@kernel`` function; the Python classes the nodes use (``DynamicPlant``,
``fbl_law``, ``WheelSpeedPid``, ``Path.sample``) call those same functions, and
``loop.run_closed_loop``'s compiled loop calls them too. No fast twin exists that could drift.

The cache: machine code is written next to the source (``wmr_control/__pycache__``, an editable
install or a colcon install) and loaded by later processes (a few ms per function instead of the
first compile). Where that directory is not writable numba falls back to a per-user cache
(``~/.cache/numba`` or ``NUMBA_CACHE_DIR``); where neither is (a locked-down account), to a
directory of its own under the system's temporary directory. ``NUMBA_DISABLE_JIT=1`` runs the
same functions as plain Python (slow; for debugging). numba itself is imported at the first
call of any kernel (:class:`_Pending`): a process that runs no block does not pay for it.
"""

from __future__ import annotations

import functools
import math
import os
import stat
import sys
import tempfile
import threading
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numpy as np

from wmr_control.base.stop import held_stops

F = TypeVar("F", bound=Callable[..., Any])


def _fallback_cache_dir() -> str:
    """A cache directory of this user's own under the temporary directory: the usual one if it
    is a real directory owned by this user and closed to others (numba unpickles what it
    finds there: a directory another user planted would run their code in this process),
    else a fresh private one."""
    path = os.path.join(tempfile.gettempdir(), f"wmr_control-numba-{os.getuid()}")
    try:
        os.mkdir(path, 0o700)
    except FileExistsError:
        pass
    except OSError:
        return tempfile.mkdtemp(prefix="wmr_control-numba-")
    info = os.lstat(path)
    if (not stat.S_ISDIR(info.st_mode) or info.st_uid != os.getuid()
            or info.st_mode & 0o077):
        return tempfile.mkdtemp(prefix="wmr_control-numba-")
    return path


_cache_hardened = False


def _harden_cache(numba: Any) -> None:
    """A damaged cache file (cut short by a full disk or a kill mid-write, or overwritten) is
    a cache miss, with a warning naming it: the function is compiled again and the file
    rewritten. numba itself only forgives a missing file (OSError): a truncated one raised
    an UnpicklingError at every later run."""
    global _cache_hardened
    if _cache_hardened:
        return
    import warnings

    from numba.core import caching

    load_data = caching.IndexDataCacheFile._load_data

    def tolerant_load_data(self: Any, name: str) -> Any:
        try:
            return load_data(self, name)
        except OSError:
            raise
        except Exception as exc:  # noqa: BLE001 - unpickling garbage can raise anything
            warnings.warn(f"wmr_control: damaged numba cache file {self._data_path(name)} "
                          f"({type(exc).__name__}): compiling again", stacklevel=2)
            raise OSError(str(exc)) from exc  # what IndexDataCacheFile.load treats as a miss

    caching.IndexDataCacheFile._load_data = tolerant_load_data
    from numba.core import dispatcher

    compile_for_args = dispatcher.Dispatcher._compile_for_args

    def compile_uninterrupted(self: Any, *args: Any, **kws: Any) -> Any:
        with _stops_deferred():
            return compile_for_args(self, *args, **kws)

    dispatcher.Dispatcher._compile_for_args = compile_uninterrupted
    _cache_hardened = True


_stops_deferred = held_stops  # a compile (or cache load) with a stop signal held until it ends


def compile_kernel(fn: Callable[..., Any]) -> Any:
    """numba's dispatcher of ``fn`` (nopython, cached on disk; compiled at its first call)."""
    import numba

    _harden_cache(numba)

    try:
        return numba.njit(cache=True)(fn)
    except RuntimeError as exc:  # "cannot cache function ...: no locator available"
        if "no locator" not in str(exc) or numba.config.CACHE_DIR:
            raise
        numba.config.CACHE_DIR = _fallback_cache_dir()
        return numba.njit(cache=True)(fn)


class _Pending:
    """A kernel before numba is imported. The first call of any kernel (or a look at a
    dispatcher's attribute) imports numba and makes every kernel a dispatcher, bound in place
    of this object wherever the package holds it, so that kernels find each other as numba
    needs them to; a process that runs no block (``wmr --help``, a refused input) never
    imports numba (0.2 s)."""

    def __init__(self, fn: Callable[..., Any]) -> None:
        functools.update_wrapper(self, fn)
        self.fn = fn
        self.dispatcher: Any = None

    def __call__(self, *args: Any) -> Any:
        return _dispatcher(self)(*args)

    def __getattr__(self, name: str) -> Any:  # py_func, signatures, ...
        if name in ("fn", "dispatcher") or name.startswith("__"):
            raise AttributeError(name)
        return getattr(_dispatcher(self), name)


_pending: list[_Pending] = []
_compiled = False
_lock = threading.Lock()


def _dispatcher(k: _Pending) -> Any:
    if k.dispatcher is None:
        _compile_all()
    return k.dispatcher


def _package_digest(root: str) -> str:
    """A digest of every module of the package that defines a kernel (their text)."""
    import hashlib

    digest = hashlib.sha256()
    for folder, dirs, files in os.walk(root):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        for name in sorted(f for f in files if f.endswith(".py")):
            with open(os.path.join(folder, name), "rb") as source:
                text = source.read()
            if b"@kernel" in text:
                digest.update(name.encode() + b"\0" + text)
    return digest.hexdigest()


def _drop_stale_cache(root: str) -> None:
    """numba checks a cached function against its own file only: a block inlined from another
    module (the compiled loop calls ``fbl_kernel``) kept its old machine code after that module
    changed, so the batch loop and the nodes ran two versions of the law. The package's cache
    is dropped whenever the text of any module with a kernel changed (a stamp of their digest
    in ``__pycache__``); where that directory is not writable, nothing is done."""
    stamp = os.path.join(root, "__pycache__", "wmr_kernels.digest")
    digest = _package_digest(root)
    try:
        with open(stamp, encoding="ascii") as f:
            if f.read().strip() == digest:
                return
    except OSError:
        pass
    try:
        for folder, _, files in os.walk(root):
            if os.path.basename(folder) == "__pycache__":
                for name in files:
                    if name.endswith((".nbi", ".nbc")):
                        os.remove(os.path.join(folder, name))
        os.makedirs(os.path.dirname(stamp), exist_ok=True)
        with open(stamp, "w", encoding="ascii") as f:
            f.write(digest + "\n")
    except OSError:
        pass  # a read-only install: its files do not change either


def _compile_all() -> None:
    """Every pending kernel a dispatcher, rebound in the package's modules."""
    global _compiled
    with _lock:
        if _compiled:
            return
        _drop_stale_cache(os.path.dirname(os.path.abspath(__file__)))
        for k in _pending:
            k.dispatcher = compile_kernel(k.fn)
        for name, module in list(sys.modules.items()):
            if module is None or not (name == "wmr_control" or name.startswith("wmr_control.")):
                continue
            for attr, value in list(vars(module).items()):
                if isinstance(value, _Pending):
                    setattr(module, attr, value.dispatcher)
        _pending.clear()
        _compiled = True


def kernel(fn: F) -> F:
    """``fn`` compiled (nopython, cached on disk), callable from Python and from other kernels;
    numba is imported at the first call of any kernel."""
    with _lock:
        if not _compiled:
            pending = _Pending(fn)
            _pending.append(pending)
            return cast(F, pending)
    return cast(F, compile_kernel(fn))


# CPython's own math where numba's differs in the last bit or is missing, so that the compiled
# blocks give the numbers the pure-Python ones gave (bit for bit).

_SPLIT = 134217729.0  # 2**27 + 1: Veltkamp's split of a double into two 26-bit halves
_DBL_MIN = 2.2250738585072014e-308


@kernel
def _product_error(a: float, b: float) -> float:
    """``a b - fl(a b)`` exactly (Dekker; what CPython's fma gives)."""
    p = a * b
    c = _SPLIT * a
    a_hi = c - (c - a)
    a_lo = a - a_hi
    c = _SPLIT * b
    b_hi = c - (c - b)
    b_lo = b - b_hi
    return ((a_hi * b_hi - p) + a_hi * b_lo + a_lo * b_hi) + a_lo * b_lo


@kernel
def hypot(x: float, y: float) -> float:
    """``math.hypot`` as CPython computes it (its vector_norm: lossless scaling by a power of
    two, exact squares, compensated sums and a differential correction; libm's hypot, which
    numba calls, differs in the last bit now and then)."""
    ax, ay = abs(x), abs(y)
    top = 0.0
    if ax > top:
        top = ax
    if ay > top:
        top = ay
    if math.isinf(top):
        return top
    if math.isnan(x) or math.isnan(y):
        return math.nan
    if top == 0.0:
        return top
    factor = 1.0
    _, e = math.frexp(top)
    if e < -1023:  # subnormal: ldexp(1.0, -e) would overflow
        ax, ay, top, factor = ax / _DBL_MIN, ay / _DBL_MIN, top / _DBL_MIN, _DBL_MIN
        _, e = math.frexp(top)
    scale = math.ldexp(1.0, -e)
    csum, frac1, frac2 = 1.0, 0.0, 0.0
    for v in (ax * scale, ay * scale):
        hi = v * v
        lo = _product_error(v, v)
        s = csum + hi
        frac2 += (csum - s) + hi
        csum = s
        frac1 += lo
    h = math.sqrt(csum - 1.0 + (frac1 + frac2))
    hi = -h * h
    lo = _product_error(-h, h)
    s = csum + hi
    frac2 += (csum - s) + hi
    csum = s
    frac1 += lo
    v = csum - 1.0 + (frac1 + frac2)
    h += v / (2.0 * h)
    return factor * (h / scale)


@kernel
def remainder(x: float, y: float) -> float:
    """IEEE 754 remainder of ``x / y`` as CPython's ``math.remainder`` computes it (exact), but
    NaN instead of an exception for an infinite ``x`` (a non-finite state is caught as such)."""
    if math.isfinite(x) and math.isfinite(y):
        if y == 0.0:
            return math.nan
        absx, absy = abs(x), abs(y)
        m = np.fmod(absx, absy)  # exact (numba has no math.fmod)
        c = absy - m
        if m < c:
            r = m
        elif m > c:
            r = -c
        else:  # half-way
            r = m - 2.0 * np.fmod(0.5 * (absx - m), absy)
        return math.copysign(1.0, x) * r
    if math.isnan(x):
        return x
    if math.isnan(y):
        return y
    if math.isinf(x):
        return math.nan
    return x


