"""Disturbances mid-run and how long the closed loop takes to get over them (no ROS).

Each event acts on ``sim.loop.ClosedLoop`` as the real thing acts on the graph:

* :class:`Push` — the robot put down ``lateral`` metres to the left of where it is, at rest:
  what an ``initialpose`` (RViz's 2D Pose Estimate) does to ``sim_plant``;
* :class:`Restart` — the robot back at its start pose, at rest, while the carrot goes on:
  ``sim_plant`` restarted (or its ``~/reset``) mid-path;
* :class:`HeldWheel` — one wheel held still for ``duration`` seconds (its motor shaft speed
  set to 0 after every control step; the motor keeps pushing against it);
* :class:`Sag` — the drive's supply at ``share`` of its voltage for ``duration`` seconds (the
  commands clamped there).

:func:`recovery` compares the run with the undisturbed one: after the event ends, the first
time from which ``|e_l|`` stays within ``convergence.SETTLED_M`` and the references unlimited,
and the median ``|e_l|`` and limited share over ``window`` seconds from there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from wmr_control.analysis.series import COLUMNS
from wmr_control.model.plant import Pose
from wmr_control.paths.reference import Path
from wmr_control.sim.config import LoopConfig, SimulationError
from wmr_control.sim.convergence import SETTLED_M
from wmr_control.sim.loop import ClosedLoop


class _Timed:
    """An event at ``t`` lasting ``duration`` seconds (0: at once)."""

    t: float
    duration: float = 0.0

    @property
    def end(self) -> float:
        return self.t + self.duration


@dataclass(frozen=True)
class Push(_Timed):
    t: float
    lateral: float = 0.3


@dataclass(frozen=True)
class Restart(_Timed):
    t: float


@dataclass(frozen=True)
class HeldWheel(_Timed):
    t: float
    duration: float = 0.5
    side: str = "right"


@dataclass(frozen=True)
class Sag(_Timed):
    t: float
    duration: float = 1.0
    share: float = 0.5


Event = Push | Restart | HeldWheel | Sag


def run_disturbed(path: Path, config: LoopConfig, duration: float,
                  event: Event | None) -> dict[str, np.ndarray]:
    """The closed loop for ``duration`` seconds with ``event`` (None: undisturbed), stepped
    block by block as the nodes run it; the series of ``analysis.series.COLUMNS``."""
    loop = ClosedLoop(path, config)
    start = loop.plant.state.pose
    period = config.pid.period
    steps = int(round(duration / period)) + 1
    rows = np.empty((steps, len(COLUMNS)))
    supply = config.robot.motor.supply_voltage
    for k in range(steps):
        t = k * period
        if event is not None and abs(t - event.t) < 0.5 * period:
            if isinstance(event, Push):
                p = loop.plant.state.pose
                loop.place(Pose(p.x - event.lateral * math.sin(p.theta),
                                p.y + event.lateral * math.cos(p.theta), p.theta))
            elif isinstance(event, Restart):
                loop.place(start)
        if isinstance(event, HeldWheel):
            loop.held_wheel = event.side if event.t <= t < event.end else ""
        if isinstance(event, Sag):
            loop.supply_cap = event.share * supply if event.t <= t < event.end else math.inf
        rows[k] = loop.step()
        if not np.all(np.isfinite(rows[k])):  # as run_closed_loop: never a result with NaN
            raise SimulationError(f"the disturbed run stopped being finite at t = {t:.6g} s")
    return {c: rows[:, j] for j, c in enumerate(COLUMNS)}


@dataclass(frozen=True)
class Recovery:
    """How a disturbed run came back (times from the event's end, lengths in m)."""

    recovered_after: float  # NaN: never settled for good
    e_l_median: float  # over the window from recovery (NaN if it never recovered)
    undisturbed_e_l_median: float  # the undisturbed run, same window
    limited_share: float  # the disturbed run, same window


def recovery(disturbed: dict[str, np.ndarray], undisturbed: dict[str, np.ndarray],
             event: Event, window: float = 10.0) -> Recovery:
    """Compare ``disturbed`` with ``undisturbed`` after ``event`` (see the module's doc)."""
    t = disturbed["t"]
    after = t >= event.end - 1e-9
    unsettled = after & ((np.abs(disturbed["e_l"]) > SETTLED_M)
                         | (disturbed["ref_limited"] != 0.0))
    bad = np.flatnonzero(unsettled)
    first_after = int(np.flatnonzero(after)[0])
    k = first_after if not len(bad) else int(bad[-1]) + 1
    if k >= len(t):
        return Recovery(math.nan, math.nan, math.nan, math.nan)
    span = (t >= t[k]) & (t < t[k] + window)
    return Recovery(float(t[k] - event.end), float(np.median(np.abs(disturbed["e_l"][span]))),
                    float(np.median(np.abs(undisturbed["e_l"][span]))),
                    float(np.mean(disturbed["ref_limited"][span] != 0.0)))
