"""Imported by the sweep pool's fork server (``sim.pool.pool``) before
anything else, so that every worker it forks starts ready:

* one BLAS/OpenMP thread per worker process, set before numpy's import: the pool already runs
  one process per core, and OpenBLAS's own threads would spin on the same cores (measured with
  bench/sweep.py: a one-process sweep used 1.26 cores, and two workers ran 1.57x faster than
  one instead of 1.94x). Values the caller set are kept;
* a short run of the compiled loop with its metrics, done once, here: the imports of a run and
  the blocks it calls (from the module compiled ahead of time, or numba's import and set-up,
  ~0.7 s, and its disk cache). Forked workers inherit them; a block only other runs call
  (another path's samples, another outer law) loads in the worker that first calls it;
"""

from wmr_control.base.threads import one_blas_thread

one_blas_thread()

from wmr_control.sim.sweep import SweepSpec, run_point  # noqa: E402 - after the thread limits

run_point(SweepSpec("line", duration=0.05), {})
