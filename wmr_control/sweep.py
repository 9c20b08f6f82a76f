"""Many runs at once: a grid or a random sample over any simulation key (``wmr sweep``).

Every run is one ordinary batch run — :func:`loop.loop_config`, :func:`paths.make_path`,
:func:`loop.run_closed_loop` and :func:`metrics.tracking_metrics`, exactly as ``wmr simulate``
calls them — so a sweep's row equals the ``wmr simulate`` run with the same keys. Runs are
spread over a process pool (every core by default) or a Dask distributed cluster; the rows
come back in run order, each written as soon as every run before it is done.

Specs: ``--grid KEY=LO:HI:N`` (N evenly spaced values, ends included; grids multiply),
``--random KEY=normal:MEAN:STD``, ``uniform:LO:HI`` or ``loguniform:LO:HI`` (``--runs`` draws,
``numpy.random.default_rng(seed)``, one key after the other in the order given).
"""

from __future__ import annotations

import asyncio
import csv
import itertools
import math
import multiprocessing
import os
import signal
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import IO, Any

import numpy as np

from .entry import held_stops
from .loop import Faults, SimulationError, check_run_cost, loop_config, run_closed_loop
from .metrics import SETTLE_S, tracking_metrics
from .params import ParameterError, parse_assignment, short_repr
from .paths import check_path_keys, make_path
from .sensors import NoiseParams

MAX_GRID_VALUES = 10_000  # values of one --grid axis
MAX_RUNS = 1_000_000  # runs of one sweep
DISTRIBUTIONS = ("normal", "uniform", "loguniform")


class SpecError(ParameterError):
    """A bad ``--grid`` / ``--random`` spec: one line naming it."""


class SweepError(RuntimeError):
    """A sweep that could not go on (a worker died): one line; the finished rows are kept."""


# Specs ---------------------------------------------------------------------------------------

@dataclass(frozen=True)
class GridAxis:
    """``key`` over ``values`` (one grid axis)."""

    key: str
    values: tuple[float, ...]


@dataclass(frozen=True)
class Distribution:
    """``key`` drawn from ``kind`` with parameters ``a``, ``b`` (mean/std or low/high)."""

    key: str
    kind: str
    a: float
    b: float

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        if self.kind == "normal":
            return rng.normal(self.a, self.b, n)
        if self.kind == "uniform":
            return rng.uniform(self.a, self.b, n)
        return np.exp(rng.uniform(math.log(self.a), math.log(self.b), n))


def _numbers(option: str, text: str, parts: Sequence[str], names: Sequence[str]) -> list[float]:
    if len(parts) != len(names):
        raise SpecError(f"{option} {text}: expected {':'.join(names)}")
    out = []
    for name, raw in zip(names, parts, strict=True):
        try:
            value = float(raw)
        except ValueError:
            raise SpecError(f"{option} {text}: {name} {raw!r} is not a number") from None
        if not math.isfinite(value):
            raise SpecError(f"{option} {text}: {name} must be finite, got {raw!r}")
        out.append(value)
    return out


def _key_and_rest(option: str, text: str) -> tuple[str, str]:
    key, sep, rest = text.partition("=")
    key = key.strip()
    if not sep or not key or not rest.strip():
        raise SpecError(f"{option} expects KEY=SPEC, got {short_repr(text)}")
    return key, rest.strip()


def parse_grid(text: str) -> GridAxis:
    """``"fbl.k_l=-80:-10:8"`` -> 8 values from -80 to -10 (ends included)."""
    key, rest = _key_and_rest("--grid", text)
    lo, hi, n = _numbers("--grid", text, rest.split(":"), ("LO", "HI", "N"))
    if n != int(n) or not 1 <= n <= MAX_GRID_VALUES:
        raise SpecError(f"--grid {text}: N must be a whole number from 1 to {MAX_GRID_VALUES}, "
                        f"got {n:g}")
    if n > 1 and not lo < hi:
        raise SpecError(f"--grid {text}: LO ({lo:g}) must be below HI ({hi:g})")
    if n == 1 and lo != hi:
        raise SpecError(f"--grid {text}: one value needs LO = HI")
    return GridAxis(key, tuple(float(v) for v in np.linspace(lo, hi, int(n))))


def parse_random(text: str) -> Distribution:
    """``"chassis.mass=normal:80:8"``, ``"motor.coulomb_friction=uniform:0:0.01"``,
    ``"pid.kp=loguniform:1:100"``."""
    key, rest = _key_and_rest("--random", text)
    kind, _, args = rest.partition(":")
    if kind not in DISTRIBUTIONS:
        raise SpecError(f"--random {text}: unknown distribution {short_repr(kind)} (choose from "
                        f"{', '.join(DISTRIBUTIONS)})")
    names = ("MEAN", "STD") if kind == "normal" else ("LO", "HI")
    a, b = _numbers("--random", text, args.split(":") if args else [], names)
    if kind == "normal" and not b > 0:
        raise SpecError(f"--random {text}: STD must be positive, got {b:g}")
    if kind != "normal" and not a < b:
        raise SpecError(f"--random {text}: LO ({a:g}) must be below HI ({b:g})")
    if kind == "loguniform" and not a > 0:
        raise SpecError(f"--random {text}: loguniform needs LO > 0, got {a:g}")
    return Distribution(key, kind, a, b)


def points(grid: Sequence[GridAxis] = (), random: Sequence[Distribution] = (),
           runs: int = 0, seed: int = 0) -> list[dict[str, float]]:
    """The runs' varied values: the grid's product (the first axis slowest), or ``runs``
    draws of the random keys (the same seed gives the same draws)."""
    if grid and random:
        raise SpecError("--grid and --random cannot be mixed in one sweep")
    keys = [a.key for a in grid] + [d.key for d in random]
    dup = next((k for k in keys if keys.count(k) > 1), None)
    if dup:
        raise SpecError(f"{dup} is varied twice")
    if grid:
        total = math.prod(len(a.values) for a in grid)
        if total > MAX_RUNS:
            raise SpecError(f"the grid has {total} runs, more than {MAX_RUNS}")
        return [dict(zip(keys, combo, strict=True))
                for combo in itertools.product(*(a.values for a in grid))]
    if random:
        if not 1 <= runs <= MAX_RUNS:
            raise SpecError(f"--runs must be from 1 to {MAX_RUNS} with --random, got {runs}")
        rng = np.random.default_rng(seed)
        drawn = [d.draw(rng, runs) for d in random]
        return [{d.key: float(col[i]) for d, col in zip(random, drawn, strict=True)}
                for i in range(runs)]
    raise SpecError("nothing to sweep: give --grid KEY=LO:HI:N or --random KEY=DIST:A:B")


# One run -------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SweepSpec:
    """What every run shares: the path, the fixed keys (``--set``, ``--params-file``), the
    plant, the controller and the faults (those of :class:`loop.Faults`)."""

    trajectory: str
    duration: float | None = None  # None: the path's own
    values: Mapping[str, Any] = field(default_factory=dict)
    plant: str = "dynamic"
    controller: str = "fbl"
    dead_motor: str = ""
    drop_share: float = 0.0
    plant_values: Mapping[str, Any] = field(default_factory=dict)  # the plant's own robot keys
    fault_seed: int = 0
    settle: float | None = None  # s: the ``_settled`` metrics start here (``--settle``;
    # None: metrics.SETTLE_S)


@dataclass(frozen=True)
class Prepared:
    """One validated run."""

    config: Any
    path: Any
    duration: float
    faults: Faults | None


def prepare(spec: SweepSpec, point: Mapping[str, float]) -> Prepared:
    """The run of ``point`` validated as ``wmr simulate`` validates its keys (ParameterError
    naming the key otherwise)."""
    values = {**spec.values, **point}
    noise = {k: v for k, v in values.items() if k.startswith("noise.")}
    sim = {k: v for k, v in values.items() if not k.startswith("noise.")}
    config = loop_config(sim, plant=spec.plant, controller=spec.controller)
    check_path_keys(sim)
    path = make_path(spec.trajectory, {k: v for k, v in sim.items()
                                       if k.startswith(spec.trajectory + ".")})
    duration = spec.duration if spec.duration is not None else path.duration
    check_run_cost(config, duration, "--duration")
    if spec.settle is not None and not (math.isfinite(spec.settle)
                                        and 0.0 <= spec.settle < duration):
        raise ParameterError(f"--settle must be at least 0 s and below the run's duration "
                             f"({duration:g} s), got {spec.settle:g}")
    faults = None
    if noise or spec.dead_motor or spec.drop_share or spec.plant_values:
        if spec.plant_values:
            config.robot.replace(spec.plant_values)  # validated here, applied by the loop
        faults = Faults(dead_motor=spec.dead_motor, drop_share=spec.drop_share,
                        noise=NoiseParams().replace(noise), plant=dict(spec.plant_values),
                        seed=spec.fault_seed)
    return Prepared(config, path, duration, faults)


def run_point(spec: SweepSpec, point: Mapping[str, float]) -> dict[str, Any]:
    """One run: ``{"status": "ok", metrics...}``, or ``{"status": "diverged: ..."}`` for a run
    whose state stopped being finite (:class:`loop.SimulationError`)."""
    run = prepare(spec, point)
    try:
        result = run_closed_loop(run.path, run.config, run.duration, faults=run.faults)
    except SimulationError as exc:
        return {"status": f"diverged: {exc}".split(": no result")[0]}
    metrics = tracking_metrics(result.series, run.config.robot,
                               run.config.fbl.wheel_speed_limit,
                               settle=SETTLE_S if spec.settle is None else spec.settle)
    return {"status": "ok", **metrics}


def _task(args: tuple[SweepSpec, int, dict[str, float]]) -> tuple[int, dict[str, Any]]:
    spec, index, point = args
    return index, run_point(spec, point)


def _ignore_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's: it stops the pool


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
    context.set_forkserver_preload(["wmr_control.pool_preload", "wmr_control.tune"])
    return _Pool(n, mp_context=context, initializer=_ignore_sigint)


class _Pool(ProcessPoolExecutor):
    """A process pool whose workers start with stops held (:func:`entry.held_stops`): a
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
    executor.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.terminate()
    executor.shutdown(wait=True)
    for process in processes:  # gone before we return (shutdown joins only a started pool's)
        process.join(STOP_WAIT_S)
        if process.is_alive():
            process.kill()
            process.join(STOP_WAIT_S)


def _results_local(tasks: list[tuple[SweepSpec, int, dict[str, float]]], workers: int | None
                   ) -> Iterator[tuple[int, dict[str, Any]]]:
    if workers == 1:
        for task in tasks:
            yield _task(task)
        return
    executor = pool(workers)
    try:
        futures = [executor.submit(_task, task) for task in tasks]
        for future in as_completed(futures):
            try:
                yield future.result()
            except BrokenProcessPool:
                raise SweepError("a worker process died (killed, or out of memory?): the "
                                 "sweep stopped") from None
    except BaseException:
        stop_pool(executor)
        raise
    executor.shutdown(wait=True)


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


def _results_dask(tasks: list[tuple[SweepSpec, int, dict[str, float]]], address: Any
                  ) -> Iterator[tuple[int, dict[str, Any]]]:
    from distributed import as_completed

    client = dask_client(address)
    futures = client.map(_task, tasks, pure=False)
    try:
        for future in as_completed(futures):
            yield future.result()
    finally:
        client.cancel(futures)
        if client is not address:
            client.close()


class Progress:
    """Runs done, runs per second and the time left, on stderr at most once a second."""

    def __init__(self, total: int, stream: IO[str] | None = None, every_s: float = 1.0) -> None:
        self.total, self.stream, self.every_s = total, stream or sys.stderr, every_s
        self.start = self.last = time.perf_counter()

    def __call__(self, done: int) -> None:
        now = time.perf_counter()
        if now - self.last < self.every_s and done < self.total:
            return
        self.last = now
        rate = done / max(now - self.start, 1e-9)
        eta = (self.total - done) / rate if rate > 0 else math.inf
        print(f"  {done}/{self.total} runs ({100 * done / self.total:.1f} %), "
              f"{rate:.3g} runs/s, ETA {eta:.0f} s", file=self.stream, flush=True)


def _metric_columns() -> tuple[str, ...]:
    """``tracking_metrics``'s keys, read off a two-sample series."""
    from .loop import COLUMNS
    from .params import RobotParams

    series = {c: np.array([0.0, 0.005]) for c in COLUMNS}
    series["x_ref"] = np.array([0.0, 1.0])
    return tuple(tracking_metrics(series, RobotParams(), 8.0))


#: the metric columns of a row, in order
METRIC_COLUMNS: tuple[str, ...] = _metric_columns()


def run_sweep(spec: SweepSpec, pts: Sequence[Mapping[str, float]],
              out: IO[str] | None = None, workers: int | None = None, dask: Any = None,
              progress: Callable[[int], None] | None = None) -> list[dict[str, Any]]:
    """Run every point (validated first, all of them) and return the rows in run order.

    ``out``: a text file the CSV is written to row by row (flushed), each row as soon as the
    runs before it are done; on Ctrl-C (KeyboardInterrupt, re-raised) every finished row is
    written first. ``workers``: processes (default every core; 1 runs here); ``dask``: a
    scheduler address or ``distributed.Client`` instead of the pool."""
    for i, point in enumerate(pts):
        try:
            prepare(spec, point)
        except ParameterError as exc:
            where = ", ".join(f"{k} = {v:.6g}" for k, v in point.items())
            raise ParameterError(f"run {i} ({where}): {exc}") from None
    header = ["run", *(pts[0].keys() if pts else ()), "status", *METRIC_COLUMNS]
    writer = csv.DictWriter(out, header, extrasaction="raise") if out is not None else None
    if writer is not None:
        writer.writeheader()
        out.flush()  # type: ignore[union-attr]
    tasks = [(spec, i, dict(p)) for i, p in enumerate(pts)]
    done: dict[int, dict[str, Any]] = {}
    rows: list[dict[str, Any]] = []

    def emit(in_order: bool) -> None:
        """Write the finished rows that follow the written ones without a gap, or (at the
        end, or on Ctrl-C) every finished row."""
        if in_order:
            ready = []
            k = len(rows)
            while k in done:
                ready.append(k)
                k += 1
        else:
            ready = sorted(done)
        for k in ready:
            row = {"run": k, **pts[k], **done.pop(k)}
            rows.append(row)
            if writer is not None:
                writer.writerow({c: _cell(row.get(c)) for c in header})
        if writer is not None and ready:
            out.flush()  # type: ignore[union-attr]

    results: Iterable[tuple[int, dict[str, Any]]] = (
        _results_dask(tasks, dask) if dask is not None else _results_local(tasks, workers))
    finished = 0
    try:
        for index, result in results:
            done[index] = result
            finished += 1
            emit(in_order=True)
            if progress is not None:
                progress(finished)
    except (KeyboardInterrupt, SweepError):
        emit(in_order=False)  # every finished row, in run order, gaps where runs did not finish
        raise
    emit(in_order=False)
    return sorted(rows, key=lambda r: r["run"])


def _cell(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, float):
        return repr(value) if math.isfinite(value) else ""
    return value


def read_rows(stream: IO[str]) -> list[dict[str, Any]]:
    """Rows of a sweep CSV, numbers as floats (empty cells as None)."""
    out = []
    for row in csv.DictReader(stream):
        parsed: dict[str, Any] = {}
        for k, v in row.items():
            if k == "status":
                parsed[k] = v
            elif v == "":
                parsed[k] = None
            else:
                parsed[k] = int(v) if k in ("run", "samples") else float(v)
        out.append(parsed)
    return out


# Summary -------------------------------------------------------------------------------------

PERCENTILES = (0, 5, 25, 50, 75, 95, 100)


def summary(rows: Sequence[Mapping[str, Any]], varied: Sequence[str], metric: str
            ) -> dict[str, Any]:
    """Runs, how many diverged, the best and worst run of ``metric`` (lowest is best) with
    its values, and the percentiles of every metric over the runs that finished."""
    ok = [r for r in rows if r.get("status") == "ok"]
    doc: dict[str, Any] = {"runs": len(rows), "ok": len(ok), "diverged": len(rows) - len(ok),
                           "metric": metric}
    if not ok:
        return doc
    best = min(ok, key=lambda r: r[metric])
    worst = max(ok, key=lambda r: r[metric])
    pick = ("run", *varied, metric)
    doc["best"] = {k: best[k] for k in pick}
    doc["worst"] = {k: worst[k] for k in pick}
    doc["percentiles"] = {
        m: {f"p{q}": float(np.percentile([r[m] for r in ok], q)) for q in PERCENTILES}
        for m in METRIC_COLUMNS if all(isinstance(r.get(m), (int, float)) for r in ok)}
    return doc


def format_summary(doc: Mapping[str, Any]) -> str:
    lines = [f"{doc['runs']} runs, {doc['ok']} finished, {doc['diverged']} diverged"]
    metric = doc["metric"]
    for which in ("best", "worst"):
        if which in doc:
            r = doc[which]
            values = ", ".join(f"{k} = {v:.6g}" for k, v in r.items() if k not in ("run", metric))
            lines.append(f"{which:<5}  run {r['run']}: {metric} = {r[metric]:.6g} ({values})")
    if "percentiles" in doc and metric in doc["percentiles"]:
        p = doc["percentiles"][metric]
        lines.append(f"{metric} percentiles: " + ", ".join(f"{k} {v:.4g}" for k, v in p.items()))
    return "\n".join(lines)


# Figure --------------------------------------------------------------------------------------

def plot_sweep(rows: Sequence[Mapping[str, Any]], grid: Sequence[GridAxis],
               random: Sequence[Distribution], metric: str, out: Any, title: str = "") -> None:
    """A heat map of ``metric`` over a 2-D grid (a line over a 1-D one, the first two axes'
    best over the others for more); for a random sample, the metric's histogram and its
    scatter against each random key. Diverged runs are blank (grid) or left out."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    value = {r["run"]: (r[metric] if r.get("status") == "ok" else math.nan) for r in rows}
    if grid:
        shape = tuple(len(a.values) for a in grid)
        z = np.full(math.prod(shape), math.nan)
        for run, v in value.items():
            z[run] = v
        z = z.reshape(shape)
        fig, ax = plt.subplots(figsize=(7, 5.5), layout="constrained")
        if len(grid) == 1:
            ax.plot(grid[0].values, z, "o-")
            ax.set_xlabel(grid[0].key)
            ax.set_ylabel(metric)
            ax.grid(alpha=0.3)
        else:
            if len(grid) > 2:
                with np.errstate(all="ignore"):
                    z = np.nanmin(z.reshape(shape[0], shape[1], -1), axis=2)
            xs, ys = grid[1].values, grid[0].values
            finite = z[np.isfinite(z)]
            spread = len(finite) and finite.min() > 0 and finite.max() > 10 * finite.min()
            norm = matplotlib.colors.LogNorm() if spread else None  # decades: a log scale
            mesh = ax.pcolormesh(_edges(xs), _edges(ys), z, shading="flat", cmap="viridis",
                                 norm=norm)
            bar = fig.colorbar(mesh, ax=ax, label=metric + (" (best over the other axes)"
                                                            if len(grid) > 2 else ""))
            if not spread:
                bar.formatter.set_useOffset(False)
                bar.update_ticks()
            if np.isfinite(z).any():
                iy, ix = np.unravel_index(np.nanargmin(z), z.shape)
                ax.plot(xs[ix], ys[iy], "r*", ms=14, label=f"best: {z[iy, ix]:.4g}")
                ax.legend(loc="best", fontsize=8)
            ax.set_xlabel(grid[1].key)
            ax.set_ylabel(grid[0].key)
        ax.set_title(title or metric)
    else:
        n = len(random) + 1
        fig, axes = plt.subplots(1, n, figsize=(4.5 * n, 4), layout="constrained", squeeze=False)
        ok = [r for r in rows if r.get("status") == "ok"]
        m = np.array([r[metric] for r in ok])
        axes[0, 0].hist(m, bins=max(10, min(50, len(m) // 10)), color="tab:blue")
        axes[0, 0].ticklabel_format(axis="x", useOffset=False)  # the values themselves
        axes[0, 0].xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(4))
        axes[0, 0].tick_params(axis="x", labelrotation=20)
        axes[0, 0].set_xlabel(metric)
        axes[0, 0].set_ylabel("runs")
        axes[0, 0].set_title(title or f"{len(ok)} runs")
        for ax, d in zip(axes[0, 1:], random, strict=True):
            ax.scatter([r[d.key] for r in ok], m, s=8, alpha=0.6)
            ax.set_xlabel(f"{d.key} ({d.kind} {d.a:g}, {d.b:g})")
            ax.set_ylabel(metric)
            ax.ticklabel_format(axis="y", useOffset=False)
            ax.grid(alpha=0.3)
    fig.savefig(out, dpi=90)
    plt.close(fig)


def _edges(values: Sequence[float]) -> np.ndarray:
    v = np.asarray(values, float)
    if len(v) == 1:
        return np.array([v[0] - 0.5, v[0] + 0.5])
    mid = (v[:-1] + v[1:]) / 2
    return np.concatenate(([2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]))


def fixed_values(items: Sequence[str]) -> dict[str, Any]:
    """``--set`` items as a dict (as ``wmr simulate`` parses them)."""
    return dict(parse_assignment(item) for item in items)
