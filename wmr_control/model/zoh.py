"""The zero-order hold of the motors' linear part: matrix exponentials (scipy's ``expm``), kept
in a memo on disk so that a run of a robot seen before needs no scipy.

scipy's import is a quarter of a second (``scipy.linalg`` pulls in its array-API layer), more
than the rest of a plain ``wmr simulate``; the plant needs 48 exponentials of 8 x 8 matrices per
robot and step (``plant.compiled_plant``). The memo holds each set of them under the sha256 of
the matrices' bytes and of scipy's install, so what it gives back is what scipy computed for
these very matrices: bit for bit the same numbers. It lives beside the package's compiled code
(``wmr_control/__pycache__/zoh``, as numba's cache does), at most ``MEMO_FILES`` sets (the
oldest go first: a sweep over motor parameters sees a new robot every run); where that folder is
not writable there is no memo and scipy computes every set. A sweep's workers read it but do not
write (:func:`read_only`): a Monte Carlo over robot parameters meets a new robot every run.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os

import numpy as np

MEMO_FILES = 256
_writes = True  # False in a sweep's workers (:func:`read_only`)
_FOLDER = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))),
                       "__pycache__", "zoh")
_scipy_stamp: bytes | None = None


def _scipy_install() -> bytes:
    """What identifies scipy's install without importing it: its version file and its matrix
    functions' module, by size and modification time (a new scipy: a new key)."""
    global _scipy_stamp
    if _scipy_stamp is None:
        spec = importlib.util.find_spec("scipy")
        folder = os.path.dirname(spec.origin) if spec and spec.origin else ""
        parts = []
        for rel in ("version.py", os.path.join("linalg", "_matfuncs.py")):
            try:
                info = os.stat(os.path.join(folder, rel))
                parts.append(f"{folder}/{rel}:{info.st_size}:{info.st_mtime_ns}")
            except OSError:
                parts.append(f"{folder}/{rel}:missing")
        _scipy_stamp = "\n".join(parts).encode()
    return _scipy_stamp


def exponentials(matrices: np.ndarray, folder: str | None = None) -> np.ndarray:
    """``scipy.linalg.expm`` of each square matrix of ``matrices`` (k, n, n), float64, each
    computed alone as ``expm(matrices[j])``, from the memo where it holds this set."""
    matrices = np.ascontiguousarray(matrices, dtype=np.float64)
    folder = _FOLDER if folder is None else folder
    key = hashlib.sha256(repr(matrices.shape).encode() + b"\0" + _scipy_install() + b"\0"
                         + matrices.tobytes()).hexdigest()
    path = os.path.join(folder, f"{key}.npy")
    try:
        held = np.load(path, allow_pickle=False)
        if held.shape == matrices.shape and held.dtype == np.float64:
            return held
    except (OSError, ValueError, EOFError):
        pass  # none yet, or a damaged one: computed and written again
    from scipy.linalg import expm

    out = np.empty_like(matrices)
    for j in range(len(matrices)):
        out[j] = expm(matrices[j])
    _store(folder, path, out)
    return out


def read_only() -> None:
    """From now on, in this process, sets are read from the memo but new ones not written."""
    global _writes
    _writes = False


def _store(folder: str, path: str, values: np.ndarray) -> None:
    """Write ``values`` to ``path`` whole or not at all; drop the oldest sets beyond
    ``MEMO_FILES``; nothing where the folder is not writable, or after :func:`read_only`."""
    if not _writes:
        return
    try:
        os.makedirs(folder, exist_ok=True)
        staged = f"{path}.{os.getpid()}.tmp"
        with open(staged, "wb") as f:
            np.save(f, values, allow_pickle=False)
        os.replace(staged, path)
        held = [e for e in os.scandir(folder) if e.name.endswith(".npy")]
        if len(held) > MEMO_FILES:
            held.sort(key=lambda e: e.stat().st_mtime_ns)
            for old in held[:len(held) - MEMO_FILES]:
                os.remove(old.path)
    except OSError:
        pass  # read-only, full or raced: the next run computes again
