"""The compiled blocks: numba's ``njit`` for an explicit signature, cached on disk, loaded all at
once or each at its first call.

Each block of the loop (the plant's step, the FBL law, the PID, the paths' samples) is written
once, as a ``@kernel(signature)`` function; the Python classes the nodes use (``DynamicPlant``,
``fbl_law``, ``WheelSpeedPid``, ``Path.sample``) call those same functions, and
``sim.loop.run_closed_loop``'s compiled loop calls them too. No fast twin exists that could
drift.

:func:`load_blocks` imports numba and compiles every block defined so far for
its signature (numba's eager compilation) or loads its machine code from the cache, with stop
signals held (``base.stop.held_stops``: LLVM calls back into Python, and a
KeyboardInterrupt there was printed and dropped). The nodes call it as they are built (no load
at a first sample), the sweep pool's fork server before it forks, and the set-up
(``tools/venv.sh``, ``colcon build``) through :mod:`wmr_control.sim.warm`, so that a fresh
clone's first run finds a warm cache. A block called before that loads itself alone, with stops
held too (``wmr simulate`` loads the few blocks its run calls: a cached block's machine code
holds its callees'; compiling one loads each callee as numba types the call). After
:func:`load_blocks` a new ``@kernel`` compiles at once. With explicit signatures nothing
compiles later, at a call.

The cache: machine code is written next to the source (``__pycache__`` of each subpackage, an
editable install or a colcon install); where that directory is not writable numba falls back
to a per-user cache (``~/.cache/numba`` or ``NUMBA_CACHE_DIR``); where neither is (a
locked-down account), to a directory of this user's own under the system's temporary
directory. A damaged cache file (cut short by a full disk or a kill mid-write, or overwritten)
is removed and the block compiled again, with a warning naming it. ``NUMBA_DISABLE_JIT=1`` runs
the same functions as plain Python (slow; for debugging). Nothing here patches numba.

Ahead of time: the set-up also compiles every block of the package into one extension module
(:mod:`wmr_control.base.ahead`). Where it exists for the present sources, a block called from
Python runs its machine code from there, behind a check of its arguments, and a process that
calls blocks only from Python never imports numba (``wmr simulate``: numba's import and its
cache load were most of the command); :func:`load_blocks` then loads nothing. numba still
compiles what the module lacks (a block defined outside the package, a block that such a block
calls) as above.
"""

from __future__ import annotations

import functools
import importlib
import inspect
import math
import os
import stat
import sys
import tempfile
import threading
import warnings
from collections.abc import Callable
from typing import Any, TypeVar, cast

import numpy as np

from wmr_control.base.ahead import ahead_function, source_digest
from wmr_control.base.stop import held_stops

F = TypeVar("F", bound=Callable[..., Any])
PACKAGE_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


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


def _use_fallback_cache_dir(numba: Any) -> bool:
    """Point numba's cache at :func:`_fallback_cache_dir` (through its documented
    ``NUMBA_CACHE_DIR`` and ``reload_config``) unless the user chose a directory already."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return False
    os.environ["NUMBA_CACHE_DIR"] = _fallback_cache_dir()
    numba.core.config.reload_config()
    return True


def cache_files(numba: Any, fn: Callable[..., Any]) -> list[str]:
    """The cache files of ``fn`` (its index and machine code, every signature) where numba
    keeps them: ``<module>.<qualname>-<line>.py<ver>*.nbi``/``.nbc``."""
    from numba.core.caching import FunctionCache

    try:
        folder = FunctionCache(fn).cache_path
    except RuntimeError:  # no locator
        return []
    module = os.path.splitext(os.path.basename(inspect.getfile(fn)))[0]
    prefix = f"{module}.{fn.__qualname__}-"
    version = f".py{sys.version_info[0]}{sys.version_info[1]}"
    try:
        names = os.listdir(folder)
    except OSError:
        return []
    return sorted(os.path.join(folder, n) for n in names if n.startswith(prefix)
                  and version in n and n.endswith((".nbi", ".nbc")))


def compile_kernel(fn: Callable[..., Any], signature: str, inline: bool = False) -> Any:
    """numba's dispatcher of ``fn``, compiled for ``signature`` or loaded from its cache
    (``inline``: a callee whose body compiled blocks take in, numba's ``inline="always"``).

    A cache file that cannot be loaded (numba forgives only a missing one: a truncated file
    raised an UnpicklingError at every later run) is removed and ``fn`` compiled again, with a
    warning; an error that compiling afresh gives too is the compiler's, and is raised."""
    import numba

    def njit() -> Any:
        return numba.njit(signature, cache=True, inline="always" if inline else "never")(fn)

    try:
        return njit()
    except RuntimeError as exc:  # "cannot cache function ...: no locator available"
        if "no locator" not in str(exc) or not _use_fallback_cache_dir(numba):
            raise
        return njit()
    except Exception as exc:  # noqa: BLE001 - unpickling garbage can raise anything
        files = cache_files(numba, fn)
        if not files:
            raise
        damaged = [f for f in files if f.endswith(".nbc")] or files
        for f in files:
            os.remove(f)
        dispatcher = njit()  # raises the compiler's own error, if that is what it was
        warnings.warn(f"wmr_control: damaged numba cache file {' '.join(damaged)} "
                      f"({type(exc).__name__}): compiled again", stacklevel=2)
        return dispatcher


class Block:
    """A kernel before it is loaded: its function and signature. Called before :func:`load_blocks`,
    it runs from the ahead-of-time module where that holds it, else loads itself alone (numba);
    asked for a dispatcher's attribute (numba typing a call to it), it loads itself into numba.
    After :func:`load_blocks` on numba every module of the package holds the dispatcher in its
    place; on the ahead-of-time module the Block stays."""

    def __init__(self, fn: Callable[..., Any], signature: str, inline: bool) -> None:
        functools.update_wrapper(self, fn)
        self.fn = fn
        self.signature = signature
        self.inline = inline
        self.dispatcher: Any = None
        self._run: Callable[..., Any] | None = None

    def __call__(self, *args: Any) -> Any:
        run = self._run
        if run is None:
            run = self._resolve()
        return run(*args)

    def __getattr__(self, name: str) -> Any:  # signatures, _numba_type_, ...
        if name in ("fn", "signature", "inline", "dispatcher", "_run") or name.startswith("__"):
            raise AttributeError(name)
        if name == "py_func":  # the Python function: no need to load numba for it
            return self.fn
        return getattr(self._loaded(), name)

    def __reduce__(self) -> tuple[Callable[[str, str], Any], tuple[str, str]]:
        """Pickled by name, as numba's dispatcher is (a sweep's task may carry one)."""
        return _named, (self.fn.__module__, self.fn.__qualname__)

    def _resolve(self) -> Callable[..., Any]:
        """What a call from Python runs: the ahead-of-time function (behind its argument check)
        or numba's dispatcher."""
        run = self.dispatcher or ahead_function(self.fn, self.signature)
        if run is None:
            run = self._loaded()
        self._run = run
        return run

    def _loaded(self) -> Any:
        if self.dispatcher is None:
            with _lock:  # another thread's load: wait for it
                if self.dispatcher is None and _loading:  # a callee of the block being
                    _compile(self)  # compiled (numba asks for its type): now
                elif self.dispatcher is None:
                    with held_stops():
                        _check_cache()
                        _compile(self)
        return self.dispatcher


def _named(module: str, qualname: str) -> Any:
    """The block ``qualname`` of ``module``, as that module holds it now."""
    found: Any = importlib.import_module(module)
    for part in qualname.split("."):
        found = getattr(found, part)
    return found


_pending: list[Block] = []
_loaded = False
_loading = False
_lock = threading.RLock()


def _rebind(block: Block) -> None:
    """The dispatcher in place of ``block`` wherever the package (or the block's own module)
    holds it, so that the blocks compiled after it find it as numba needs them to."""
    for name, module in list(sys.modules.items()):
        if module is None or not (name == "wmr_control" or name.startswith("wmr_control.")
                                  or name == block.fn.__module__):
            continue
        for attr, value in list(vars(module).items()):
            if value is block:
                setattr(module, attr, block.dispatcher)


def _compile(block: Block) -> None:
    """Load ``block`` (a cached block: its machine code alone, not its callees'; compiling it
    loads each callee as numba types the call), as the one step with the loading flag set."""
    global _loading
    outer = _loading
    _loading = True
    try:
        block.dispatcher = compile_kernel(block.fn, block.signature, block.inline)
    finally:
        _loading = outer
    block._run = block.dispatcher
    _rebind(block)
    if block in _pending:
        _pending.remove(block)


_cache_checked = False


def _check_cache() -> None:
    """:func:`_drop_stale_cache` once per process, before the first block loads."""
    global _cache_checked
    if not _cache_checked:
        _drop_stale_cache(PACKAGE_ROOT)
        _cache_checked = True


def load_blocks() -> None:
    """Make every block defined so far ready to run, with stops held, in the order they were
    defined (a block's callees first): from the ahead-of-time module where it holds them all
    (numba not imported), else compiled by numba or loaded from its cache."""
    global _loaded, _loading
    with _lock:
        if _loaded and not _pending:
            return
        ahead = [ahead_function(b.fn, b.signature) for b in _pending]
        if ahead and all(ahead):
            for block, run in zip(_pending, ahead, strict=True):
                block._run = run
            _pending.clear()  # numba may still load any of them, if asked for its type
            _loaded = True
            return
        with held_stops():
            _loading = True
            try:
                _check_cache()
                while _pending:
                    _compile(_pending[0])
            finally:
                _loading = False
            _loaded = True


def ensure_loaded(*blocks: Any) -> None:
    """Load these blocks now if they are not yet (a run loads what it calls before its clock
    starts, so that its wall time is the run's)."""
    for block in blocks:
        if isinstance(block, Block) and block._run is None:
            block._resolve()


def kernel(signature: str, inline: bool = False) -> Callable[[F], F]:
    """``fn`` compiled (nopython, cached on disk) for ``signature``, its argument types in
    numba's notation (``"(f8, f8[::1], i8, b1)"``: float64, a C-contiguous float64 vector,
    int64, boolean); callable from Python and from other kernels once loaded
    (:func:`load_blocks`). ``inline``: the kernels that call it take in its body (a small
    helper called in an inner loop with arrays: no call, no reference counting per call)."""
    def decorate(fn: F) -> F:
        with _lock:
            if not _loaded:
                block = Block(fn, signature, inline)
                _pending.append(block)
                return cast(F, block)
            if ahead_function(fn, signature) is not None:  # defined after the load step
                return cast(F, Block(fn, signature, inline))
            with held_stops():
                return cast(F, compile_kernel(fn, signature, inline))
    return decorate


def _drop_stale_cache(root: str) -> None:
    """numba checks a cached function against its own file only: a block inlined from another
    module (the compiled loop calls ``fbl_kernel``) kept its old machine code after that module
    changed, so the batch loop and the nodes ran two versions of the law; and a constant a
    block reads from a module with no block of its own (a flag, a limit) is frozen into
    it too. The package's cache is dropped whenever any module a block can read changed
    (``ahead.source_digest``: a stamp of it in ``__pycache__``); where that directory is not
    writable, nothing is done."""
    stamp = os.path.join(root, "__pycache__", "wmr_kernels.digest")
    try:
        digest = source_digest(root)
    except OSError:  # a source that cannot be read: whatever is cached may be stale
        digest = ""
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
        fresh = f"{stamp}.{os.getpid()}"  # whole or not at all: another process may read it
        with open(fresh, "w", encoding="ascii") as f:
            f.write(digest + "\n")
        os.replace(fresh, stamp)
    except OSError:
        pass  # a read-only install: its files do not change either


# CPython's own math where numba's differs in the last bit or is missing, so that the compiled
# blocks give the numbers the pure-Python ones gave (bit for bit).

_SPLIT = 134217729.0  # 2**27 + 1: Veltkamp's split of a double into two 26-bit halves
_DBL_MIN = 2.2250738585072014e-308


@kernel("(f8, f8)")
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


@kernel("(f8, f8)")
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


@kernel("(f8, f8)")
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


