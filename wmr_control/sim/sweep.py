"""Many runs at once: a grid or a random sample over any simulation key (``wmr sweep``).

Every run is one ordinary batch run — ``sim.config.loop_config``, ``paths.reference.make_path``,
``sim.loop.run_closed_loop`` and ``analysis.metrics.tracking_metrics``, exactly as ``wmr simulate``
calls them — so a sweep's row equals the ``wmr simulate`` run with the same keys. Runs are
spread over a process pool (every core by default) or a Dask distributed cluster; the rows
come back in run order, each written as soon as every run before it is done.

Specs: ``--grid KEY=LO:HI:N`` (N evenly spaced values, ends included; grids multiply),
``--random KEY=normal:MEAN:STD``, ``uniform:LO:HI`` or ``loguniform:LO:HI`` (``--runs`` draws,
``numpy.random.default_rng(seed)``, one key after the other in the order given).
"""

from __future__ import annotations

import csv
import functools
import math
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from concurrent.futures import as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from typing import IO, Any

import numpy as np

from wmr_control.analysis.metrics import SETTLE_S, SLIP_METRICS, tracking_metrics
from wmr_control.base.spec import ParameterError
from wmr_control.model import zoh
from wmr_control.model.contact import Patch
from wmr_control.model.sensors import NoiseParams
from wmr_control.paths.reference import check_path_keys, make_path
from wmr_control.sim.config import Faults, SimulationError, check_run_cost, loop_config
from wmr_control.sim.loop import reports_slip, run_closed_loop, run_metrics
from wmr_control.sim.pool import dask_client, pool, stop_pool


class SweepError(RuntimeError):
    """A sweep that could not go on (a worker died): one line; the finished rows are kept."""


# One run -------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SweepSpec:
    """What every run shares: the path, the fixed keys (``--set``, ``--params-file``), the
    plant, the controller and the faults (those of ``sim.config.Faults``)."""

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
    surface: tuple[Patch, ...] = ()  # the floor's friction patches, the same for every run
    feedback: str = "truth"  # what the outer loop sees (``sim.FEEDBACKS``)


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
    config = loop_config(sim, plant=spec.plant, controller=spec.controller,
                         surface=spec.surface, feedback=spec.feedback)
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


def prepare_all(spec: SweepSpec, pts: Sequence[Mapping[str, float]]) -> list[Prepared]:
    """Every point validated (:func:`prepare`), in order; ParameterError naming the run."""
    prepared = []
    for i, point in enumerate(pts):
        try:
            prepared.append(prepare(spec, point))
        except ParameterError as exc:
            where = ", ".join(f"{k} = {v:.6g}" for k, v in point.items())
            raise ParameterError(f"run {i} ({where}): {exc}") from None
    return prepared


def reports_slip_of(prepared: Sequence[Prepared]) -> bool:
    """Whether a sweep's rows hold ``metrics.SLIP_METRICS``: some run's do
    (``sim.loop.reports_slip``); then every row has them."""
    return any(reports_slip(p.config, p.faults) for p in prepared)


def run_point(spec: SweepSpec, point: Mapping[str, float],
              run: Prepared | None = None, slip: bool | None = None) -> dict[str, Any]:
    """One run: ``{"status": "ok", metrics...}``, or ``{"status": "diverged: ..."}`` for a run
    whose state stopped being finite (``sim.config.SimulationError``). ``run``: ``point``
    already prepared (:func:`run_sweep` validates every point before the first run);
    ``slip``: whether the metrics hold ``metrics.SLIP_METRICS`` (None: where the run's own
    do, ``sim.loop.reports_slip``)."""
    if run is None:
        run = prepare(spec, point)
    try:
        result = run_closed_loop(run.path, run.config, run.duration, faults=run.faults)
    except SimulationError as exc:
        return {"status": f"diverged: {exc}".split(": no result")[0]}
    if slip is None:
        slip = reports_slip(run.config, run.faults)
    metrics = run_metrics(result.series, run.config,
                          settle=SETTLE_S if spec.settle is None else spec.settle,
                          slip_energy_j=result.slip_energy_j if slip else None)
    return {"status": "ok", **metrics}


Task = tuple[SweepSpec, int, dict[str, float], Prepared | None, bool | None]


def _task(args: Task) -> tuple[int, dict[str, Any]]:
    """One run of a sweep, in a worker (pool, Dask) or here; the plant's hold memo read, not
    written (``model.zoh.unwritten``: a sweep over the robot meets a new robot every run)."""
    spec, index, point, run, slip = args
    with zoh.unwritten():
        return index, run_point(spec, point, run, slip)


def _results_local(tasks: list[Task], workers: int | None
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


def _results_dask(tasks: list[Task], address: Any) -> Iterator[tuple[int, dict[str, Any]]]:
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


def _metric_columns() -> tuple[str, ...]:
    """``tracking_metrics``'s keys, read off a two-sample series."""
    from wmr_control.analysis.series import COLUMNS
    from wmr_control.model.robot import RobotParams

    series = {c: np.array([0.0, 0.005]) for c in COLUMNS}
    series["x_ref"] = np.array([0.0, 1.0])
    return tuple(tracking_metrics(series, RobotParams(), 8.0))


@functools.cache
def metric_columns(slip: bool = False) -> tuple[str, ...]:
    """The metric columns of a row, in order (computed once, when first asked: a metrics pass
    loads its compiled blocks, which a command that runs nothing need not pay); ``slip``:
    with ``metrics.SLIP_METRICS`` after them (:func:`reports_slip_of`)."""
    return _metric_columns() + (SLIP_METRICS if slip else ())


def __getattr__(name: str) -> Any:  # METRIC_COLUMNS, as before, computed when first read
    if name == "METRIC_COLUMNS":
        return metric_columns()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def run_sweep(spec: SweepSpec, pts: Sequence[Mapping[str, float]],
              out: IO[str] | None = None, workers: int | None = None, dask: Any = None,
              progress: Callable[[int], None] | None = None,
              prepared: Sequence[Prepared] | None = None) -> list[dict[str, Any]]:
    """Run every point (validated first, all of them: :func:`prepare_all`, unless
    ``prepared`` holds them) and return the rows in run order.

    ``out``: a text file the CSV is written to row by row (flushed), each row as soon as the
    runs before it are done; on Ctrl-C (KeyboardInterrupt, re-raised) every finished row is
    written first. ``workers``: processes (default every core; 1 runs here); ``dask``: a
    scheduler address or ``distributed.Client`` instead of the pool."""
    if prepared is None:
        prepared = prepare_all(spec, pts)
    slip = reports_slip_of(prepared)
    header = ["run", *(pts[0].keys() if pts else ()), "status", *metric_columns(slip)]
    writer = csv.DictWriter(out, header, extrasaction="raise") if out is not None else None
    if writer is not None:
        writer.writeheader()
        out.flush()  # type: ignore[union-attr]
    # the validated runs go to the runs as they are (to a worker pickled: 0.3 ms a round trip
    # where preparing again took 1.25 ms)
    tasks = [(spec, i, dict(p), prepared[i], slip) for i, p in enumerate(pts)]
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
