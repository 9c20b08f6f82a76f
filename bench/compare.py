#!/usr/bin/env python3
"""Every outer loop on every path, same plant, same PID inner loop, same limits.

Prints (and with --markdown writes) one table for the full dynamic plant and one for the ideal
kinematic plant: RMS and max cross-track distance to the path, RMS along-path lag, max |heading
error| against the path tangent, voltage saturation share and electrical energy. e_l is not
used: only the FBL law is built on it. --plot draws the controllers on the mixed path.

Run: .venv/bin/python bench/compare.py [--markdown FILE] [--plot FILE]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from wmr_control.loop import loop_config, run_closed_loop
from wmr_control.metrics import tracking_metrics
from wmr_control.paths import PATHS, make_path

#: label -> (controller, keys)
VARIANTS = {
    "fbl (paper)": ("fbl", {}),
    "fbl + curvature compensation": ("fbl", {"fbl.curvature_compensation": 1.0}),
    "follow-the-carrot": ("carrot", {}),
    "pure pursuit": ("pure_pursuit", {}),
    "kanayama": ("kanayama", {}),
}
PATH_ORDER = ("line", "circle", "square", "mixed", "lemniscate")


def run_all(plant: str) -> dict[tuple[str, str], tuple[dict, dict]]:
    results = {}
    for name in PATH_ORDER:
        path = make_path(name)
        for label, (controller, keys) in VARIANTS.items():
            config = loop_config(keys, plant=plant, controller=controller)
            series = run_closed_loop(path, config, path.default_duration).series
            metrics = tracking_metrics(series, config.robot, config.fbl.wheel_speed_limit)
            results[(name, label)] = (metrics, series)
    return results


def table(results: dict, plant: str) -> str:
    lines = [f"**{plant} plant**", "",
             "| path | controller | cross-track RMS / max [mm] | lag RMS [mm] | "
             "max heading error [deg] | voltage saturated | energy [J] |",
             "|---|---|---|---|---|---|---|"]
    for name in PATH_ORDER:
        for label in VARIANTS:
            m, _ = results[(name, label)]
            energy = f"{m['energy_j']:.0f}" if plant == "dynamic" else "–"
            lines.append(
                f"| {name} | {label} | {m['cross_track_rms_m'] * 1e3:.3f} / "
                f"{m['cross_track_max_m'] * 1e3:.2f} | {m['along_lag_rms_m'] * 1e3:.1f} | "
                f"{np.degrees(m['heading_error_max_rad']):.1f} | "
                f"{m['voltage_saturation_share'] * 100:.2f} % | {energy} |")
    return "\n".join(lines) + "\n"


def plot(results: dict, out: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, zoom) = plt.subplots(1, 2, figsize=(13, 5), layout="constrained",
                                   gridspec_kw={"width_ratios": [2.2, 1]})
    _, first = results[("mixed", "fbl (paper)")]
    ax.plot(first["x_ref"], first["y_ref"], "k-", lw=2.5, alpha=0.25, label="path")
    zoom.plot(first["x_ref"], first["y_ref"], "k--", lw=1.2, label="path")
    for label in VARIANTS:
        _, s = results[("mixed", label)]
        for a in (ax, zoom):
            a.plot(s["x"], s["y"], lw=1.0, label=label)
    ax.set_title("mixed path (Fig. 6), full dynamic plant")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_ylim(-2.2, 2.2)
    ax.legend(fontsize=8, loc="lower right")
    peak = make_path("mixed").sample(15.0)  # the sharp turn at t = 15 s
    zoom.set_xlim(peak.x - 0.08, peak.x + 0.08)
    zoom.set_ylim(peak.y - 0.002, peak.y + 0.008)
    zoom.set_title("the sharp turn at t = 15 s (zoom)")
    zoom.set_xlabel("x [m]")
    for a in (ax, zoom):
        a.grid(alpha=0.3)
    fig.savefig(out, dpi=90)
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--markdown", metavar="FILE", help="also write the tables here")
    parser.add_argument("--plot", metavar="FILE", help="the controllers on the mixed path")
    args = parser.parse_args()
    assert set(PATH_ORDER) == set(PATHS)
    dynamic = run_all("dynamic")
    kinematic = run_all("kinematic")
    text = table(dynamic, "dynamic") + "\n" + table(kinematic, "kinematic")
    print(text)
    if args.markdown:
        Path(args.markdown).write_text(text)
    if args.plot:
        plot(dynamic, args.plot)
        print(f"plot written to {args.plot}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
