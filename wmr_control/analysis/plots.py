"""The paper's figures for one run (Fig. 5-9): path vs reference and the signals of Fig. 7."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path as FilePath
from typing import Any, Protocol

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


# Figure --------------------------------------------------------------------------------------


class Varied(Protocol):
    """A key a sweep varies (a random one: ``sim.sweep_spec.Distribution``)."""

    key: str


class Axis(Varied, Protocol):
    """A grid axis of a sweep (``sim.sweep_spec.GridAxis``): the key and its values."""

    values: Sequence[float]

def plot_sweep(rows: Sequence[Mapping[str, Any]], grid: Sequence[Axis],
               random: Sequence[Varied], metric: str, out: Any, title: str = "") -> None:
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
