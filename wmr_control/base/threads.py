"""One BLAS thread per process, set before numpy is imported: the package's matrices are 8 x 8,
where OpenBLAS's threads only cost (scipy's ``expm`` 1.4 ms instead of 18 us, the same bits),
and a sweep's pool already runs one process per core. A value the caller set is kept."""

from __future__ import annotations

import os

BLAS_THREADS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")


def one_blas_thread() -> None:
    """Ask for one BLAS/OpenMP thread (effective only before numpy's import)."""
    for name in BLAS_THREADS:
        os.environ.setdefault(name, "1")
