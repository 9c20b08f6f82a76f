"""Processes for many runs: a fork-server pool whose workers start with the blocks loaded
and leave Ctrl-C to the parent, its prompt stop, and a bounded connection to a Dask
scheduler."""

from __future__ import annotations

import asyncio
import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from typing import Any

from wmr_control.base.spec import ParameterError
from wmr_control.base.stop import held_stops, leave_ctrl_c_to_parent

# Many runs -----------------------------------------------------------------------------------

def pool(workers: int | None = None) -> ProcessPoolExecutor:
    """A pool of ``workers`` processes (default: every core) started by a fork server (clean
    processes: nothing of the caller's threads, ROS contexts or clusters is inherited), whose
    workers leave Ctrl-C to the parent, use one BLAS thread each and start with the compiled
    blocks loaded (:mod:`pool_preload`). Its ``map`` is what
    ``differential_evolution(workers=...)`` takes; a worker that dies raises
    ``BrokenProcessPool`` (never a hang)."""
    n = workers or os.cpu_count() or 1
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(["wmr_control.sim.pool_preload", "wmr_control.sim.tune"])
    return _Pool(n, mp_context=context, initializer=leave_ctrl_c_to_parent)


class _Pool(ProcessPoolExecutor):
    """A process pool whose workers start with stops held (``base.stop.held_stops``): a
    Ctrl-C while a worker starts (the fork server's first second) is delivered once it is
    registered, so ``stop_pool`` ends it; cut in half, it was forked unregistered, outlived the
    pool and printed a ``SemLock._rebuild`` traceback."""

    def _spawn_process(self) -> None:
        with held_stops():
            super()._spawn_process()  # type: ignore[misc]


STOP_WAIT_S = 5.0  # s: how long a terminated worker may take to end before it is killed


def stop_pool(executor: ProcessPoolExecutor) -> None:
    """Drop the queued runs and end the running ones now (Ctrl-C, an error)."""
    # The executor has no public way to stop a running task (3.11), and shutdown() forgets its
    # processes: take the list first (taken after it, nothing was stopped and a Ctrl-C waited
    # for the running and queued runs, up to 30 s).
    processes = list((getattr(executor, "_processes", None) or {}).values())
    # shutdown() forgets its manager thread too, which then joins the processes on its own: a
    # join here racing it could read a worker's status twice (the second read finds the fork
    # server's pipe empty: exit code 255 instead of -SIGTERM). Wait for it first.
    manager = getattr(executor, "_executor_manager_thread", None)
    executor.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.terminate()
    executor.shutdown(wait=True)
    if manager is not None:
        manager.join(2 * STOP_WAIT_S)
    for process in processes:  # gone before we return (shutdown joins only a started pool's)
        process.join(STOP_WAIT_S)
        if process.is_alive():
            process.kill()
            process.join(STOP_WAIT_S)


DASK_CONNECT_S = 5.0  # s: how long connecting to a scheduler may take


async def _probe(address: str) -> None:
    """Connect to ``address`` and complete distributed's handshake, then close."""
    from distributed.comm import connect

    comm = await connect(address, timeout=DASK_CONNECT_S)
    await comm.close()


def dask_client(address: Any) -> Any:
    """A ``distributed.Client`` for ``address`` (a scheduler address or a client/cluster),
    connected within ``DASK_CONNECT_S``; anything else at that address (an SSH banner, junk
    bytes that distributed reads as a frame of exabytes, nothing at all) is one
    ParameterError line."""
    from distributed import Client

    if isinstance(address, Client):
        return address
    try:
        # distributed's own timeout does not cover a peer that accepts and never answers the
        # handshake (it hung): a bounded probe first, then the client
        asyncio.run(asyncio.wait_for(_probe(address), DASK_CONNECT_S))
        return Client(address, timeout=f"{DASK_CONNECT_S:g}s")
    except (Exception, MemoryError) as exc:  # noqa: BLE001 - whatever answered, it is no scheduler
        if isinstance(exc, MemoryError):
            why = "what answers there is not a Dask scheduler (its reply reads as a huge frame)"
        elif isinstance(exc, (TimeoutError, asyncio.TimeoutError)) and not str(exc):
            why = f"no Dask scheduler answered within {DASK_CONNECT_S:g} s"
        else:
            why = ("cannot reach a Dask scheduler ("
                   f"{' '.join(str(exc).split())[:120] or type(exc).__name__})")
        raise ParameterError(f"--dask {address}: {why}"
                             ) from None
