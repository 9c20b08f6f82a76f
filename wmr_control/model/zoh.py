"""The zero-order hold of the motors' linear part: matrix exponentials (scipy's ``expm``), kept
in a memo on disk so that a run of a robot seen before needs no scipy.

scipy's import is a quarter of a second (``scipy.linalg`` pulls in its array-API layer), more
than the rest of a plain ``wmr simulate``; the plant needs 48 exponentials of 8 x 8 matrices per
robot and step (``plant.compiled_plant``). The memo holds each set of them under the sha256 of
the matrices' bytes and of what else decides scipy's bits: scipy's and numpy's installs (numpy's
matrix product squares, through its BLAS) and this machine's processor (the BLAS picks its
kernels by it), so what it gives back is what scipy computes here for these very matrices. It
lives beside the package's compiled code (``wmr_control/__pycache__/zoh``, as numba's cache
does), used only where that folder is this user's and writable by nobody else (another user
could plant any physics there), each set sealed by a sha256 of its key and values (a damaged
file is computed again), at most ``MEMO_FILES`` sets, the least recently used going first;
where it cannot be used scipy computes every set. Nothing is written while a sweep's runs run
(:func:`unwritten`): a Monte Carlo over robot parameters meets a new robot every run.
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.util
import os
import platform
from collections.abc import Iterator

import numpy as np

MEMO_FILES = 256
_FOLDER = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                       "__pycache__", "zoh")
_writes = True  # False while a sweep's runs run (:func:`unwritten`)
_stamp: bytes | None = None


def _installs() -> bytes:
    """What decides scipy's bits besides the matrices, read without importing scipy: scipy's
    and numpy's installs (their version files and scipy's matrix functions, by size and time of
    change), this machine's processor (its model and flags) and OpenBLAS's own choice of kernel
    where one is forced (``OPENBLAS_CORETYPE``)."""
    global _stamp
    if _stamp is None:
        parts = []
        for package, files in (("scipy", ("version.py", os.path.join("linalg", "_matfuncs.py"))),
                               ("numpy", ("version.py",))):
            spec = importlib.util.find_spec(package)
            folder = os.path.dirname(spec.origin) if spec and spec.origin else ""
            for rel in files:
                try:
                    info = os.stat(os.path.join(folder, rel))
                    parts.append(f"{folder}/{rel}:{info.st_size}:{info.st_mtime_ns}")
                except OSError:
                    parts.append(f"{folder}/{rel}:missing")
        parts.append(_processor())
        parts.append(os.environ.get("OPENBLAS_CORETYPE", ""))
        _stamp = "\n".join(parts).encode()
    return _stamp


def _processor() -> str:
    """The processor's model and flags (Linux: ``/proc/cpuinfo``'s first ones), else what
    ``platform`` says."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            lines = [line for line in f.read(1 << 16).splitlines()
                     if line.startswith(("model name", "flags", "Features", "CPU part"))]
        if lines:
            return "\n".join(dict.fromkeys(lines))
    except OSError:
        pass
    return f"{platform.machine()} {platform.processor()}"


def _usable(folder: str) -> bool:
    """Whether ``folder`` is a real directory of this user's that nobody else may write to
    (made so where it is missing and its parent is writable)."""
    try:
        os.makedirs(folder, mode=0o755, exist_ok=True)
        info = os.lstat(folder)
    except OSError:
        return False
    return (os.path.isdir(folder) and not os.path.islink(folder)
            and info.st_uid == os.getuid() and not info.st_mode & 0o022)


@contextlib.contextmanager
def unwritten() -> Iterator[None]:
    """Within it, sets are read from the memo but new ones not written (a sweep's runs)."""
    global _writes
    before, _writes = _writes, False
    try:
        yield
    finally:
        _writes = before


def exponentials(matrices: np.ndarray, folder: str | None = None) -> np.ndarray:
    """``scipy.linalg.expm`` of each square matrix of ``matrices`` (k, n, n), float64, each
    computed alone as ``expm(matrices[j])``, from the memo where it holds this set."""
    matrices = np.ascontiguousarray(matrices, dtype=np.float64)
    folder = _FOLDER if folder is None else folder
    key = hashlib.sha256(repr(matrices.shape).encode() + b"\0" + _installs() + b"\0"
                         + matrices.tobytes()).digest()
    path = os.path.join(folder, f"{key.hex()}.bin")
    usable = _usable(folder)
    if usable:
        held = _read(path, key, matrices.shape)
        if held is not None:
            return held
    from scipy.linalg import expm

    out = np.empty_like(matrices)
    for j in range(len(matrices)):
        out[j] = expm(matrices[j])
    if usable and _writes:
        _store(folder, path, _sealed(key, out))
    return out


def _sealed(key: bytes, values: np.ndarray) -> bytes:
    """A set as its file holds it: the values' bytes (float64, native order), then the sha256
    of the key and those bytes (what is read back is checked whole: no header to trust)."""
    data = values.tobytes()
    return data + hashlib.sha256(key + data).digest()


def _read(path: str, key: bytes, shape: tuple[int, ...]) -> np.ndarray | None:
    """The set held at ``path`` (its file exactly the values and their seal), or None: none,
    cut short, damaged or another set's (then computed and written again)."""
    size = 8 * int(np.prod(shape))
    try:
        with open(path, "rb") as f:
            blob = f.read(size + 33)
    except OSError:
        return None
    data, seal = blob[:size], blob[size:]
    if len(blob) != size + 32 or hashlib.sha256(key + data).digest() != seal:
        return None
    try:
        os.utime(path)  # recently used: the last to go
    except OSError:
        pass
    return np.frombuffer(data, dtype=np.float64).reshape(shape).copy()


def _store(folder: str, path: str, blob: bytes) -> None:
    """Write ``blob`` to ``path`` whole or not at all (synced before it is renamed in); drop
    the least recently used sets beyond ``MEMO_FILES``; nothing where that fails (read-only,
    full, raced)."""
    try:
        staged = f"{path}.{os.getpid()}.tmp"
        with open(staged, "wb") as f:
            f.write(blob)
            f.flush()
            os.fsync(f.fileno())
        os.replace(staged, path)
        held = [e for e in os.scandir(folder) if e.name.endswith(".bin")]
        if len(held) > MEMO_FILES:
            held.sort(key=lambda e: e.stat().st_mtime_ns)
            for old in held[:len(held) - MEMO_FILES]:
                os.remove(old.path)
    except OSError:
        pass
