"""The six claims of the paper's Section IV, each measured on the experiments and judged.

A claim gets the quantities that test it (per start, and per law where the project's improved
law changes the answer), a verdict against a stated margin, and its cause. The margins:

* tracked (claims 1, 2, 6): after the settle time (``metrics.SETTLE_S``) the robot's reference
  point stays within the carrot gap ``rho`` (5 cm) of the exact path;
* the transient (claim 2) ends when ``|e_l|`` stays within 1 mm with no reference limited
  (``sim.convergence.SETTLED_M``, the region-of-attraction map's rule);
* the controller acting at the sharper turns (claim 3): the steering effort ``|u_r - u_l|`` peaks
  within ``TURN_MARGIN_S`` of each curvature peak, ``|e_theta|``'s peaks before and after the
  turn are that close too, and it falls below a tenth of them before the next turn;
* converged to zero (claim 4): settled RMS ``e_l`` below 1 % of ``rho`` and ``e_theta`` below
  1 mrad; an error present (claim 6): settled RMS ``e_l`` above ``PRESENT_M``;
* completely covered (claim 5): every point of the path within ``COVERED_M`` of the robot's trace.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from wmr_control.analysis.metrics import cross_track_distances
from wmr_control.base.as_printed import AsPrinted
from wmr_control.paper.experiments import (
    EXACT_SPACING_M,
    FIG5_PATHS,
    STARTS,
    Experiments,
    Run,
)
from wmr_control.sim.convergence import SETTLED_M

TURN_MARGIN_S = 0.5  # s: "on time instants t = 5, 15, 25, 35": a peak this close to a turn
COVERED_M = 0.005  # m: a path point this close to the robot's trace is covered (1 px of a
# 5 m wide figure at 100 dpi)
CONVERGED_SHARE_OF_RHO = 0.01  # e_l "converges to zero" below this share of rho (RMS, settled)
CONVERGED_E_THETA = 1e-3  # rad: e_theta likewise
PRESENT_M = 1e-9  # m: e_l "present" (claim 6) above this settled RMS

SLOW_SHARE = 0.05  # a carrot below this share of its top speed has no curvature to measure
HOLDS, PARTLY, FAILS = "holds", "holds in part", "does not hold"


@dataclass(frozen=True)
class Quantity:
    """A measured quantity: its name, unit and value per column (a start, or start and law)."""

    name: str
    unit: str
    values: dict[str, float]


@dataclass(frozen=True)
class Claim:
    """One claim of the paper: where it is, what it says, how it is tested, the result."""

    number: int
    figure: str
    quote: str
    test: str
    quantities: list[Quantity]
    verdict: str
    cause: str
    figures: list[str] = field(default_factory=list)


def _column(run: Run, law_suffix: bool = False) -> str:
    return run.start.key + (f", {run.law} law" if law_suffix else "")


def _both(ex: Experiments, path: str, **kw) -> list[Run]:
    return [ex.run(path, start, **kw) for start in STARTS]


def _per_start(name: str, unit: str, runs: Sequence[Run], value: Callable[[Run], float],
               law_suffix: bool = False) -> Quantity:
    return Quantity(name, unit, {_column(r, law_suffix): float(value(r)) for r in runs})


def _rho(run: Run) -> float:
    return run.config.fbl.rho


def settle_time(run: Run) -> float:
    """The first time from which ``|e_l| <= SETTLED_M`` with no reference limited, for good."""
    s = run.series
    assert s is not None
    bad = np.flatnonzero((np.abs(s["e_l"]) > SETTLED_M) | (s["ref_limited"] != 0.0))
    if not len(bad):
        return float(s["t"][0])
    if bad[-1] + 1 >= len(s["t"]):
        return math.nan
    return float(s["t"][bad[-1] + 1])


def carrot_curvature(run: Run) -> np.ndarray:
    """Signed curvature of the path at the carrot [1/m], from its velocity series (0 where the
    carrot is slower than ``SLOW_SHARE`` of its top speed: at rest its heading is noise)."""
    s = run.series
    assert s is not None
    vx, vy = s["vx_ref"], s["vy_ref"]
    speed = np.hypot(vx, vy)
    heading = np.unwrap(np.arctan2(vy, vx))
    with np.errstate(divide="ignore", invalid="ignore"):
        kappa = np.gradient(heading, s["t"]) / speed
    return np.where(speed > SLOW_SHARE * speed.max(), kappa, 0.0)


def claim_1(ex: Experiments) -> Claim:
    runs = [ex.run(p, start) for p in FIG5_PATHS for start in STARTS]
    worst = max(r.metrics["cross_track_max_settled_m"] for r in runs)
    rho = _rho(runs[0])
    quantities = [
        Quantity(f"{p}: cross-track max, settled", "mm",
                 {r.start.key: 1e3 * r.metrics["cross_track_max_settled_m"]
                  for r in runs if r.path_name == p}) for p in FIG5_PATHS]
    quantities += [
        Quantity(f"{p}: cross-track RMS, settled", "mm",
                 {r.start.key: 1e3 * r.metrics["cross_track_rms_settled_m"]
                  for r in runs if r.path_name == p}) for p in FIG5_PATHS]
    square = max(r.metrics["cross_track_max_settled_m"] for r in runs if r.path_name == "square")
    return Claim(
        1, "Fig. 5", "the red line represents the desired geometric path and the blue line "
        "represents the WMR motion behavior",
        f"Every tested path is tracked: after {runs[0].metrics['settle_s']:g} s the robot stays "
        f"within the carrot gap rho = {1e3 * rho:g} mm of the exact path (cross-track max)",
        quantities, HOLDS if worst < rho else FAILS,
        f"Eq. 13 makes e_l and e_theta obey eq. 14 within the wheel-speed limit, and the PID "
        f"follows the references. The largest error is at the square's corners "
        f"({1e3 * square:.1f} mm): a path with a corner asks for an infinite turn rate, which a "
        f"differential drive at speed cannot give. On the smooth paths the error left is the "
        f"rho^2 kappa / 2 cut of each curve (claim 4).",
        [f"fig5_{s.key}.png" for s in STARTS])


def claim_2(ex: Experiments) -> Claim:
    runs = _both(ex, "mixed")
    rho = _rho(runs[0])
    quantities = [
        _per_start("transient: time until abs(e_l) stays within 1 mm, no reference limited",
                   "s", runs, settle_time),
        _per_start("largest abs(e_l), whole run", "mm", runs,
                   lambda r: 1e3 * r.metrics["e_l_max_m"]),
        _per_start("least wheel speed, first second", "rad/s", runs,
                   lambda r: float(np.min(np.minimum(r.series["omega_r"], r.series["omega_l"])[
                       r.series["t"] < 1.0]))),
        _per_start("voltage at the supply limit (whole run)", "%", runs,
                   lambda r: 100 * r.metrics["voltage_saturation_share"]),
        _per_start("cross-track max, settled", "mm", runs,
                   lambda r: 1e3 * r.metrics["cross_track_max_settled_m"]),
        _per_start("cross-track RMS, settled", "mm", runs,
                   lambda r: 1e3 * r.metrics["cross_track_rms_settled_m"]),
    ]
    paper, smooth = runs
    tracked = all(r.metrics["cross_track_max_settled_m"] < rho for r in runs)
    return Claim(
        2, "Fig. 6", "after some transient period the geometric path is tracked satisfactorily",
        "A transient that ends (its settle time), then the path tracked within rho "
        f"({1e3 * rho:g} mm, settled cross-track max), K_l = -40, K_theta = -60",
        quantities, HOLDS if tracked and math.isfinite(settle_time(paper)) else FAILS,
        f"The transient is the paper's start: the robot sits on the carrot (e_l(0) = -rho) "
        f"while the carrot leaves at the path's speed, so the law holds the robot back until the "
        f"gap rho has opened and then catches up, {settle_time(paper):.3f} s in all with "
        f"voltages at the supply for {100 * paper.metrics['voltage_saturation_share']:.2f} % of "
        f"the run. From the start without a jolt there is no transient "
        f"({settle_time(smooth):.3f} s). After it, the error left is geometric (claim 4).",
        [f"fig6_{s.key}.png" for s in STARTS])


def turn_times(run: Run) -> list[float]:
    """The times of the curvature peaks of the mixed path's turns (one per half period)."""
    s = run.series
    assert s is not None
    half = 0.5 * run.path.period
    kappa = np.abs(carrot_curvature(run))
    t = s["t"]
    times = []
    for k in range(int(round(t[-1] / half))):
        window = (t >= k * half) & (t < (k + 1) * half)
        if window.any():
            times.append(float(t[window][np.argmax(kappa[window])]))
    return times


def turn_response(run: Run) -> list[dict[str, float]]:
    """Per turn: the curvature peak's time, the steering effort's peak (time, value), the
    heading error's largest peak within a quarter period before the turn and after it (time,
    value), and when it falls below a tenth of the larger one after the turn."""
    s = run.series
    assert s is not None
    t = s["t"]
    quarter = 0.25 * run.path.period
    effort = np.abs(s["u_r"] - s["u_l"])
    e_theta = np.abs(s["e_theta"])
    out = []
    for tk in turn_times(run):
        near = (t >= tk - quarter) & (t < tk + quarter)
        i_effort = np.flatnonzero(near)[np.argmax(effort[near])]
        before = np.flatnonzero(near & (t < tk))
        after = np.flatnonzero(near & (t >= tk))
        i_before = before[np.argmax(e_theta[before])]
        i_after = after[np.argmax(e_theta[after])]
        peak = max(e_theta[i_before], e_theta[i_after])
        calm = (t > t[i_after]) & (t < tk + 2 * quarter) & (e_theta < 0.1 * peak)
        out.append({"turn_s": tk, "effort_s": float(t[i_effort]),
                    "effort_v": float(effort[i_effort]),
                    "before_s": float(t[i_before]), "before_rad": float(e_theta[i_before]),
                    "after_s": float(t[i_after]), "after_rad": float(e_theta[i_after]),
                    "recovered_s": float(t[calm][0]) if calm.any() else math.nan})
    return out


def claim_3(ex: Experiments) -> Claim:
    runs = _both(ex, "mixed")
    quantities = []
    good = True
    rows = (("curvature peak", "s", "turn_s", 1.0),
            ("steering effort abs(u_r - u_l) peak", "s", "effort_s", 1.0),
            ("abs(e_theta) peak before the turn", "s", "before_s", 1.0),
            ("abs(e_theta) peak after the turn", "s", "after_s", 1.0),
            ("abs(e_theta) below a tenth of its peak", "s", "recovered_s", 1.0),
            ("largest abs(u_r - u_l)", "V", "effort_v", 1.0),
            ("abs(e_theta) peak before", "mrad", "before_rad", 1e3),
            ("abs(e_theta) peak after", "mrad", "after_rad", 1e3))
    for run in runs:
        turns = turn_response(run)
        for turn in turns:
            good &= (abs(turn["effort_s"] - turn["turn_s"]) <= TURN_MARGIN_S
                     and abs(turn["before_s"] - turn["turn_s"]) <= TURN_MARGIN_S
                     and abs(turn["after_s"] - turn["turn_s"]) <= TURN_MARGIN_S
                     and math.isfinite(turn["recovered_s"]))
        for name, unit, key, scale in rows:
            quantities.append(Quantity(f"{run.start.key}: {name}", unit,
                                       {f"turn {k + 1}": scale * turn[key]
                                        for k, turn in enumerate(turns)}))
    paper = turn_response(runs[0])
    flank = np.abs(runs[0].series["u_r"] - runs[0].series["u_l"])
    t = runs[0].series["t"]
    straight = flank[(t > 9.5) & (t < 10.5)].max()

    def mean(key: str, scale: float = 1.0) -> float:
        return scale * float(np.mean([turn[key] - (turn["turn_s"] if key.endswith("_s") else 0)
                                      for turn in paper]))

    return Claim(
        3, "Fig. 7", "when the curve becomes a little sharper, on time instants t = 5, t = 15, "
        "t = 25 and t = 35, the controller acts to reject the disturbances and to stabilize the "
        "tracking task",
        f"At each turn the steering effort abs(u_r - u_l) peaks within {TURN_MARGIN_S:g} s of "
        f"the curvature peak, abs(e_theta)'s peaks before and after the turn lie within "
        f"{TURN_MARGIN_S:g} s of it, and it falls below a tenth of them before the next turn",
        quantities, HOLDS if good else FAILS,
        f"From the paper's start the carrot passes the turns at t = "
        f"{', '.join(format(turn['turn_s'], 'g') for turn in paper)} s exactly (the start "
        f"without a jolt is {turn_times(runs[1])[0] - paper[0]['turn_s']:.3f} s later: the "
        f"carrot's 1 s ramp, less its head start rho). The steering effort peaks "
        f"{mean('effort_s'):.3f} s after each turn, at {mean('effort_v'):.1f} V against "
        f"{straight:.2f} V on the flanks. The heading error peaks {-mean('before_s'):.3f} s "
        f"before the turn ({mean('before_rad', 1e3):.3f} mrad) and {mean('after_s'):.3f} s after "
        f"it ({mean('after_rad', 1e3):.3f} mrad), where the turn rate changes fastest and the "
        f"wheels lag their references, and returns within "
        f"{mean('recovered_s') - mean('after_s'):.2f} s of the second peak. The disturbance is "
        f"the inner loop's lag behind a fast-changing reference, rejected by eq. 13's feedback; "
        f"it is small (a third of a milliradian).",
        [f"fig7_{s.key}.png" for s in STARTS])


def predicted_cut(run: Run) -> np.ndarray:
    """The geometry's cross-track for a robot heading at a carrot ``rho`` ahead on a curve of
    radius ``R = 1/|kappa|``: ``R - sqrt(R^2 - rho^2)`` (about ``rho^2 kappa / 2``), at the
    carrot's curvature, per sample."""
    rho = _rho(run)
    kappa = np.abs(carrot_curvature(run))
    with np.errstate(divide="ignore", invalid="ignore"):
        radius = np.where(kappa > 0, 1.0 / kappa, np.inf)
        return np.where(np.isfinite(radius) & (radius > rho),
                        radius - np.sqrt(np.maximum(radius * radius - rho * rho, 0.0)),
                        0.5 * rho * rho * kappa)


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.square(x))))


def claim_4(ex: Experiments) -> Claim:
    runs = _both(ex, "mixed")
    improved = _both(ex, "mixed", law="improved")
    kinematic = _both(ex, "mixed", plant="kinematic")
    printed = _both(ex, "mixed", as_printed=AsPrinted.EQ9_12_E_L)
    rho = _rho(runs[0])

    def settled_rms(key: str, scale: float) -> Callable[[Run], float]:
        return lambda r: scale * _rms(r.settled(key))

    def late(r: Run, values: np.ndarray) -> np.ndarray:
        return values[r.series["t"] >= r.series["t"][0] + r.metrics["settle_s"]]

    quantities = [
        _per_start("e_l RMS, settled (dynamic plant)", "um", runs, settled_rms("e_l", 1e6)),
        _per_start("e_theta RMS, settled (dynamic plant)", "mrad", runs,
                   settled_rms("e_theta", 1e3)),
        _per_start("e_l RMS, settled (kinematic plant: ideal wheels)", "um", kinematic,
                   settled_rms("e_l", 1e6)),
        _per_start("e_theta RMS, settled (kinematic plant)", "mrad", kinematic,
                   settled_rms("e_theta", 1e3)),
        _per_start("cross-track RMS, settled: predicted, R - sqrt(R^2 - rho^2) ~ rho^2 kappa / 2",
                   "mm", runs, lambda r: 1e3 * _rms(late(r, predicted_cut(r)))),
        _per_start("cross-track RMS, settled: measured", "mm", runs,
                   lambda r: 1e3 * r.metrics["cross_track_rms_settled_m"]),
        _per_start("cross-track RMS, settled: measured, improved law", "mm", improved,
                   lambda r: 1e3 * r.metrics["cross_track_rms_settled_m"], law_suffix=True),
        _per_start("e_theta RMS, settled, improved law (it aims at the chord, not the carrot)",
                   "mrad", improved, settled_rms("e_theta", 1e3), law_suffix=True),
        _per_start("e_l RMS, settled, eq. 9-12 as printed (over e_l; none where the run "
                   "stopped)", "um", printed,
                   lambda r: 1e6 * _rms(r.settled("e_l")) if r.ok else math.nan),
        _per_start("e_theta RMS, settled, eq. 9-12 as printed", "mrad", printed,
                   lambda r: 1e3 * _rms(r.settled("e_theta")) if r.ok else math.nan),
    ]
    converged = all(_rms(r.settled("e_l")) < CONVERGED_SHARE_OF_RHO * rho
                    and _rms(r.settled("e_theta")) < CONVERGED_E_THETA for r in runs)
    paper = runs[0]
    predicted = 1e3 * _rms(late(paper, predicted_cut(paper)))
    measured = 1e3 * paper.metrics["cross_track_rms_settled_m"]
    return Claim(
        4, "Fig. 7", "both the linear error e_l and the heading error e_theta do not converge "
        "to zero",
        f"The errors e_l and e_theta converge to zero if, settled, their RMS is below "
        f"{100 * CONVERGED_SHARE_OF_RHO:g} % of rho ({1e6 * CONVERGED_SHARE_OF_RHO * rho:g} um) "
        f"and {1e3 * CONVERGED_E_THETA:g} mrad; the residual that stays is compared with the "
        "value the geometry predicts",
        quantities, FAILS if converged else HOLDS,
        f"With the corrected eq. 9-12 the law is an exact linearisation (eq. 14), so e_l and "
        f"e_theta converge: what is left is the inner loop's lag and the 5 ms sampling (the "
        f"kinematic plant, whose wheels turn exactly at their references, leaves "
        f"{1e6 * _rms(kinematic[0].settled('e_l')):.2g} um: the sampling). What does not "
        f"converge is the distance to the path: a robot that heads at a carrot rho ahead on a "
        f"curve cuts it by R - sqrt(R^2 - rho^2) ~ rho^2 kappa / 2, predicted "
        f"{predicted:.3f} mm RMS, measured {measured:.3f} mm. The improved law aims at the "
        f"chord of the path instead of the carrot, and that residual goes away "
        f"({1e3 * improved[0].metrics['cross_track_rms_settled_m']:.4f} mm). Errors that do "
        f"not converge, as the paper reports, are what eq. 9-12 as printed give: dividing by "
        f"e_l, the law leaves e_l at {1e3 * _rms(printed[0].settled('e_l')):.1f} mm RMS from "
        f"the paper's start (and cannot start at e_l = 0: see the errata below).",
        [f"fig7_{s.key}.png" for s in STARTS])


def coverage(run: Run, within: float = COVERED_M) -> tuple[float, float]:
    """(share of the exact path within ``within`` of the robot's trace, the largest distance
    from the path to the trace [m])."""
    s = run.series
    assert s is not None
    trace = np.column_stack([s["x"], s["y"]])
    distance = cross_track_distances(trace, run.exact)
    return float(np.mean(distance <= within)), float(distance.max())


def claim_5(ex: Experiments) -> Claim:
    runs = _both(ex, "lemniscate")
    covered = [coverage(r) for r in runs]
    quantities = [
        Quantity(f"share of the path within {1e3 * COVERED_M:g} mm of the robot's trace", "%",
                 {r.start.key: 100 * c[0] for r, c in zip(runs, covered, strict=True)}),
        Quantity("largest distance from the path to the robot's trace", "mm",
                 {r.start.key: 1e3 * c[1] for r, c in zip(runs, covered, strict=True)}),
        _per_start("cycles", "", runs, lambda r: r.metrics["duration_s"] / r.path.period),
    ]
    return Claim(
        5, "Fig. 8", "an eight cycle lemniscata as reference to the WMR motion in red line, "
        "completely covered by the robot behavior in blue line",
        f"Coverage: the share of the exact path (a point every {1e3 * EXACT_SPACING_M:g} mm, "
        f"eight cycles, 360 s) "
        f"within {1e3 * COVERED_M:g} mm of the robot's trace; completely covered at 100 %",
        quantities, HOLDS if all(c[0] == 1.0 for c in covered) else FAILS,
        f"The whole path lies within {1e3 * max(c[1] for c in covered):.2f} mm of the trace, "
        f"from either start (the paper's begins with the robot on the carrot, e_l(0) = -rho, "
        f"at the path's start: its transient stays on the path). The distance left is the cut "
        "of the curves (claim 4), largest where the lemniscate curves most, at its lobes.",
        [f"fig8_{s.key}.png" for s in STARTS])


def claim_6(ex: Experiments) -> Claim:
    runs = _both(ex, "lemniscate")
    rho = _rho(runs[0])

    def cycle_rms(run: Run, k: int) -> float:
        s = run.series
        period = run.path.period
        start = max(k * period, run.metrics["settle_s"])
        window = (s["t"] >= start) & (s["t"] < (k + 1) * period)
        return _rms(s["e_l"][window])

    quantities = [
        _per_start("abs(e_l) max, settled", "um", runs,
                   lambda r: 1e6 * r.metrics["e_l_max_settled_m"]),
        _per_start("e_l RMS, first cycle (settled part)", "um", runs,
                   lambda r: 1e6 * cycle_rms(r, 0)),
        _per_start("e_l RMS, eighth cycle", "um", runs, lambda r: 1e6 * cycle_rms(r, 7)),
        _per_start("cross-track RMS, settled", "mm", runs,
                   lambda r: 1e3 * r.metrics["cross_track_rms_settled_m"]),
        _per_start("cross-track max, settled", "mm", runs,
                   lambda r: 1e3 * r.metrics["cross_track_max_settled_m"]),
    ]
    steady = all(abs(cycle_rms(r, 7) / cycle_rms(r, 0) - 1.0) < 0.1 for r in runs)
    tracked = all(r.metrics["cross_track_max_settled_m"] < rho for r in runs)
    present = all(r.metrics["e_l_rms_settled_m"] > PRESENT_M for r in runs)
    paper = runs[0]
    return Claim(
        6, "Fig. 9", "even though the error is present, the WMR tracks the trajectory",
        f"An error present (e_l's settled RMS above {1e9 * PRESENT_M:g} nm, far above "
        "round-off), the path tracked within rho after the settle time, and no "
        "drift over the 360 s (e_l's RMS in the eighth cycle within 10 % of the first's)",
        quantities, HOLDS if steady and tracked and present else FAILS,
        f"The error is there but small and steady: e_l settles at "
        f"{1e6 * paper.metrics['e_l_rms_settled_m']:.1f} um RMS (the inner loop's lag, claim 4) "
        f"and repeats cycle after cycle; the visible error is the distance to the path, "
        f"{1e3 * paper.metrics['cross_track_rms_settled_m']:.2f} mm RMS, the geometric cut of "
        f"the curves.",
        [f"fig9_{s.key}.png" for s in STARTS])


CLAIMS = (claim_1, claim_2, claim_3, claim_4, claim_5, claim_6)


def all_claims(ex: Experiments) -> list[Claim]:
    """The six claims, measured."""
    return [claim(ex) for claim in CLAIMS]


__all__ = ["CLAIMS", "COVERED_M", "Claim", "Quantity", "all_claims", "coverage", "predicted_cut",
           "settle_time", "turn_response"]
