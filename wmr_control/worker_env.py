"""Imported first by the sweep pool's fork server (:func:`sweep.pool`), before numpy: one
BLAS/OpenMP thread per worker process. The pool already runs one process per core; OpenBLAS's
own threads, started at numpy's import, would spin on the same cores (measured with
bench/sweep.py: a one-process sweep used 1.26 cores, and two workers ran 1.57x faster than one
instead of 1.94x). Set values are kept."""

import os

for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")
