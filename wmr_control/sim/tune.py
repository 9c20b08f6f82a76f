"""Gain tuning (``wmr tune``): ``scipy.optimize.differential_evolution`` over chosen keys.

The cost of one run (a batch run of ``sim.sweep``, the same as ``wmr simulate``) is, in metres::

    J = cross_track_rms_settled_m                      (RMS cross-track after the start)
        + energy_weight * energy_j                     [m/J] x [J]
        + saturation_weight * voltage_saturation_share [m] x [1]

and ``PENALTY`` (10 m, far above any tracking run) plus the run's max cross-track for a run
that is unstable or diverging: its state stopped being finite (``sim.config.SimulationError``)
or its cross-track exceeded ``diverge_m`` (0.5 m by default). The optimiser's population is
evaluated through ``workers`` (a process pool's ``map`` or a Dask client's), within the given
bounds and a budget of runs (population x generations, no polishing).
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import yaml

from wmr_control.base.spec import ParameterError, check_value, nest, short_repr
from wmr_control.control.outer_laws import CONTROLLERS
from wmr_control.sim.config import all_specs, loop_config
from wmr_control.sim.sweep import SweepSpec, prepare, run_point
from wmr_control.sim.sweep_spec import MAX_RUNS, SpecError

PENALTY = 10.0  # m: the cost of an unstable or diverging run (plus its max cross-track)
DIVERGE_M = 0.5  # m: a run whose cross-track exceeds this is diverging
COST_METRIC = "cross_track_rms_settled_m"


@dataclass(frozen=True)
class Weights:
    """The cost's weights and its divergence bound (see the module docstring)."""

    energy: float = 1e-7  # m per J: 1 kJ costs as much as 0.1 mm of RMS cross-track
    saturation: float = 0.01  # m per unit share: 10 % of samples saturated cost 1 mm
    diverge_m: float = DIVERGE_M


def cost_of(row: Mapping[str, Any], w: Weights) -> float:
    """The cost J of one run's row (``sim.sweep.run_point``)."""
    if row["status"] != "ok" or not row["cross_track_max_m"] <= w.diverge_m:
        extra = row.get("cross_track_max_m")
        return PENALTY + (min(extra, PENALTY) if isinstance(extra, float) and
                          math.isfinite(extra) else PENALTY)
    return (row[COST_METRIC] + w.energy * row["energy_j"]
            + w.saturation * row["voltage_saturation_share"])


@dataclass(frozen=True)
class Bound:
    key: str
    low: float
    high: float


def parse_bound(text: str) -> Bound:
    """``"fbl.k_l=-200:-5"`` -> the key and its range, both ends valid values of the key."""
    key, sep, rest = text.partition("=")
    key = key.strip()
    parts = rest.split(":")
    if not sep or not key or len(parts) != 2:
        raise SpecError(f"--bounds expects KEY=LO:HI, got {short_repr(text)}")
    try:
        low, high = (float(p) for p in parts)
    except ValueError:
        raise SpecError(f"--bounds {text}: LO and HI must be numbers") from None
    if not (math.isfinite(low) and math.isfinite(high) and low < high):
        raise SpecError(f"--bounds {text}: needs finite LO < HI")
    specs = all_specs()
    if key not in specs or key.split(".", 1)[0] not in ("fbl", "pid", *CONTROLLERS):
        raise SpecError(f"--bounds {text}: {short_repr(key)} is not a controller gain (fbl.*, "
                        "pid.*, or a baseline's own keys)")
    for end in (low, high):
        check_value(key, end, specs[key])
    return Bound(key, low, high)


@dataclass(frozen=True)
class Objective:
    """The cost of the gains ``x`` (ordered as ``keys``) on ``spec``: picklable, so a process
    pool or a Dask cluster can evaluate it."""

    spec: SweepSpec
    keys: tuple[str, ...]
    weights: Weights

    def row(self, x: Sequence[float]) -> dict[str, Any]:
        point = {k: float(v) for k, v in zip(self.keys, x, strict=True)}
        try:
            return run_point(self.spec, point)
        except ParameterError as exc:  # a combination the cross-checks refuse: not a robot
            return {"status": f"refused: {exc}"}

    def __call__(self, x: Sequence[float]) -> float:
        return cost_of(self.row(x), self.weights)


class DaskMap:
    """``map(func, iterable)`` on a Dask cluster (``differential_evolution``'s ``workers``)."""

    def __init__(self, client: Any) -> None:
        self.client = client

    def __call__(self, func: Callable[[Any], Any], iterable: Any) -> list[Any]:
        futures = self.client.map(func, list(iterable), pure=False)
        return self.client.gather(futures)


@dataclass
class TuneResult:
    keys: tuple[str, ...]
    start: dict[str, float]
    tuned: dict[str, float]
    start_cost: float
    cost: float
    runs: int
    generations: int
    wall_time: float


def start_values(spec: SweepSpec, keys: Sequence[str]) -> dict[str, float]:
    """The gains a run of ``spec`` has without tuning (``--set``, a params file or the
    defaults: the paper's)."""
    flat = {**_group_values(loop_config({k: v for k, v in spec.values.items()
                                         if not k.startswith("noise.")},
                                        plant=spec.plant, controller=spec.controller))}
    return {k: float(flat[k]) for k in keys}


def _group_values(config: Any) -> dict[str, float]:
    out: dict[str, float] = {}
    for f in dataclasses.fields(config):
        group = getattr(config, f.name)
        if hasattr(group, "to_dict"):
            out.update(group.to_dict())
    return out


def check_budget(budget: int, popsize: int, n_keys: int) -> int:
    """The generations after the first (random) population that ``budget`` runs allow, the
    start's own run (re-evaluated for the report) included: at least 1."""
    if budget > MAX_RUNS:
        raise SpecError(f"--budget {budget} is more than {MAX_RUNS} runs (the bound of a sweep)")
    members = popsize * n_keys
    generations = (budget - 1) // members - 1
    if generations < 1:
        raise SpecError(f"--budget {budget} is too small: a population of {members} "
                        f"(--popsize {popsize} x {n_keys} keys) needs at least "
                        f"{2 * members + 1} runs")
    return generations


def tune(spec: SweepSpec, bounds: Sequence[Bound], budget: int, weights: Weights = Weights(),
         popsize: int = 5, seed: int = 0, workers: Any = 1,
         progress: Callable[[int], None] | None = None) -> TuneResult:
    """Minimise the cost over ``bounds`` with at most ``budget`` runs. ``workers``: 1, or a
    ``map``-like callable (a pool's ``map``, :class:`DaskMap`); ``progress(n)`` after each of
    the generations (:func:`check_budget`'s count)."""
    from scipy.optimize import differential_evolution

    keys = tuple(b.key for b in bounds)
    dup = next((k for k in keys if keys.count(k) > 1), None)
    if dup:
        raise SpecError(f"--bounds {dup} given twice")
    generations = check_budget(budget, popsize, len(keys))
    start = start_values(spec, keys)
    prepare(spec, start)  # the start itself must be a valid run
    objective = Objective(spec, keys, weights)
    x0 = np.array([start[k] for k in keys])
    inside = all(b.low <= start[b.key] <= b.high for b in bounds)
    done = 0

    def generation_done(intermediate_result: Any) -> None:  # scipy passes the name's value
        nonlocal done
        done += 1
        if progress is not None:
            progress(done)

    began = time.perf_counter()
    result = differential_evolution(
        objective, [(b.low, b.high) for b in bounds], maxiter=generations, popsize=popsize,
        tol=0.0, atol=0.0, polish=False, init="latinhypercube", rng=seed,
        x0=x0 if inside else None, workers=workers, updating="deferred",
        callback=generation_done)
    wall = time.perf_counter() - began
    start_cost = objective(x0)
    tuned = {k: float(v) for k, v in zip(keys, result.x, strict=True)}
    best_cost = float(result.fun)
    if start_cost <= best_cost:  # nothing better found than the start
        tuned, best_cost = dict(start), start_cost
    return TuneResult(keys, start, tuned, start_cost, best_cost, int(result.nfev) + 1,
                      int(result.nit), wall)


def node_sections(values: Mapping[str, float]) -> dict[str, dict[str, float]]:
    """Where the nodes read each tuned key: ``fbl.X`` is fbl_controller's ``X``, a
    baseline's keys are fbl_controller's as they are, ``pid.X`` is pid_controller's ``X``
    (the routing of ``wmr bringup``)."""
    out: dict[str, dict[str, float]] = {}
    for key, value in values.items():
        head, name = key.split(".", 1)
        if head == "fbl":
            out.setdefault("fbl_controller", {})[name] = value
        elif head == "pid":
            out.setdefault("pid_controller", {})[name] = value
        else:
            out.setdefault("fbl_controller", {})[key] = value
    return out


def params_yaml(values: Mapping[str, float], comment: str = "") -> str:
    """A ROS params file of the tuned gains: the ``/**`` section with dotted keys (read by
    ``wmr simulate/bringup/sweep --params-file``) and the nodes' own sections (read by
    ``fbl_controller`` and ``pid_controller`` started with ``--ros-args --params-file``)."""
    doc: dict[str, Any] = {"/**": {"ros__parameters": nest(dict(values))}}
    for node, params in node_sections(values).items():
        doc[node] = {"ros__parameters": params}
    head = "".join(f"# {line}\n" for line in comment.splitlines())
    return head + yaml.safe_dump(doc, sort_keys=False)


def compare(spec: SweepSpec, holdout: SweepSpec, result: TuneResult, weights: Weights,
            map_: Callable[..., list[Any]] = map) -> list[dict[str, Any]]:
    """The start's and the tuned gains' rows (cost included) on the tuning path and on the
    held-out one."""
    cases = [(name, which, values) for name, which in (("tuning", spec), ("held-out", holdout))
             for values in (result.start, result.tuned)]
    objectives = [Objective(which, result.keys, weights) for _, which, _ in cases]
    rows = list(map_(_row_of, [(o, [v[k] for k in result.keys])
                               for o, (_, _, v) in zip(objectives, cases, strict=True)]))
    out = []
    for (name, which, values), row in zip(cases, rows, strict=True):
        out.append({"path": f"{name} ({which.trajectory})",
                    "gains": "start" if values is result.start else "tuned",
                    "cost": cost_of(row, weights), **row})
    return out


def _row_of(args: tuple[Objective, list[float]]) -> dict[str, Any]:
    objective, x = args
    return objective.row(x)


def format_comparison(rows: Sequence[Mapping[str, Any]]) -> str:
    cols = (("cost", "cost m", 1.0), ("cross_track_rms_settled_m", "settled RMS mm", 1e3),
            ("cross_track_max_m", "max mm", 1e3), ("energy_j", "energy J", 1.0),
            ("voltage_saturation_share", "saturated %", 100.0))
    width = max(len(f"{r['path']} {r['gains']}") for r in rows)
    lines = [f"{'':<{width}}  " + "  ".join(f"{label:>14}" for _, label, _ in cols)]
    for r in rows:
        cells = []
        for key, _, scale in cols:
            v = r.get(key)
            cells.append(f"{v * scale:14.5g}" if isinstance(v, float) else f"{'-':>14}")
        lines.append(f"{r['path'] + ' ' + r['gains']:<{width}}  " + "  ".join(cells))
    return "\n".join(lines)
