"""The wheel odometry's drift in a recorded run (no ROS): ``wheel_odom`` (diff_drive's or
sim_plant's dead reckoning) against ``odom`` (sim_plant's truth), paired by header stamp,
aligned at the first common sample (``odometry.relative_drift``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from wmr_control.model.odometry import relative_drift
from wmr_control.model.plant import yaw_from_quaternion
from wmr_control.storage.bag import BagError, MessageStream, bag_topics

ODOMETRY = "nav_msgs/msg/Odometry"


def _topic(topics: dict[str, tuple[str, int]], name: str, namespace: str | None) -> str | None:
    prefix = "/" + namespace.strip("/") + "/" if namespace else None
    found = [t for t, (ty, _) in topics.items() if t.rsplit("/", 1)[-1] == name
             and ty == ODOMETRY and (prefix is None or t == prefix + name)]
    if len(found) > 1:
        raise BagError(f"several '{name}' topics ({', '.join(found)}): choose one with "
                       "--namespace")
    return found[0] if found else None


def has_topic(path: str | Path, name: str, namespace: str | None = None) -> bool:
    """Whether the bag holds a topic ``name`` (last name segment) in ``namespace``."""
    prefix = "/" + namespace.strip("/") + "/" if namespace else None
    return any(t.rsplit("/", 1)[-1] == name and (prefix is None or t == prefix + name)
               for t in bag_topics(path))


def bag_drift(path: str | Path, namespace: str | None = None) -> dict[str, float] | None:
    """The drift metrics of ``wheel_odom`` against ``odom`` in the bag, or None when the bag
    has no ``wheel_odom`` message (a run without the base; a recorder that saw a publisher
    of it come and go records the topic with none). BagError when they share no stamps."""
    topics = bag_topics(path)
    truth_topic, wheel_topic = (_topic(topics, n, namespace) for n in ("odom", "wheel_odom"))
    if wheel_topic is None or truth_topic is None:
        return None
    poses: dict[str, dict[int, tuple[float, float, float]]] = {truth_topic: {},
                                                                wheel_topic: {}}
    stream = MessageStream(path, list(poses))
    for topic, _, _, _, msg in stream:
        p, q = msg.pose.pose.position, msg.pose.pose.orientation
        stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        poses[topic][stamp] = (p.x, p.y, yaw_from_quaternion(q.x, q.y, q.z, q.w))
    if (damage := stream.damage()) is not None:
        raise BagError(damage)
    truth, wheel = poses[truth_topic], poses[wheel_topic]
    if not wheel:
        return None
    common = sorted(set(truth) & set(wheel))
    if len(common) < 2:
        raise BagError(f"{path}: {wheel_topic} and {truth_topic} share fewer than 2 stamps")
    a = np.array([truth[k] for k in common])
    b = np.array([wheel[k] for k in common])
    if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
        raise BagError(f"{path}: {wheel_topic} or {truth_topic} is not finite")
    return {**relative_drift(a, b), "wheel_odom_samples": len(common),
            "distance_m": float(np.sum(np.hypot(np.diff(a[:, 0]), np.diff(a[:, 1]))))}
