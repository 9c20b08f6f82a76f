"""Region of attraction: does the closed loop converge from a start off the path?

A map runs the closed loop (the same ``sim.loop.run_closed_loop`` as ``wmr simulate``) from a
grid of starts around a path's start pose and judges each by its last ``window`` seconds
against the start on the path (``initial.*`` unset: on the path's start, heading at the
carrot). A start **converges** when, over that window,

* the median ``|e_l|`` is at most ``RATIO`` (2) times the on-path start's (or below
  ``FLOOR_M``, 1 nm, where the on-path figure is round-off: the line and the circle), and
* at most ``LIMITED_SHARE`` (1 %) of the samples had references the limiter changed
  (``ref_limited``);

a start that fails either has locked into a limit cycle (docs/convergence.md). Each start
also reports when it settled: the first time from which ``|e_l|`` stays within ``SETTLED_M``
(1 mm) and the references unlimited, which says whether the window began late enough.

A start is ``(heading, offset, along)``: the heading [rad] relative to the on-path start's,
the robot moved ``offset`` [m] to the left of it and ``along`` [m] ahead along it. Runs go
through ``sim.pool.pool`` (every core) unless ``workers`` is 1.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from wmr_control.model.contact import Patch
from wmr_control.model.plant import Pose
from wmr_control.paths.reference import make_path
from wmr_control.sim.config import SimulationError, check_run_cost, loop_config
from wmr_control.sim.loop import run_closed_loop

RATIO = 2.0  # a converged start's median |e_l| is at most this many times the on-path start's
FLOOR_M = 1e-9  # m: below this, a median |e_l| counts as zero (the on-path figure's round-off)
LIMITED_SHARE = 0.01  # the largest share of limited samples in the window of a converged start
SETTLED_M = 1e-3  # m: |e_l| within this (and references unlimited) counts as settled
MAX_STARTS = 100_000  # starts of one map (about 3 hours of 60 s runs on 2 cores)

#: the FBL variants a map covers by default: the paper's law and the two heading goals
VARIANTS: dict[str, dict[str, float]] = {
    "paper": {},
    "curvature": {"fbl.curvature_compensation": 1.0},
    "chord": {"fbl.chord_goal": 1.0},
}


@dataclass(frozen=True)
class MapSpec:
    """One map: a path, fixed keys, and the grid of starts."""

    trajectory: str
    values: Mapping[str, Any] = field(default_factory=dict)  # fixed keys (--set)
    headings: Sequence[float] = tuple(float(h) for h in np.linspace(-math.pi, math.pi, 13)[:-1])
    offsets: Sequence[float] = (-0.5, 0.0, 0.5)
    alongs: Sequence[float] = (0.0,)
    duration: float = 60.0
    window: float = 10.0
    controller: str = "fbl"
    plant: str = "dynamic"
    surface: tuple[Patch, ...] = ()  # the floor's friction patches (wheels that slip)
    feedback: str = "truth"  # what the outer loop sees (``sim.FEEDBACKS``)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.duration) and math.isfinite(self.window)
                and 0.0 < self.window < self.duration):
            raise ValueError(f"the window ({self.window:g} s) must be positive and shorter than "
                             f"the run ({self.duration:g} s)")
        for name in ("headings", "offsets", "alongs"):
            values = tuple(float(v) for v in getattr(self, name))  # plain floats (CSV, JSON)
            if not values or not all(math.isfinite(v) for v in values):
                raise ValueError(f"{name}: give at least one finite value")
            object.__setattr__(self, name, values)
        runs = len(self.headings) * len(self.offsets) * len(self.alongs)
        if runs > MAX_STARTS:
            raise ValueError(f"the map has {runs} starts, more than {MAX_STARTS} (each a "
                             f"{self.duration:g} s run): fewer headings, offsets or distances")


@dataclass(frozen=True)
class StartResult:
    """One start's verdict (lengths in m, times in s)."""

    heading: float
    offset: float
    along: float
    x: float
    y: float
    theta: float
    status: str  # "ok" or "diverged: ..."
    e_l_median: float = math.nan  # over the window
    limited_share: float = math.nan  # over the window
    settled_at: float = math.nan  # NaN: never within SETTLED_M for good
    converged: bool = False


def start_pose(on_path: Pose, heading: float, offset: float, along: float) -> Pose:
    """The start ``(heading, offset, along)`` relative to the on-path start ``on_path``."""
    c, s = math.cos(on_path.theta), math.sin(on_path.theta)
    return Pose(on_path.x + along * c - offset * s, on_path.y + along * s + offset * c,
                math.remainder(on_path.theta + heading, 2.0 * math.pi))


def window_figures(series: Mapping[str, np.ndarray], duration: float, window: float
                   ) -> tuple[float, float, float]:
    """``(median |e_l|, limited share)`` over the last ``window`` s, and the settle time."""
    t = np.asarray(series["t"])
    e_l = np.abs(np.asarray(series["e_l"]))
    limited = np.asarray(series["ref_limited"]) != 0.0
    late = t >= duration - window - 1e-9
    unsettled = (e_l > SETTLED_M) | limited
    last_bad = np.flatnonzero(unsettled)
    if not len(last_bad):
        settled_at = float(t[0])
    elif last_bad[-1] == len(t) - 1:
        settled_at = math.nan
    else:
        settled_at = float(t[last_bad[-1] + 1])
    return float(np.median(e_l[late])), float(np.mean(limited[late])), settled_at


def _path(spec: MapSpec) -> Any:
    """The map's path with its own keys (``lemniscate.size``) from the fixed ones."""
    return make_path(spec.trajectory, {k: v for k, v in spec.values.items()
                                       if k.startswith(spec.trajectory + ".")})


def _run(spec: MapSpec, pose: Pose | None) -> tuple[str, float, float, float]:
    """One start (None: on the path): its status and :func:`window_figures`."""
    values = dict(spec.values)
    if pose is not None:
        values.update({"initial.x": pose.x, "initial.y": pose.y, "initial.theta": pose.theta})
    config = loop_config(values, plant=spec.plant, controller=spec.controller,
                         surface=spec.surface, feedback=spec.feedback)
    try:
        result = run_closed_loop(_path(spec), config, spec.duration)
    except SimulationError as exc:
        return f"diverged: {exc}", math.nan, math.nan, math.nan
    return ("ok", *window_figures(result.series, spec.duration, spec.window))


def on_path_pose(spec: MapSpec) -> Pose:
    """The on-path start of ``spec`` (as ``wmr simulate`` places the robot by default: the
    fixed keys hold no ``initial.x/y/theta``, :func:`check_map`)."""
    return loop_config(dict(spec.values)).initial.resolve(_path(spec))


def check_map(spec: MapSpec) -> None:
    """The map's fixed keys and the cost of its runs, checked before any runs (ValueError or
    ParameterError naming the key)."""
    for key in ("initial.x", "initial.y", "initial.theta"):
        if key in spec.values:
            raise ValueError(f"{key} is set by the map's grid, not by a fixed key")
    config = loop_config(dict(spec.values), plant=spec.plant, controller=spec.controller,
                         surface=spec.surface, feedback=spec.feedback)
    check_run_cost(config, spec.duration)
    on_path_pose(spec)


def run_map(spec: MapSpec, workers: int | None = None
            ) -> tuple[StartResult, list[StartResult]]:
    """The on-path reference run and every start of the grid (heading fastest)."""
    check_map(spec)
    origin = on_path_pose(spec)
    starts = [(h, o, a) for a in spec.alongs for o in spec.offsets for h in spec.headings]
    poses = [start_pose(origin, *s) for s in starts]
    outcomes = _map(spec, [None, *poses], workers)
    ref_status, ref_median, ref_share, ref_settled = outcomes[0]
    reference = StartResult(0.0, 0.0, 0.0, origin.x, origin.y, origin.theta, ref_status,
                            ref_median, ref_share, ref_settled, ref_status == "ok")
    bound = max(RATIO * ref_median, FLOOR_M) if ref_status == "ok" else math.nan
    results = []
    for (h, o, a), p, (status, median, share, settled) in zip(starts, poses, outcomes[1:],
                                                             strict=True):
        ok = status == "ok" and median <= bound and share <= LIMITED_SHARE
        results.append(StartResult(h, o, a, p.x, p.y, p.theta, status, median, share, settled,
                                   ok))
    return reference, results


def _map(spec: MapSpec, poses: list[Pose | None], workers: int | None
         ) -> list[tuple[str, float, float, float]]:
    """:func:`_run` for every pose, in order: here (``workers`` 1) or on ``sim.pool.pool``
    (stopped at once on an error or Ctrl-C)."""
    if workers == 1:
        return [_run(spec, pose) for pose in poses]
    from wmr_control.sim.pool import pool, stop_pool

    executor = pool(workers)
    try:
        out = [f.result() for f in [executor.submit(_run, spec, pose) for pose in poses]]
    except BaseException:
        stop_pool(executor)
        raise
    executor.shutdown(wait=True)
    return out


def summarise(reference: StartResult, results: Sequence[StartResult]) -> dict[str, Any]:
    """Counts and extremes of one map (JSON-ready)."""
    failed = [r for r in results if not r.converged]
    settled = [r.settled_at for r in results if r.converged and math.isfinite(r.settled_at)]
    ran = [r for r in results if r.status == "ok"]  # a diverged start has no figures
    return {
        "starts": len(results),
        "converged": len(results) - len(failed),
        "diverged": len(results) - len(ran),
        "on_path_e_l_median_m": reference.e_l_median,
        "worst_e_l_median_m": max((r.e_l_median for r in ran), default=math.nan),
        "worst_limited_share": max((r.limited_share for r in ran), default=math.nan),
        "latest_settled_s": max(settled, default=math.nan),
        "failed": [{"heading": r.heading, "offset": r.offset, "along": r.along,
                    "status": r.status, "e_l_median_m": r.e_l_median,
                    "limited_share": r.limited_share} for r in failed],
    }
