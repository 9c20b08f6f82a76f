"""Tracking metrics from a time series (a simulation's rows, a CSV, later a bag).

Inputs are the ``loop.COLUMNS`` series; nothing here needs the simulator, so the same numbers
come out of any source of the same signals:

* ``e_l`` (eq. 8, ``d - rho``) and ``e_theta``: RMS and max of the magnitude;
* cross-track distance: from the robot's reference point R to the geometric path (a polyline,
  by default the carrot's trace: the path as it was run, sampled every control step);
* along-path lag: the arc length from the robot's projection on the path to the carrot, and
  the robot's heading error against the path tangent there (see :func:`along_path`);
* saturation shares: the fraction of samples with a voltage at the supply limit, and with a
  wheel-speed reference at the FBL limit;
* electrical energy: ``sum_j int (R_a i_j^2 + K_e N omega_j i_j) dt`` — the power the armatures
  take (copper loss plus mechanical power), ``energy_drawn_j`` counting only positive power
  (no regeneration).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np
from scipy.spatial import cKDTree

from .params import RobotParams


def cross_track_distances(polyline: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Distance from each point (m, 2) to the polyline (n, 2) [m]."""
    polyline = np.asarray(polyline, dtype=float)
    points = np.asarray(points, dtype=float)
    if len(polyline) == 1:
        return np.hypot(*(points - polyline[0]).T)
    _, nearest = cKDTree(polyline).query(points)
    nearest = np.minimum(nearest, len(polyline) - 1)  # no neighbour found: index n
    best = np.full(len(points), np.inf)
    for offset in (-1, 0):  # the two segments at the nearest vertex
        k = np.clip(nearest + offset, 0, len(polyline) - 2)
        a, b = polyline[k], polyline[k + 1]
        ab = b - a
        length2 = np.einsum("ij,ij->i", ab, ab)
        s = np.where(length2 > 0, np.einsum("ij,ij->i", points - a, ab) / np.where(
            length2 > 0, length2, 1.0), 0.0)
        foot = a + np.clip(s, 0.0, 1.0)[:, None] * ab
        best = np.minimum(best, np.hypot(*(points - foot).T))
    return best


LAG_WINDOW_S = 3.0  # how far behind the carrot a projection onto the path is looked for


def along_path(series: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(lag [m], heading error [rad]) of the robot against the carrot's trace: the arc length
    from the robot's projection on the path to the carrot, and the robot's heading against the
    path tangent there. The projection is searched among the trace points of the last
    ``LAG_WINDOW_S`` (so a self-crossing path is not confused)."""
    t = np.asarray(series["t"], dtype=float)
    trace = np.column_stack([series["x_ref"], series["y_ref"]]).astype(float)
    robot = np.column_stack([series["x"], series["y"]]).astype(float)
    n = len(t)
    if n < 2:
        return np.zeros(n), np.zeros(n)
    arc = np.concatenate(([0.0], np.cumsum(np.hypot(*np.diff(trace, axis=0).T))))
    step = np.diff(trace, axis=0)
    tangent = np.arctan2(step[:, 1], step[:, 0])
    tangent = np.concatenate((tangent, tangent[-1:]))
    moving = np.concatenate((np.hypot(*step.T) > 0, [False]))
    # carry the last tangent over samples where the carrot stood still
    idx = np.maximum.accumulate(np.where(moving, np.arange(n), 0))
    tangent = tangent[idx]
    window = max(int(LAG_WINDOW_S / max(np.median(np.diff(t)), 1e-9)), 1)
    k_near = min(16, n)
    _, cand = cKDTree(trace).query(robot, k=k_near)
    cand = np.atleast_2d(cand)
    found = cand < n  # cKDTree gives index n where it found no neighbour
    cand = np.where(found, cand, 0)
    own = np.arange(n)[:, None]
    ok = found & (cand <= own) & (cand >= own - window)
    dist = np.where(ok, np.hypot(*(trace[cand] - robot[:, None, :]).transpose(2, 0, 1)), np.inf)
    best = np.where(np.isfinite(dist.min(axis=1)), cand[np.arange(n), dist.argmin(axis=1)],
                    np.arange(n))
    lag = arc - arc[best]
    heading = np.abs(np.angle(np.exp(1j * (np.asarray(series["theta"], float) - tangent[best]))))
    return lag, heading


def _rms(x: np.ndarray) -> float:
    return float(math.sqrt(np.mean(np.square(x)))) if len(x) else math.nan


def _max_abs(x: np.ndarray) -> float:
    return float(np.max(np.abs(x))) if len(x) else math.nan


def carrot_trace(series: Mapping[str, np.ndarray]) -> np.ndarray:
    """The geometric path as the carrot traced it during the run, an (n, 2) polyline (points
    where the carrot stood still are dropped)."""
    pts = np.column_stack([series["x_ref"], series["y_ref"]]).astype(float)
    if len(pts) < 2:
        return pts
    moved = np.concatenate(([True], np.any(np.diff(pts, axis=0) != 0.0, axis=1)))
    return pts[moved]


def tracking_metrics(series: Mapping[str, np.ndarray], robot: RobotParams,
                     wheel_speed_limit: float, polyline: np.ndarray | None = None
                     ) -> dict[str, float]:
    """The metrics of one run (see the module docstring). Cross-track distances are to
    ``polyline``, by default the carrot's own trace in the series, so a run's CSV, its bag and
    the live run give the same numbers."""
    t = np.asarray(series["t"], dtype=float)
    m = robot.motor
    dt = np.diff(t, append=t[-1] + (t[-1] - t[-2] if len(t) > 1 else 0.0))
    # Samples without a carrot (an open-loop run: NaN references) have no path to compare
    # with; with none at all the path metrics are NaN ("undefined", null in JSON).
    has_ref = np.isfinite(np.asarray(series["x_ref"], float)) & np.isfinite(
        np.asarray(series["y_ref"], float))
    tracked = series if has_ref.all() else {k: np.asarray(v)[has_ref] for k, v in series.items()}
    line = carrot_trace(tracked) if polyline is None else polyline
    robot_xy = np.column_stack([tracked["x"], tracked["y"]])
    xt = cross_track_distances(line, robot_xy) if len(line) and len(robot_xy) else np.empty(0)
    lag, heading = along_path(tracked)
    u_peak = np.maximum(np.abs(series["u_r"]), np.abs(series["u_l"]))
    ref_peak = np.maximum(np.abs(series["omega_r_ref"]), np.abs(series["omega_l_ref"]))
    power = np.zeros_like(t)
    drawn = np.zeros_like(t)
    for side in ("r", "l"):
        i = np.asarray(series[f"i_{side}"], dtype=float)
        w_motor = m.gear_ratio * np.asarray(series[f"omega_{side}"], dtype=float)
        p = m.armature_resistance * i * i + m.back_emf_constant * w_motor * i
        power += p
        drawn += np.maximum(p, 0.0)
    return {
        "duration_s": float(t[-1] - t[0]) if len(t) else 0.0,
        "samples": int(len(t)),
        "e_l_rms_m": _rms(series["e_l"]),
        "e_l_max_m": _max_abs(series["e_l"]),
        "e_theta_rms_rad": _rms(series["e_theta"]),
        "e_theta_max_rad": _max_abs(series["e_theta"]),
        "cross_track_rms_m": _rms(xt),
        "cross_track_max_m": _max_abs(xt),
        "along_lag_rms_m": _rms(lag),
        "heading_error_max_rad": _max_abs(heading),
        "voltage_saturation_share": float(np.mean(u_peak >= m.supply_voltage * (1 - 1e-9))),
        "reference_saturation_share": float(np.mean(ref_peak >= wheel_speed_limit * (1 - 1e-9))),
        "energy_j": float(np.sum(power * dt)),
        "energy_drawn_j": float(np.sum(drawn * dt)),
    }


def format_metrics(metrics: Mapping[str, float]) -> str:
    """One aligned ``name  value`` line per metric."""
    width = max(map(len, metrics))
    return "\n".join(f"{k:<{width}}  {v:.6g}" if isinstance(v, float) else f"{k:<{width}}  {v}"
                     for k, v in metrics.items())
