"""The paper's figures for one run (Fig. 5-9): path vs reference and the signals of Fig. 7."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path as FilePath

import numpy as np


def plot_run(series: Mapping[str, np.ndarray], polyline: np.ndarray | None, out: str | FilePath,
             title: str = "") -> None:
    """Write a PNG (or any matplotlib format by suffix) with the path and the Fig. 7 signals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = series["t"]
    fig = plt.figure(figsize=(13, 11), layout="constrained")
    grid = fig.add_gridspec(4, 3)
    ax_path = fig.add_subplot(grid[0:2, 0:2])
    if polyline is not None:
        ax_path.plot(polyline[:, 0], polyline[:, 1], "r-", lw=1.2, label="reference path")
    ax_path.plot(series["x"], series["y"], "b-", lw=0.9, label="robot (R)")
    ax_path.plot(series["x"][:1], series["y"][:1], "ko", ms=4, label="start")
    ax_path.set_aspect("equal", adjustable="datalim")
    ax_path.set_xlabel("x [m]")
    ax_path.set_ylabel("y [m]")
    ax_path.legend(loc="best", fontsize=8)
    ax_path.grid(alpha=0.3)
    ax_path.set_title(title or "trajectory")

    def signal(slot, keys, labels, ylabel, caption):
        ax = fig.add_subplot(slot)
        for key, label, style in zip(keys, labels, ("b-", "r--")[:len(keys)], strict=True):
            ax.plot(t, series[key], style, lw=0.8, label=label)
        ax.set_ylabel(ylabel)
        ax.set_xlabel("t [s]")
        ax.set_title(caption, fontsize=9)
        ax.grid(alpha=0.3)
        if len(keys) > 1:
            ax.legend(fontsize=7, loc="best")

    signal(grid[0, 2], ("omega_l", "omega_l_ref"), ("omega_l", "reference"), "rad/s",
           "(a) left wheel speed")
    signal(grid[1, 2], ("omega_r", "omega_r_ref"), ("omega_r", "reference"), "rad/s",
           "(b) right wheel speed")
    signal(grid[2, 0], ("u_l",), ("u_l",), "V", "(c) left motor voltage")
    signal(grid[2, 1], ("u_r",), ("u_r",), "V", "(d) right motor voltage")
    signal(grid[2, 2], ("i_r", "i_l"), ("i_r", "i_l"), "A", "armature currents")
    signal(grid[3, 0:2], ("e_l",), ("e_l",), "m", "(e) linear error e_l")
    signal(grid[3, 2], ("e_theta",), ("e_theta",), "rad", "(f) heading error e_theta")
    fig.savefig(out, dpi=90)
    plt.close(fig)
