"""Time series of a run from the graph's signals (no ROS): the :data:`COLUMNS` of a batch run.

Each signal (carrot, pose, errors, references, wheels, voltages) arrives as stamped samples.
Rows are built at the stamps of the pose (odometry); every other signal contributes its latest
sample at or before that stamp (zero-order hold). In lockstep all stamps coincide and the rows
are exactly the batch loop's; in real time the hold gives the value the robot was acting on.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from wmr_control.base.wheels import wheel_pair
from wmr_control.model.plant import (
    yaw_from_quaternion,
)
from wmr_control.model.robot import RobotParams
from wmr_control.storage.errors import BagError

#: One row per inner-loop step (wheel speeds at the wheel [rad/s], voltages [V], currents [A]).
COLUMNS = ("t", "x", "y", "theta", "x_ref", "y_ref", "vx_ref", "vy_ref", "e_l", "e_theta",
           "omega_r_ref", "omega_l_ref", "omega_r", "omega_l", "u_r", "u_l", "i_r", "i_l",
           "singular", "ref_limited")

#: The columns each signal supplies.
PARTS: dict[str, tuple[str, ...]] = {
    "pose": ("x", "y", "theta"),
    "carrot": ("x_ref", "y_ref", "vx_ref", "vy_ref"),
    "errors": ("e_l", "e_theta", "singular", "ref_limited"),
    "refs": ("omega_r_ref", "omega_l_ref"),
    "wheels": ("omega_r", "omega_l", "i_r", "i_l"),
    "voltage": ("u_r", "u_l"),
}
assert sorted(c for cols in PARTS.values() for c in cols) == sorted(set(COLUMNS) - {"t"})


def error_flags(singular: bool, limited: bool) -> float:
    """``tracking_error.z``: 1 if eq. 13 was regularised, + 2 if the references were limited."""
    return float(singular) + 2.0 * float(limited)


def _stamp(msg: Any) -> float:
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def _sample(topic: str, msg: Any, to_amps: float) -> tuple[str, tuple[float, ...]] | None:
    if topic in ("odom", "carrot"):
        p, q, v = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
        if topic == "odom":
            return "pose", (p.x, p.y, yaw_from_quaternion(q.x, q.y, q.z, q.w))
        return "carrot", (p.x, p.y, v.linear.x, v.linear.y)
    if topic == "tracking_error":
        flags = int(round(msg.vector.z))
        return "errors", (msg.vector.x, msg.vector.y, float(flags & 1), float(flags >> 1 & 1))
    field = "effort" if topic == "motor_voltage" else "velocity"
    values, problem = wheel_pair(msg.name, getattr(msg, field), field)
    if problem is not None:
        return None
    if topic == "wheel_speed_ref":
        return "refs", values
    if topic == "motor_voltage":
        return "voltage", values
    torque, problem = wheel_pair(msg.name, msg.effort, "effort")
    if problem is not None:
        return None
    return "wheels", (*values, torque[0] * to_amps, torque[1] * to_amps)


#: The graph topics a run's series is made of (relative names).
SIGNAL_TOPICS = ("odom", "carrot", "tracking_error", "wheel_speed_ref", "joint_states",
                 "motor_voltage")
# (storage.bag.RUN_TOPICS holds the bag's type of each of them: tested equal)


class SeriesBuilder:
    """Collects stamped samples per signal and resamples them onto the pose stamps."""

    def __init__(self) -> None:
        self._samples: dict[str, list[tuple[float, tuple[float, ...]]]] = {p: [] for p in PARTS}

    def add(self, part: str, t: float, values: tuple[float, ...]) -> None:
        if len(values) != len(PARTS[part]):
            raise ValueError(f"{part}: expected {len(PARTS[part])} values, got {len(values)}")
        self._samples[part].append((t, tuple(values)))

    def count(self, part: str) -> int:
        return len(self._samples[part])

    def stamps(self, part: str) -> np.ndarray:
        """The stamps [s] of the samples of ``part`` received so far, in arrival order."""
        return np.array([t for t, _ in self._samples[part]], dtype=float)

    def add_message(self, topic: str, msg: Any, to_amps: float) -> None:
        """A graph message (rclpy or rosbags: the same field names) on one of
        ``SIGNAL_TOPICS``; ``to_amps`` turns joint effort (wheel torque) into armature current.
        Messages without both wheel joints are skipped."""
        sample = _sample(topic, msg, to_amps)
        if sample is not None:
            self.add(sample[0], _stamp(msg), sample[1])

    def series(self) -> dict[str, np.ndarray]:
        """``{column: array}`` at the pose stamps from the first one every signal covers."""
        return resample(self._samples)


def resample(samples: Mapping[str, list[tuple[float, tuple[float, ...]]]]) -> dict[str, np.ndarray]:
    """Zero-order-hold resampling of every signal onto the (sorted, unique) pose stamps."""
    arrays = {}
    for part, rows in samples.items():
        rows = sorted(rows, key=lambda r: r[0])
        t = np.array([r[0] for r in rows], dtype=float)
        v = np.array([r[1] for r in rows], dtype=float).reshape(len(rows), len(PARTS[part]))
        arrays[part] = (t, v)
    base_t, _ = arrays["pose"]
    base_t, first = np.unique(base_t, return_index=True)
    if len(base_t) == 0:
        return {c: np.empty(0) for c in COLUMNS}
    start = max(t[0] if len(t) else np.inf for t, _ in arrays.values())
    keep = base_t >= start
    times = base_t[keep]
    out: dict[str, np.ndarray] = {"t": times}
    for part, (t, v) in arrays.items():
        if part == "pose":
            values = v[first[keep]]  # rows are sorted by time above
        else:
            # the last sample at or before each row time
            idx = np.searchsorted(t, times, side="right") - 1
            values = v[idx] if len(times) else np.empty((0, len(PARTS[part])))
        for j, column in enumerate(PARTS[part]):
            out[column] = values[:, j]
    return {c: out[c] for c in COLUMNS}


def write_csv(path: str | Path, series: Mapping[str, np.ndarray]) -> None:
    """One row per sample, the ``COLUMNS`` in order, with a header line."""
    data = np.column_stack([series[c] for c in COLUMNS])
    np.savetxt(path, data, delimiter=",", header=",".join(COLUMNS), comments="", fmt="%.17g")


def read_csv(path: str | Path) -> dict[str, np.ndarray]:
    """A series written by :func:`write_csv` (or ``wmr simulate --csv``); ValueError if the
    file is not one."""
    path = Path(path)
    try:
        with path.open() as f:
            header = f.readline().strip().split(",")
    except OSError as exc:
        raise ValueError(f"{path}: cannot read: {exc.strerror}") from None
    missing = [c for c in COLUMNS if c not in header]
    if missing:
        raise ValueError(f"{path}: not a wmr_control time series (missing {', '.join(missing)})")
    try:
        data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    except ValueError as exc:
        raise ValueError(f"{path}: malformed CSV: {exc}") from None
    return {c: data[:, header.index(c)] for c in COLUMNS}



def bag_series(path: str | Path, robot: RobotParams, namespace: str | None = None
               ) -> dict[str, np.ndarray]:
    """The run in a bag as the :data:`COLUMNS` time series (header stamps, not bag times)."""
    from wmr_control.storage.bag import MessageStream, run_topics  # rosbags: when a bag is read

    topics = run_topics(path, namespace)
    by_topic = {v: k for k, v in topics.items()}
    to_amps = 1.0 / (robot.motor.gear_ratio * robot.motor.torque_constant)
    builder = SeriesBuilder()
    stream = MessageStream(path, topics.values())
    for topic, _, _, _, msg in stream:
        builder.add_message(by_topic[topic], msg, to_amps)
    if (damage := stream.damage()) is not None:
        raise BagError(damage)
    series = builder.series()
    if len(series["t"]) < 2:
        raise BagError(f"{path}: the run's topics hold too few aligned samples to analyse")
    for column, values in series.items():
        if not np.all(np.isfinite(values)):
            raise BagError(f"{path}: the bag is damaged: {column} is not finite in "
                           f"{int(np.sum(~np.isfinite(values)))} samples")
    return series
