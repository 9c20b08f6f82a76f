"""The paper's figures 5-9 in its panel layout, drawn from our runs (the paper has no data).

Each ``fig*`` function returns a matplotlib Figure (tests read its lines back);
:func:`png_bytes` makes it a PNG with no date or version in it, so the same run gives the same
bytes.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from typing import Any

from wmr_control.paper.experiments import Run

PATH_STYLE = {"color": "red", "lw": 1.2, "label": "desired path"}
ROBOT_STYLE = {"color": "blue", "lw": 0.8, "label": "WMR (point R)"}
DPI = 80


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _trajectory(ax: Any, run: Run, title: str) -> None:
    ax.plot(run.exact[:, 0], run.exact[:, 1], **PATH_STYLE)
    ax.plot(run.series["x"], run.series["y"], **ROBOT_STYLE)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)


def fig5(runs: Sequence[Run]) -> Any:
    """Fig. 5: the tested trajectories, one panel each (red: the path, blue: the robot)."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, 3, figsize=(12, 7.5), layout="constrained")
    for ax, run in zip(axes.flat, runs, strict=False):
        _trajectory(ax, run, run.path_name)
    for ax in list(axes.flat)[len(runs):]:
        ax.axis("off")
    axes.flat[0].legend(fontsize=7, loc="best")
    fig.suptitle(f"Fig. 5: tested trajectories ({runs[0].start.key})", fontsize=10)
    return fig


def fig6(run: Run) -> Any:
    """Fig. 6: the mixed-curvature path and the robot's motion."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(10, 4.2), layout="constrained")
    _trajectory(ax, run, f"Fig. 6: mixed curvature, K_l = {run.config.fbl.k_l:g}, K_theta = "
                f"{run.config.fbl.k_theta:g} ({run.start.key})")
    ax.legend(fontsize=7, loc="best")
    return fig


FIG7_PANELS = (
    ("(a) left wheel speed", ("omega_l", "omega_l_ref"), "rad/s"),
    ("(b) right wheel speed", ("omega_r", "omega_r_ref"), "rad/s"),
    ("(c) left motor voltage", ("u_l",), "V"),
    ("(d) right motor voltage", ("u_r",), "V"),
    ("(e) linear error e_l", ("e_l",), "m"),
    ("(f) heading error e_theta", ("e_theta",), "rad"),
)


def fig7(run: Run) -> Any:
    """Fig. 7 (a)-(f): wheel speeds and their references, motor voltages, e_l, e_theta."""
    plt = _pyplot()
    fig, axes = plt.subplots(3, 2, figsize=(11, 8), layout="constrained", sharex=True)
    t = run.series["t"]
    for ax, (title, keys, unit) in zip(axes.flat, FIG7_PANELS, strict=True):
        for key, style in zip(keys, ("b-", "r--"), strict=False):
            label = "reference" if key.endswith("_ref") else key
            ax.plot(t, run.series[key], style, lw=0.8, label=label)
        ax.set_title(title, fontsize=9)
        ax.set_ylabel(unit)
        ax.grid(alpha=0.3)
        if len(keys) > 1:
            ax.legend(fontsize=7, loc="best")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    fig.suptitle(f"Fig. 7: the experiment's signals, mixed path ({run.start.key})", fontsize=10)
    return fig


def fig8(run: Run) -> Any:
    """Fig. 8: the eight-cycle lemniscate (red) and the robot's motion (blue)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(9, 5), layout="constrained")
    cycles = run.metrics["duration_s"] / run.path.period
    _trajectory(ax, run, f"Fig. 8: lemniscate, {cycles:g} cycles, {run.metrics['duration_s']:g} s "
                f"({run.start.key})")
    ax.legend(fontsize=7, loc="best")
    return fig


def fig9(run: Run) -> Any:
    """Fig. 9: the linear error e_l over the lemniscate's 360 s, whole run and, below it, from
    the settle time on (where the start's transient no longer sets the scale)."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, 1, figsize=(10, 5.5), layout="constrained")
    t, e_l = run.series["t"], run.series["e_l"]
    late = t >= t[0] + run.metrics["settle_s"]
    for ax, keep, what in ((axes[0], slice(None), "whole run"),
                           (axes[1], late, f"from {run.metrics['settle_s']:g} s on")):
        ax.plot(t[keep], e_l[keep], "b-", lw=0.6, label="e_l")
        ax.set_ylabel("e_l [m]")
        ax.set_title(f"Fig. 9: linear error e_l, lemniscate, {what} ({run.start.key})",
                     fontsize=9)
        ax.grid(alpha=0.3)
    axes[1].set_xlabel("t [s]")
    return fig


def png_bytes(fig: Any) -> bytes:
    """``fig`` as a PNG without metadata that changes between runs; the figure is closed."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=DPI, metadata={"Software": None})
    _pyplot().close(fig)
    return buffer.getvalue()
