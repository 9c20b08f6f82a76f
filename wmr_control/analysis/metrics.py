"""Tracking metrics from a time series (a simulation's rows, a CSV, later a bag).

Inputs are the ``analysis.series.COLUMNS`` series; nothing here needs the simulator, so the
same numbers come out of any source of the same signals:

* ``e_l`` (eq. 8, ``d - rho``) and ``e_theta``: RMS and max of the magnitude;
* cross-track distance: the lateral distance from the robot's reference point R to the
  geometric path (a polyline, by default the carrot's trace: the path as it was run, sampled
  every control step); behind the path's start and past its end, against the path's tangent
  line there (:func:`cross_track_distances`);
* along-path lag: the arc length from the robot's projection on the path to the carrot, and
  the robot's heading error against the path tangent there (see :func:`along_path`);
* saturation shares: the fraction of samples with a voltage at the PID's output clamp
  (``pid.voltage_limit``, at most the supply), with a wheel-speed reference at the FBL limit,
  and with references the limiter changed (the ``ref_limited`` flag: at the limit, or the
  catch-up cut below it, ``fbl.limit_catch_up_first``);
* the median of ``|e_l|`` (a steady figure that a few transient samples do not move);
* every figure above over the whole run and, suffixed ``_settled``, from ``settle`` seconds on
  (``SETTLE_S`` by default; ``wmr sweep --settle`` sets it);
* electrical energy, one definition with the plant's (``plant.DynamicPlant.energy``): the
  energy the armatures take, ``sum_j int u_a,j i_j dt``. With ``u_a = R_a i + L_a di/dt +
  K_e N omega`` that is ``sum_j int (R_a i_j^2 + K_e N omega_j i_j) dt`` (copper loss plus
  mechanical power) plus the inductance's ``L_a i^2 / 2``, which returns. The plant integrates
  it on its own steps; here it is summed from the samples (what a CSV or a bag holds), which
  misses current changes within a control step: within 0.3 % on the default runs, up to 2 %
  where the voltage saturates. ``energy_drawn_j`` counts only positive power (no
  regeneration).
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from wmr_control.analysis import SETTLE_S
from wmr_control.analysis.nearest import segment_distances, windowed_nearest
from wmr_control.model.robot import RobotParams

CLOSED_M = 1e-9  # m: a polyline whose ends are this close is closed


def cross_track_distances(polyline: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Lateral distance from each point (m, 2) to the path, a polyline (n, 2) [m]: to the
    nearest segment, with the first segment extended backwards and the last forwards as
    lines (up to ``nearest.EXTENSION_M``), so a robot behind the path's start (or past its
    end) is measured against the path's tangent line there (its lateral offset), not as a
    distance to the end point. A closed polyline has no such lines. Exact (every segment is a
    candidate), in one compiled pass (``analysis.nearest``)."""
    polyline = np.asarray(polyline, dtype=float)
    points = np.ascontiguousarray(points, dtype=float).reshape(-1, 2)
    if not np.all(np.isfinite(polyline)):
        raise ValueError("cross_track_distances: the path's vertices must be finite")
    if len(polyline) > 1:  # repeated vertices (or a step too short to square) have no direction
        step = np.diff(polyline, axis=0)
        keep = np.concatenate(([True], np.einsum("ij,ij->i", step, step) > 0.0))
        polyline = polyline[keep]
    if len(polyline) == 1:  # a lone point has no lateral direction: no cross-track error
        return np.full(len(points), np.nan)
    closed = float(np.hypot(*(polyline[0] - polyline[-1]))) <= CLOSED_M
    return segment_distances(np.ascontiguousarray(polyline), points, not closed)


LAG_WINDOW_S = 3.0  # how far behind the carrot a projection onto the path is looked for
LAG_CROWD = 16  # this many trace points from elsewhere nearer than the window's: no projection


def along_path(series: Mapping[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(lag [m], heading error [rad]) of the robot against the carrot's trace: the arc length
    from the robot's projection on the path to the carrot, and the robot's heading against the
    path tangent there. The projection is searched among the trace points of the last
    ``LAG_WINDOW_S`` (so a self-crossing path is not confused); where ``LAG_CROWD`` trace
    points from outside that window are nearer than its nearest (the robot at a crossing, or
    off the path beside a later part of it), none is taken: lag 0, the carrot's own tangent.
    The nearest is exact (``analysis.nearest``, one compiled pass)."""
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
    best = windowed_nearest(np.ascontiguousarray(trace), np.ascontiguousarray(robot), window,
                            LAG_CROWD)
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


def metric_problem(name: str, duration: float, settle: float = SETTLE_S) -> str | None:
    """Why metric ``name`` is undefined for a run of ``duration`` seconds (a ``_settled``
    figure of a run that ends before ``settle``: no sample from then on), or None: refused up
    front rather than reported as NaN with exit 0."""
    if "_settled" in name and not duration >= settle:
        whole = name.replace("_settled", "")
        return (f"{name} is measured from {settle:g} s on: undefined for a {duration:g} s run "
                f"(a longer --duration, or a whole-run metric such as {whole})")
    return None


FIGURE_SERIES = ("e_l", "e_theta", "ref_limited")  # what _path_figures reads of the series


def _path_figures(series: Mapping[str, np.ndarray], xt: np.ndarray, lag: np.ndarray,
                  heading: np.ndarray, u_peak: np.ndarray, ref_peak: np.ndarray,
                  voltage_limit: float, wheel_speed_limit: float, suffix: str
                  ) -> dict[str, float]:
    limited = series.get("ref_limited")
    return {
        f"e_l_rms{suffix}_m": _rms(series["e_l"]),
        f"e_l_max{suffix}_m": _max_abs(series["e_l"]),
        f"e_l_median{suffix}_m": _median_abs(series["e_l"]),
        f"e_theta_rms{suffix}_rad": _rms(series["e_theta"]),
        f"e_theta_max{suffix}_rad": _max_abs(series["e_theta"]),
        f"cross_track_rms{suffix}_m": _rms(xt),
        f"cross_track_max{suffix}_m": _max_abs(xt),
        f"along_lag_rms{suffix}_m": _rms(lag),
        f"heading_error_max{suffix}_rad": _max_abs(heading),
        f"voltage_saturation_share{suffix}": _share(u_peak >= voltage_limit * (1 - 1e-9)),
        f"reference_saturation_share{suffix}": _share(ref_peak >= wheel_speed_limit * (1 - 1e-9)),
        f"reference_limited_share{suffix}": (
            math.nan if limited is None else _share(np.asarray(limited, float) != 0.0)),
    }


def _median_abs(x: np.ndarray) -> float:
    return float(np.median(np.abs(x))) if len(x) else math.nan


def _share(flags: np.ndarray) -> float:
    return float(np.mean(flags)) if len(flags) else math.nan


def electrical_power(series: Mapping[str, np.ndarray], robot: RobotParams) -> np.ndarray:
    """Per-sample electrical power into both armatures [W], ``sum_j (R_a i_j^2 + K_e N omega_j
    i_j)``: copper loss plus the mechanical power of the back-EMF (the energy stored in the
    inductance, ``L_a i^2 / 2``, comes back and is left out)."""
    m = robot.motor
    power = np.zeros(len(series["t"]))
    for side in ("r", "l"):
        i = np.asarray(series[f"i_{side}"], dtype=float)
        w_motor = m.gear_ratio * np.asarray(series[f"omega_{side}"], dtype=float)
        power += m.armature_resistance * i * i + m.back_emf_constant * w_motor * i
    return power


def tracking_metrics(series: Mapping[str, np.ndarray], robot: RobotParams,
                     wheel_speed_limit: float, polyline: np.ndarray | None = None,
                     voltage_limit: float | None = None, settle: float = SETTLE_S
                     ) -> dict[str, float]:
    """The metrics of one run (see the module docstring), over the whole run and, suffixed
    ``_settled``, from ``settle`` seconds on. Cross-track distances are to ``polyline``, by
    default the carrot's own trace in the series, so a run's CSV, its bag and the live run give
    the same numbers. The voltage saturation share counts samples at ``voltage_limit``, the
    PID's output clamp (``PidParams.output_limit``; default the supply)."""
    t = np.asarray(series["t"], dtype=float)
    m = robot.motor
    limit = m.supply_voltage if voltage_limit is None else voltage_limit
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
    u_peak = np.maximum(np.abs(tracked["u_r"]), np.abs(tracked["u_l"]))
    ref_peak = np.maximum(np.abs(tracked["omega_r_ref"]), np.abs(tracked["omega_l_ref"]))
    power = electrical_power(series, robot)
    t_tracked = np.asarray(tracked["t"], dtype=float)
    late = t_tracked >= (t[0] if len(t) else 0.0) + settle
    settled = {k: np.asarray(tracked[k])[late] for k in FIGURE_SERIES if k in tracked}
    arrays = (xt, lag, heading, u_peak, ref_peak)
    return {
        "duration_s": float(t[-1] - t[0]) if len(t) else 0.0,
        "samples": int(len(t)),
        **_path_figures(tracked, *arrays, limit, wheel_speed_limit, ""),
        "settle_s": float(settle),
        **_path_figures(settled, *(a[late] for a in arrays), limit, wheel_speed_limit,
                        "_settled"),
        "energy_j": float(np.sum(power * dt)),
        "energy_drawn_j": float(np.sum(np.maximum(power, 0.0) * dt)),
    }


#: what a run whose wheels slip (or whose controllers see the wheel odometry) adds to its
#: metrics, in order: ``sim.loop.run_metrics``'s slip energy, then :func:`odometry_metrics`
SLIP_METRICS = ("slip_energy_j", "wheel_odom_drift_m", "wheel_odom_drift_max_m",
                "wheel_odom_heading_drift_rad", "wheel_odom_drift_per_m", "distance_m",
                "wheel_odom_distance_m")


def odometry_metrics(series: Mapping[str, np.ndarray], robot: RobotParams
                     ) -> dict[str, float]:
    """The wheel odometry's drift against the truth: the series' wheel speeds (``omega_r``,
    ``omega_l``) turned into wheel angles and dead-reckoned as the nodes' ``WheelOdometry``
    does (``model.odometry.dead_reckon``) from the first pose, against ``x``, ``y``,
    ``theta`` (``relative_drift``); and the distance each travelled [m] (on a slippery floor
    wheels spinning under traction make the odometry's the longer, sliding in turns or
    braking the shorter)."""
    from wmr_control.model.odometry import dead_reckon, relative_drift, wheel_angles
    from wmr_control.model.plant import Pose

    t = np.asarray(series["t"], dtype=float)
    truth = np.column_stack([series["x"], series["y"], series["theta"]]).astype(float)
    c = robot.chassis
    odom = dead_reckon(np.round(t * 1e9).astype(np.int64),
                       wheel_angles(t, series["omega_r"]), wheel_angles(t, series["omega_l"]),
                       c.wheel_radius, c.track_width, Pose(*truth[0]))

    def travelled(poses: np.ndarray) -> float:
        return float(np.sum(np.hypot(np.diff(poses[:, 0]), np.diff(poses[:, 1]))))

    return {**relative_drift(truth, odom), "distance_m": travelled(truth),
            "wheel_odom_distance_m": travelled(odom)}


def format_metrics(metrics: Mapping[str, float]) -> str:
    """One aligned ``name  value`` line per metric."""
    width = max(map(len, metrics))
    return "\n".join(f"{k:<{width}}  {v:.6g}" if isinstance(v, float) else f"{k:<{width}}  {v}"
                     for k, v in metrics.items())
