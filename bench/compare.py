#!/usr/bin/env python3
"""Every outer loop on every path, same plant, same PID inner loop, same limits, same start.

Prints (and with --markdown writes) one table for the full dynamic plant and one for the ideal
kinematic plant: RMS and max cross-track distance to the path over the whole run and settled
(from ``metrics.SETTLE_S``), RMS along-path lag, max |heading error| against the path tangent,
voltage saturation share and electrical energy; then the square with the corner strategy
(``corner.min_radius``) and the time it costs. Cross-track is measured against the exact path
(its polyline every 0.5 mm from path time 0, where the robot starts), not the carrot's 5 ms
trace, so micrometres are micrometres. e_l is not used: only the FBL law is built on it.
--plot draws the controllers on the mixed path. --slip adds the wheels that slip
(``contact.model: 1``, docs/slip.md): the mixed path on the default floor (mu 0.8) and at
mu = 0.2, and the lemniscate with a mu = 0.1 patch across it; every controller, cross-track,
saturation, electrical and slip energy, and whether the improved law still wins
(--slip-plot draws the mixed path at mu 0.2).

Run: .venv/bin/python bench/compare.py [--markdown FILE] [--plot FILE] [--slip]
     [--slip-plot FILE] [--only-slip]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from wmr_control.analysis.metrics import SETTLE_S
from wmr_control.model.contact import parse_surface
from wmr_control.paths.clock import CornerSchedule
from wmr_control.paths.reference import PATHS, make_path
from wmr_control.sim.config import loop_config
from wmr_control.sim.loop import run_closed_loop, run_metrics

#: label -> (controller, keys)
VARIANTS = {
    "fbl (paper)": ("fbl", {}),
    "fbl + curvature compensation": ("fbl", {"fbl.curvature_compensation": 1.0}),
    "fbl improved (chord goal)": ("fbl", {"fbl.chord_goal": 1}),
    "follow-the-carrot": ("carrot", {}),
    "pure pursuit": ("pure_pursuit", {}),
    "kanayama": ("kanayama", {}),
}
BASELINES = ("follow-the-carrot", "pure pursuit", "kanayama")
IMPROVED = "fbl improved (chord goal)"
PATH_ORDER = ("line", "circle", "square", "mixed", "lemniscate")
CORNERS = {"corner.min_radius": 1.0}  # the corner strategy's run on the square
POLYLINE_SPACING = 0.0005  # m
MAX_POLYLINE = 1_000_000


#: the slipping floors: label -> (path, keys, surface)
SLIP_SCENARIOS = {
    "mixed, mu 0.8": ("mixed", {"contact.model": 1}, ""),
    "mixed, mu 0.2": ("mixed", {"contact.model": 1, "contact.friction": 0.2}, ""),
    "lemniscate, mu 0.1 patch at x 0.8..1.6 m": ("lemniscate", {"contact.model": 1},
                                                 "friction=0.1 x=0.8:1.6"),
}


def run_one(name: str, controller: str, keys: dict, plant: str,
            surface: str = "") -> tuple[dict, dict, float]:
    """(metrics, series, extra time of the corner strategy) of one run; the metrics hold the
    slip energy too (``slip_energy_j``, 0 on rigid wheels)."""
    path = make_path(name)
    config = loop_config(keys, plant=plant, controller=controller,
                         surface=parse_surface(surface))
    extra = (CornerSchedule(path, config.corner, path.duration).extra_time(path.duration)
             if config.corner.min_radius > 0 else 0.0)
    duration = path.duration + extra
    result = run_closed_loop(path, config, duration)
    exact = path.polyline(path.duration, POLYLINE_SPACING, MAX_POLYLINE)
    metrics = {**run_metrics(result.series, config, exact), "slip_energy_j": result.slip_energy_j}
    return metrics, result.series, extra


def run_slip() -> dict[tuple[str, str], tuple[dict, dict, float]]:
    return {(scenario, label): run_one(name, controller, {**keys, **floor}, "dynamic", surface)
            for scenario, (name, floor, surface) in SLIP_SCENARIOS.items()
            for label, (controller, keys) in VARIANTS.items()}


def slip_table(results: dict) -> str:
    lines = ["**wheels that slip** (`contact.model: 1`, dynamic plant; [slip.md](slip.md))", "",
             "| floor | controller | cross-track RMS / max [mm] | voltage saturated | "
             "energy [J] | slip energy [J] |", "|---|---|---|---|---|---|"]
    for scenario in SLIP_SCENARIOS:
        for label in VARIANTS:
            m, _, _ = results[(scenario, label)]
            bold = "**" if label == IMPROVED else ""
            lines.append(f"| {scenario} | {bold}{label}{bold} | "
                         f"{m['cross_track_rms_m'] * 1e3:.2f} / {m['cross_track_max_m'] * 1e3:.1f}"
                         f" | {m['voltage_saturation_share'] * 100:.2f} % | "
                         f"{m['energy_j']:.0f} | {m['slip_energy_j']:.1f} |")
    return "\n".join(lines) + "\n"


def slip_verdicts(results: dict) -> list[str]:
    """Per floor: the best controller by cross-track RMS, and where the improved law ranks."""
    out = []
    for scenario in SLIP_SCENARIOS:
        ranked = sorted(VARIANTS, key=lambda label: results[(scenario, label)][0][
            "cross_track_rms_m"])
        m = results[(scenario, IMPROVED)][0]
        out.append(f"{scenario}: best {ranked[0]} "
                   f"({results[(scenario, ranked[0])][0]['cross_track_rms_m'] * 1e3:.2f} mm RMS); "
                   f"{IMPROVED} ranks {ranked.index(IMPROVED) + 1} of {len(ranked)} "
                   f"({m['cross_track_rms_m'] * 1e3:.2f} mm)")
    return out


def run_all(plant: str) -> dict[tuple[str, str], tuple[dict, dict, float]]:
    return {(name, label): run_one(name, controller, keys, plant)
            for name in PATH_ORDER for label, (controller, keys) in VARIANTS.items()}


def run_corners(plant: str) -> dict[str, tuple[dict, dict, float]]:
    return {label: run_one("square", controller, {**keys, **CORNERS}, plant)
            for label, (controller, keys) in VARIANTS.items()}


def _um(m: dict, key: str) -> str:
    def fmt(v: float) -> str:
        um = v * 1e6
        return "0" if um < 5e-4 else f"{um:.3g}" if um < 100 else f"{um:.0f}"

    return f"{fmt(m[f'cross_track_rms{key}_m'])} / {fmt(m[f'cross_track_max{key}_m'])}"


def table(results: dict, plant: str) -> str:
    lines = [f"**{plant} plant**", "",
             "| path | controller | cross-track RMS / max [µm] | settled (from "
             f"{SETTLE_S:g} s) [µm] | lag RMS [mm] | max heading error [deg] | "
             "voltage saturated | energy [J] |",
             "|---|---|---|---|---|---|---|---|"]
    for name in PATH_ORDER:
        for label in VARIANTS:
            m, _, _ = results[(name, label)]
            energy = f"{m['energy_j']:.0f}" if plant == "dynamic" else "–"
            bold = "**" if label == IMPROVED and name != "square" else ""
            lines.append(
                f"| {name} | {bold}{label}{bold} | {_um(m, '')} | {_um(m, '_settled')} | "
                f"{m['along_lag_rms_m'] * 1e3:.1f} | "
                f"{np.degrees(m['heading_error_max_rad']):.1f} | "
                f"{m['voltage_saturation_share'] * 100:.2f} % | {energy} |")
    return "\n".join(lines) + "\n"


def corner_table(corners: dict, plain: dict) -> str:
    lines = [f"**square, corner strategy** (`corner.min_radius = {CORNERS['corner.min_radius']:g}`"
             ", dynamic plant)", "",
             "| controller | max cross-track without / with [mm] | RMS with [mm] | extra time "
             "per lap | voltage saturated | energy [J] |", "|---|---|---|---|---|---|"]
    for label in VARIANTS:
        m, _, extra = corners[label]
        before = plain[("square", label)][0]
        lines.append(f"| {label} | {before['cross_track_max_m'] * 1e3:.1f} / "
                     f"{m['cross_track_max_m'] * 1e3:.1f} | {m['cross_track_rms_m'] * 1e3:.2f} | "
                     f"{extra:.1f} s | {m['voltage_saturation_share'] * 100:.2f} % | "
                     f"{m['energy_j']:.0f} |")
    return "\n".join(lines) + "\n"


def check_claims(results: dict, corners: dict) -> list[str]:
    """The issue's claims, one line each (``ok`` or ``FAILS``)."""
    out = []
    for name in ("line", "circle", "mixed", "lemniscate"):
        ours = results[(name, IMPROVED)][0]
        base = [results[(name, b)][0] for b in BASELINES]
        factor = 3.0 if name in ("mixed", "lemniscate") else 1.0
        for key in ("cross_track_rms_m", "cross_track_rms_settled_m"):
            best = min(m[key] for m in base)
            ok = ours[key] <= best / factor if best > 1e-9 else ours[key] <= 1e-9
            out.append(f"{'ok   ' if ok else 'FAILS'} {name} {key}: {ours[key] * 1e6:.3g} um "
                       f"vs best baseline {best * 1e6:.3g} um (/{factor:g})")
        sat_ok = ours["voltage_saturation_share"] <= min(m["voltage_saturation_share"]
                                                         for m in base)
        e_ok = ours["energy_j"] <= 1.05 * min(m["energy_j"] for m in base)
        out.append(f"{'ok   ' if sat_ok and e_ok else 'FAILS'} {name}: saturation "
                   f"{ours['voltage_saturation_share'] * 100:.2f} %, energy "
                   f"{ours['energy_j']:.1f} J vs lowest baseline "
                   f"{min(m['energy_j'] for m in base):.1f} J")
    best = min(results[("square", b)][0]["cross_track_max_m"] for b in BASELINES)
    ours = corners[IMPROVED][0]["cross_track_max_m"]
    out.append(f"{'ok   ' if ours <= best / 2 else 'FAILS'} square with corners: "
               f"{ours * 1e3:.1f} mm vs half the best baseline {best * 1e3 / 2:.1f} mm")
    return out


def plot(results: dict, out: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, zoom) = plt.subplots(1, 2, figsize=(13, 5), layout="constrained",
                                   gridspec_kw={"width_ratios": [2.2, 1]})
    path = make_path("mixed")
    line = path.polyline(path.duration, 0.001)
    ax.plot(line[:, 0], line[:, 1], "k-", lw=2.5, alpha=0.25, label="path")
    zoom.plot(line[:, 0], line[:, 1], "k--", lw=1.2, label="path")
    for label in VARIANTS:
        _, s, _ = results[("mixed", label)]
        for a in (ax, zoom):
            a.plot(s["x"], s["y"], lw=1.6 if label == IMPROVED else 1.0, label=label)
    ax.set_title("mixed path (Fig. 6), full dynamic plant, the robot starting on the path")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_ylim(-2.2, 2.2)
    ax.legend(fontsize=8, loc="lower right")
    peak = path.sample(15.0)  # the sharp turn at t = 15 s
    zoom.set_xlim(peak.x - 0.08, peak.x + 0.08)
    zoom.set_ylim(peak.y - 0.002, peak.y + 0.008)
    zoom.set_title("the sharp turn at t = 15 s (zoom)")
    zoom.set_xlabel("x [m]")
    for a in (ax, zoom):
        a.grid(alpha=0.3)
    fig.savefig(out, dpi=90)
    plt.close(fig)


def slip_plot(results: dict, out: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(13, 5), layout="constrained")
    for ax, scenario in zip(axes, ("mixed, mu 0.2", "lemniscate, mu 0.1 patch at x 0.8..1.6 m"),
                            strict=True):
        name, _, surface = SLIP_SCENARIOS[scenario]
        path = make_path(name)
        line = path.polyline(path.duration, 0.001)
        if surface:
            patch = parse_surface(surface)[0]
            ax.axvspan(patch.x0, patch.x1, color="tab:blue", alpha=0.12,
                       label=f"mu {patch.friction:g} patch")
        ax.plot(line[:, 0], line[:, 1], "k-", lw=2.5, alpha=0.25, label="path")
        for label in VARIANTS:
            _, s, _ = results[(scenario, label)]
            ax.plot(s["x"], s["y"], lw=1.6 if label == IMPROVED else 1.0, label=label)
        ax.set_title(f"{scenario}: wheels that slip")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.grid(alpha=0.3)
    axes[0].set_ylim(-2.2, 2.2)
    axes[1].set_aspect("equal", adjustable="datalim")
    axes[0].legend(fontsize=8, loc="lower right")
    fig.savefig(out, dpi=80)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--markdown", metavar="FILE", help="also write the tables here")
    parser.add_argument("--plot", metavar="FILE", help="the controllers on the mixed path")
    parser.add_argument("--slip", action="store_true", help="also the floors that slip")
    parser.add_argument("--slip-plot", metavar="FILE", help="the controllers on them")
    parser.add_argument("--only-slip", action="store_true",
                        help="the floors that slip alone (their table, verdicts and plot)")
    args = parser.parse_args()
    if args.only_slip:
        slip = run_slip()
        print(slip_table(slip) + "\n" + "\n".join(slip_verdicts(slip)))
        if args.slip_plot:
            slip_plot(slip, args.slip_plot)
        return 0
    assert set(PATH_ORDER) == set(PATHS)
    dynamic = run_all("dynamic")
    kinematic = run_all("kinematic")
    corners = run_corners("dynamic")
    text = (table(dynamic, "dynamic") + "\n" + table(kinematic, "kinematic") + "\n"
            + corner_table(corners, dynamic))
    if args.slip or args.slip_plot:
        slip = run_slip()
        text += "\n" + slip_table(slip)
    print(text)
    print("\n".join(check_claims(dynamic, corners)))
    if args.slip or args.slip_plot:
        print("\n".join(slip_verdicts(slip)))
        if args.slip_plot:
            slip_plot(slip, args.slip_plot)
            print(f"plot written to {args.slip_plot}")
    if args.markdown:
        Path(args.markdown).write_text(text)
    if args.plot:
        plot(dynamic, args.plot)
        print(f"plot written to {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
