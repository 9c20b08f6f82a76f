"""rosbag2 bags without ROS (the ``rosbags`` library): writing serialized messages, reading a
run back as the ``loop.COLUMNS`` time series, and clear errors for bags that are not usable.

The bags are what Jazzy's ``ros2 bag record`` writes: metadata version 9, MCAP (default) or
sqlite3 storage, each topic with its offered QoS profiles and its type description hash.
"""

from __future__ import annotations

import shutil
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import Reader, StoragePlugin, Writer
from rosbags.typesys import Stores, get_typestore

from .params import RobotParams
from .series import SIGNAL_TOPICS, SeriesBuilder

#: What the graph publishes (relative names), recorded by default, and /clock when present.
GRAPH_TOPICS = ("odom", "joint_states", "motor_voltage", "carrot", "path", "wheel_speed_ref",
                "tracking_error", "cmd_vel")
CLOCK_TOPIC = "/clock"
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
PARAMETERS_KEY = "wmr_control.parameters"  # custom_data entry: the run's parameters (YAML)

_ODOM, _JOINTS = "nav_msgs/msg/Odometry", "sensor_msgs/msg/JointState"
_VECTOR = "geometry_msgs/msg/Vector3Stamped"
#: The run's signals (``series.SIGNAL_TOPICS``) with their message types.
RUN_TOPICS = {"odom": _ODOM, "carrot": _ODOM, "tracking_error": _VECTOR,
              "wheel_speed_ref": _JOINTS, "joint_states": _JOINTS, "motor_voltage": _JOINTS}


assert tuple(RUN_TOPICS) == SIGNAL_TOPICS


class BagError(Exception):
    """A bag that cannot be used; the message says why in one line."""


@lru_cache(maxsize=1)
def typestore() -> Any:
    """Message definitions of ROS 2 Jazzy (``Stores.LATEST`` is Kilted)."""
    return get_typestore(Stores.ROS2_JAZZY)


# Writing -------------------------------------------------------------------------------------

@dataclass(frozen=True)
class QosSpec:
    """A publisher's offered QoS as a bag keeps it; names as rclpy's enums, lower case, and
    durations in nanoseconds (0 = unset)."""

    reliability: str = "reliable"
    durability: str = "volatile"
    history: str = "keep_last"
    depth: int = 10
    liveliness: str = "automatic"
    deadline_ns: int = 0
    lifespan_ns: int = 0
    liveliness_lease_ns: int = 0

    def to_rosbags(self) -> Qos:
        def time(ns: int) -> QosTime:
            return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)

        return Qos(QosHistory[self.history.upper()], self.depth,
                   QosReliability[self.reliability.upper()],
                   QosDurability[self.durability.upper()], time(self.deadline_ns),
                   time(self.lifespan_ns), QosLiveliness[self.liveliness.upper()],
                   time(self.liveliness_lease_ns), False)


def prepare_output(path: str | Path, overwrite: bool) -> Path:
    """Check a new bag's path: refuse an existing one unless ``overwrite`` (and then only a
    bag or an empty folder is removed, never anything else)."""
    path = Path(path)
    if not path.exists():
        return path
    if not overwrite:
        raise BagError(f"{path} exists already (use --overwrite to replace it)")
    if path.is_dir() and ((path / "metadata.yaml").exists() or not any(path.iterdir())):
        shutil.rmtree(path)
        return path
    raise BagError(f"{path} exists and is not a bag: not overwriting it")


class BagRecorder:
    """A new bag that serialized messages are written into as they come."""

    def __init__(self, path: str | Path, storage: str = "mcap", overwrite: bool = False,
                 custom_data: Mapping[str, str] | None = None) -> None:
        if storage not in STORAGES:
            raise BagError(f"unknown storage {storage!r} (choose from {', '.join(STORAGES)})")
        self.path = prepare_output(path, overwrite)
        self._writer = Writer(self.path, version=9, storage_plugin=STORAGES[storage])
        for key, value in (custom_data or {}).items():
            self._writer.set_custom_data(key, value)
        self._writer.open()
        self._connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self.closed = False

    def has_topic(self, topic: str) -> bool:
        return topic in self._connections

    def add_topic(self, topic: str, msgtype: str, qos: Iterable[QosSpec] = (),
                  type_hash: str | None = None) -> None:
        """Register a topic; ``type_hash`` (RIHS01) is checked against Jazzy's definition."""
        store = typestore()
        if msgtype not in store.types:
            raise BagError(f"{topic}: message type {msgtype} is not a ROS 2 Jazzy type known "
                           "to rosbags")
        expected = store.hash_rihs01(msgtype)
        if type_hash and type_hash != expected:
            raise BagError(f"{topic}: the publisher's {msgtype} hash {type_hash} differs from "
                           f"Jazzy's {expected}")
        self._connections[topic] = self._writer.add_connection(
            topic, msgtype, typestore=store, offered_qos_profiles=[q.to_rosbags() for q in qos])
        self.counts[topic] = 0

    def write(self, topic: str, t_ns: int, data: bytes) -> None:
        self._writer.write(self._connections[topic], t_ns, data)
        self.counts[topic] += 1

    def close(self) -> None:
        """Write the metadata: the bag is complete and readable from here on."""
        if not self.closed:
            self._writer.close()
            self.closed = True


# Reading -------------------------------------------------------------------------------------

def _open(path: str | Path) -> Reader:
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    if path.is_dir() and not (path / "metadata.yaml").exists():
        raise BagError(f"{path}: not a rosbag2 bag (no metadata.yaml)")
    try:
        reader = Reader(path)
        reader.open()
    except Exception as exc:  # rosbags raises several kinds for broken files
        raise BagError(f"{path}: cannot open the bag: {_one_line(exc)}") from None
    return reader


def _one_line(exc: Exception) -> str:
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__


def bag_topics(path: str | Path) -> dict[str, tuple[str, int]]:
    """``{topic: (type, message count)}``."""
    reader = _open(path)
    try:
        return {t: (info.msgtype or "", info.msgcount) for t, info in reader.topics.items()}
    finally:
        reader.close()


def topic_qos(path: str | Path) -> dict[str, list[QosSpec]]:
    """The offered QoS profiles each topic was recorded with."""
    reader = _open(path)
    try:
        out: dict[str, list[QosSpec]] = {}
        for conn in reader.connections:
            profiles = getattr(conn.ext, "offered_qos_profiles", None) or []
            out[conn.topic] = [QosSpec(
                reliability=q.reliability.name.lower(), durability=q.durability.name.lower(),
                history=q.history.name.lower(), depth=q.depth,
                liveliness=q.liveliness.name.lower(),
                deadline_ns=q.deadline.sec * 1_000_000_000 + q.deadline.nsec,
                lifespan_ns=q.lifespan.sec * 1_000_000_000 + q.lifespan.nsec,
                liveliness_lease_ns=(q.liveliness_lease_duration.sec * 1_000_000_000
                                     + q.liveliness_lease_duration.nsec))
                for q in profiles]
        return out
    finally:
        reader.close()


def raw_messages(path: str | Path, topics: Iterable[str] | None = None
                 ) -> Iterator[tuple[str, str, int, bytes]]:
    """``(topic, type, bag time [ns], serialized message)`` in bag-time order."""
    reader = _open(path)
    try:
        wanted = set(topics) if topics is not None else None
        conns = [c for c in reader.connections if wanted is None or c.topic in wanted]
        if wanted is not None and not conns:
            return
        try:
            for conn, t_ns, raw in reader.messages(connections=conns):
                yield conn.topic, conn.msgtype, t_ns, bytes(raw)
        except Exception as exc:
            raise BagError(f"{path}: the bag is damaged or truncated: {_one_line(exc)}") from None
    finally:
        reader.close()


def custom_data(path: str | Path) -> dict[str, str]:
    meta = Path(path) / "metadata.yaml"
    try:
        info = yaml.safe_load(meta.read_text())["rosbag2_bagfile_information"]
    except (OSError, yaml.YAMLError, KeyError, TypeError):
        return {}
    return dict(info.get("custom_data") or {})


def run_topics(path: str | Path, namespace: str | None = None) -> dict[str, str]:
    """The bag topic of each run signal (``odom`` -> ``/robot1/odom``), checked for type."""
    topics = bag_topics(path)
    found: dict[str, str] = {}
    prefix = "/" + namespace.strip("/") + "/" if namespace else None
    for name, msgtype in RUN_TOPICS.items():
        matches = [t for t, (ty, _) in topics.items() if t.rsplit("/", 1)[-1] == name
                   and (prefix is None or t == prefix + name)]
        if not matches:
            raise BagError(f"{path}: not a wmr_control run: no '{name}' topic "
                           f"(topics: {', '.join(sorted(topics)) or 'none'})")
        if len(matches) > 1:
            raise BagError(f"{path}: several '{name}' topics ({', '.join(matches)}): "
                           "choose one with --namespace")
        topic = matches[0]
        if topics[topic][0] != msgtype:
            raise BagError(f"{path}: {topic} is {topics[topic][0]}, expected {msgtype}")
        found[name] = topic
    return found


def bag_series(path: str | Path, robot: RobotParams, namespace: str | None = None
               ) -> dict[str, np.ndarray]:
    """The run in a bag as the ``loop.COLUMNS`` time series (header stamps, not bag times)."""
    topics = run_topics(path, namespace)
    by_topic = {v: k for k, v in topics.items()}
    store = typestore()
    to_amps = 1.0 / (robot.motor.gear_ratio * robot.motor.torque_constant)
    builder = SeriesBuilder()
    for topic, msgtype, _, raw in raw_messages(path, topics.values()):
        builder.add_message(by_topic[topic], store.deserialize_cdr(raw, msgtype), to_amps)
    series = builder.series()
    if len(series["t"]) < 2:
        raise BagError(f"{path}: the run's topics hold too few aligned samples to analyse")
    return series
