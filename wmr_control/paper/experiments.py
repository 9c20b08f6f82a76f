"""The paper's experiments (Section IV): its paths, its gains, its start and ours, each run once.

Every run is the closed loop of ``sim.loop`` (the compiled loop where it applies) on the full
dynamic plant with the paper's gains ``K_l = -40``, ``K_theta = -60`` (the defaults), from one of
two starts:

* the paper's start: the robot on the carrot, so ``e_l(0) = -rho``, and the carrot moving at the
  path's speed at once (``initial.lead = 0``, ``initial.ramp = 0``);
* the start without a jolt (the package's default): the carrot ``rho`` ahead, at rest, reaching
  the path's timing over 1 s, so ``e_l(0) = e_theta(0) = 0``.

Cross-track distances are measured against the exact path (a polyline every 1 mm from path
time 0; ``bench/compare.py``, after micrometres, takes 0.5 mm), not the carrot's 5 ms trace.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wmr_control.base.as_printed import AsPrinted
from wmr_control.paths.reference import Path, make_path
from wmr_control.sim.config import LoopConfig, SimulationError, loop_config
from wmr_control.sim.loop import run_closed_loop, run_metrics


@dataclass(frozen=True)
class Start:
    """A start of the experiments: its name, what it is, and its ``initial.*`` keys."""

    key: str
    label: str
    values: Mapping[str, float] = field(default_factory=dict)


PAPER_START = Start("paper_start", "the paper's start: the robot on the carrot (e_l(0) = -rho), "
                    "the carrot at the path's speed at once (initial.lead = 0, initial.ramp = 0)",
                    {"initial.lead": 0.0, "initial.ramp": 0.0})
NO_JOLT = Start("no_jolt", "the start without a jolt: the carrot rho ahead at rest, reaching the "
                "path's timing over 1 s (the defaults: e_l(0) = e_theta(0) = 0)")
STARTS = (PAPER_START, NO_JOLT)

#: the paper's gains (Fig. 6-9), set on every run whatever the defaults become
PAPER_GAINS: Mapping[str, float] = {"fbl.k_l": -40.0, "fbl.k_theta": -60.0}
#: the laws compared: the paper's eq. 13 and this package's improved law (docs/controllers.md)
LAWS: dict[str, Mapping[str, float]] = {"paper": {}, "improved": {"fbl.chord_goal": 1}}
FIG5_PATHS = ("line", "circle", "square", "mixed", "lemniscate")  # Fig. 5's "tested trajectories"
EXACT_SPACING_M = 0.001  # the exact path's polyline spacing (its chords are within 0.5 um of
# the mixed path's tightest turn, 0.3 m)
EXACT_MAX_POINTS = 1_000_000


@dataclass
class Run:
    """One finished experiment: its settings, its time series and metrics (None where the run
    stopped being finite: ``error`` says when and why)."""

    path_name: str
    start: Start
    law: str
    plant: str
    as_printed: AsPrinted
    path: Path
    config: LoopConfig
    series: dict[str, np.ndarray] | None
    metrics: dict[str, float] | None
    exact: np.ndarray
    error: str = ""
    stopped_at: float = math.nan  # simulated s at which a run that is not ok stopped

    @property
    def ok(self) -> bool:
        return self.series is not None

    def settled(self, key: str) -> np.ndarray:
        """Series ``key`` from the metrics' settle time on."""
        assert self.series is not None and self.metrics is not None
        late = self.series["t"] >= self.series["t"][0] + self.metrics["settle_s"]
        return self.series[key][late]


class Experiments:
    """Runs on demand, each computed once (keyed by its settings)."""

    def __init__(self) -> None:
        self._runs: dict[tuple[Any, ...], Run] = {}
        self._exact: dict[str, np.ndarray] = {}

    def run(self, path_name: str, start: Start = PAPER_START, law: str = "paper",
            plant: str = "dynamic", as_printed: AsPrinted = AsPrinted.NONE,
            duration: float | None = None) -> Run:
        """The run of ``path_name`` from ``start`` with ``law`` on ``plant`` (the path's own
        duration by default); ``as_printed``: printed equations instead of their corrections."""
        key = (path_name, start.key, law, plant, int(as_printed), duration)
        if key not in self._runs:
            self._runs[key] = self._compute(path_name, start, law, plant, as_printed, duration)
        return self._runs[key]

    def exact_path(self, path_name: str) -> np.ndarray:
        """The exact path over its own duration, every ``EXACT_SPACING_M``."""
        if path_name not in self._exact:
            path = make_path(path_name)
            self._exact[path_name] = path.polyline(path.duration, EXACT_SPACING_M,
                                                   EXACT_MAX_POINTS)
        return self._exact[path_name]

    def _compute(self, path_name: str, start: Start, law: str, plant: str,
                 as_printed: AsPrinted, duration: float | None) -> Run:
        path = make_path(path_name)
        config = loop_config({**PAPER_GAINS, **start.values, **LAWS[law]}, plant=plant)
        exact = self.exact_path(path_name)
        try:
            result = run_closed_loop(path, config, duration or path.duration,
                                     as_printed=as_printed)
        except SimulationError as exc:
            return Run(path_name, start, law, plant, as_printed, path, config, None, None, exact,
                       str(exc), exc.time)
        metrics = run_metrics(result.series, config, exact)
        return Run(path_name, start, law, plant, as_printed, path, config, result.series,
                   metrics, exact)
