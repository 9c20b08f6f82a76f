"""rosbag2 bags without ROS (the ``rosbags`` library): writing serialized messages, reading
them back (the run's time series: ``analysis.series.bag_series``), and clear errors for bags
that are not usable.

The bags are what Jazzy's ``ros2 bag record`` writes: metadata version 9, MCAP (default) or
sqlite3 storage, each topic with its offered QoS profiles and its type description hash. What
a recorder was given is on disk at least every ``FLUSH_PERIOD_S`` (``bag_storage``), so a
recorder killed with SIGKILL, or a power cut, loses at most that; ``wmr reindex`` then makes
the bag whole again. Messages that do not deserialize are counted, never passed on as data.
"""

from __future__ import annotations

import os
import shutil
import sqlite3
import struct
import time
from collections import Counter
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import Any

import yaml
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosbags.rosbag2 import Reader, StoragePlugin

from wmr_control.storage.bag_storage import (
    FLUSH_PERIOD_S,
    MAGIC,
    RESERVE_BYTES,
    RESERVE_NAME,
    DurableWriter,
    StorageError,
    StorageSummary,
    lock_bag,
    reindex,
    sqlite_damage,
    storage_file,
    typestore,
    unlock_bag,
)
from wmr_control.storage.errors import BagError

#: What the graph publishes (relative names; /tf is global), recorded by default, and /clock
#: when present: the signals, and what Foxglove or RViz need to show the robot (/tf and
#: /tf_static, its model).
GRAPH_TOPICS = ("odom", "joint_states", "motor_voltage", "carrot", "path", "wheel_speed_ref",
                "tracking_error", "cmd_vel", "wheel_odom", "robot_description", "markers", "/tf",
                "/tf_static")
CLOCK_TOPIC = "/clock"
STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
PARAMETERS_KEY = "wmr_control.parameters"  # custom_data entry: the run's parameters (YAML)
#: What a storage write can raise: the file system's errors, and sqlite's own ("database or
#: disk is full") for the sqlite3 storage.
STORAGE_ERRORS = (OSError, sqlite3.Error)

_ODOM, _JOINTS = "nav_msgs/msg/Odometry", "sensor_msgs/msg/JointState"
_VECTOR = "geometry_msgs/msg/Vector3Stamped"
#: The run's signals (``analysis.series.SIGNAL_TOPICS``) with their message types.
RUN_TOPICS = {"odom": _ODOM, "carrot": _ODOM, "tracking_error": _VECTOR,
              "wheel_speed_ref": _JOINTS, "joint_states": _JOINTS, "motor_voltage": _JOINTS}




_STAMPED = ("std_msgs/msg/Header", "builtin_interfaces/msg/Time")


@lru_cache(maxsize=256)
def starts_with_stamp(msgtype: str) -> bool:
    """Whether ``msgtype``'s first field is a header or a time (:func:`leading_stamp_ns`)."""
    store = typestore()
    fields = store.fielddefs.get(msgtype, (None, []))[1]
    if not fields:
        return False
    kind = fields[0][1]
    return kind[0].name == "NAME" and kind[1] in _STAMPED


def leading_stamp_ns(msgtype: str, raw: bytes) -> int | None:
    """The stamp a serialized message starts with (a ``std_msgs/Header`` or a
    ``builtin_interfaces/Time`` first field, e.g. a header's or /clock's), or None."""
    if len(raw) < 12 or not starts_with_stamp(msgtype):
        return None
    sec, nsec = struct.unpack_from("<iI" if raw[1] == 1 else ">iI", raw, 4)
    return sec * 1_000_000_000 + nsec if nsec < 1_000_000_000 else None


class Resends:
    """The rule that a re-sent sample is not a new one: a message whose topic, header stamp and
    bytes equal those of the previous message on its topic is a repeat (lockstep's sim_plant
    re-sends an unanswered step every ``REPUBLISH_PERIOD`` for late joiners and lost messages,
    and the blocks answer it again: for a reader of the bag, a sample with dt = 0).

    On the wall clock a stamp of 0 also means "now" (a teleop's command re-sent to keep a
    watchdog fed, each one a new sample), so there a zero-stamped message is a repeat only if it
    also comes at the same bag time as the previous one. On simulated time (``simulated``) 0 is
    the time of step 0 like any stamp: lockstep's step 0 answered twice is one sample even when
    the second answer comes after the clock moved on. A message without a stamp is always new
    (its type has no header: nothing says which sample it is) and breaks the chain."""

    def __init__(self, simulated: bool = False) -> None:
        self.simulated = simulated
        self._last: dict[str, tuple[int, bytes]] = {}  # (bag time, bytes) per topic
        self.skipped: dict[str, int] = {}  # repeats per topic

    def repeat(self, topic: str, msgtype: str, t_ns: int, data: bytes) -> bool:
        stamp = leading_stamp_ns(msgtype, data)
        if stamp is None:
            self._last.pop(topic, None)
            return False
        last = self._last.get(topic)
        if last is not None and last[1] == data and (stamp != 0 or self.simulated
                                                     or last[0] == t_ns):
            self.skipped[topic] = self.skipped.get(topic, 0) + 1
            return True
        self._last[topic] = (t_ns, bytes(data))
        return False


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
    if path.is_dir() and ((path / "metadata.yaml").exists() or _only_bag_files(path)):
        try:
            shutil.rmtree(path)
        except OSError as exc:
            raise BagError(f"{path}: cannot remove the old bag: {_os_reason(exc)}") from None
        return path
    raise BagError(f"{path} exists and is not a bag: not overwriting it")


class BagRecorder:
    """A new bag that serialized messages are written into as they come; everything written
    is on disk within ``FLUSH_PERIOD_S`` (:meth:`write` flushes when it is due, and an idle
    owner calls :meth:`flush_if_due`). A write that fails (full or read-only file system)
    closes the bag with what was on disk and raises :class:`BagError`."""

    def __init__(self, path: str | Path, storage: str = "mcap", overwrite: bool = False,
                 custom_data: Mapping[str, str] | None = None) -> None:
        if storage not in STORAGES:
            raise BagError(f"unknown storage {storage!r} (choose from {', '.join(STORAGES)})")
        for key, value in (custom_data or {}).items():
            if not isinstance(key, str) or not isinstance(value, str):
                raise BagError(f"custom_data {key!r}: keys and values must be strings")
        self.path = prepare_output(path, overwrite)
        self._writer = DurableWriter(self.path, version=9, storage_plugin=STORAGES[storage])
        for key, value in (custom_data or {}).items():
            self._writer.set_custom_data(key, value)
        try:
            self._writer.open()
            self._lock: int | None = lock_bag(self.path)
            _write_reserve(self.path / RESERVE_NAME)
        except STORAGE_ERRORS as exc:
            self._writer.abort()
            raise BagError(f"cannot create the bag {self.path}: {_os_reason(exc)}") from None
        except StorageError as exc:
            self._writer.abort()
            raise BagError(str(exc)) from None
        self._connections: dict[str, Any] = {}
        self.counts: dict[str, int] = {}
        self.kept = 0  # messages known to be on disk
        self.closed = False
        self._next_flush = time.monotonic() + FLUSH_PERIOD_S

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
        try:
            self._connections[topic] = self._writer.add_connection(
                topic, msgtype, typestore=store,
                offered_qos_profiles=[q.to_rosbags() for q in qos])
        except STORAGE_ERRORS as exc:
            self._fail(exc)
        self.counts[topic] = 0

    def topic_type(self, topic: str) -> str:
        return self._connections[topic].msgtype

    def write(self, topic: str, t_ns: int, data: bytes) -> None:
        try:
            self._writer.write(self._connections[topic], t_ns, data)
        except STORAGE_ERRORS as exc:
            self._fail(exc)
        self.counts[topic] += 1
        if time.monotonic() >= self._next_flush:
            self.flush()

    def flush_if_due(self) -> None:
        if not self.closed and time.monotonic() >= self._next_flush:
            self.flush()

    def flush(self) -> None:
        """Put everything written so far on disk (readable after ``wmr reindex``)."""
        try:
            self._writer.flush()
        except STORAGE_ERRORS as exc:
            self._fail(exc)
        self.kept = sum(self.counts.values())
        self._next_flush = time.monotonic() + FLUSH_PERIOD_S

    def close(self) -> None:
        """Write the summary and metadata: the bag is complete and readable from here on."""
        if self.closed:
            return
        self.closed = True
        _remove_reserve(self.path)
        try:
            self._writer.close()
        except STORAGE_ERRORS as exc:
            raise BagError(self._rescue(exc)) from None
        finally:
            self._unlock()

    def _unlock(self) -> None:
        if self._lock is not None:
            unlock_bag(self._lock)
            self._lock = None

    def _fail(self, exc: Exception) -> None:
        """A write failed: finish the bag with what is on disk, then raise."""
        self.closed = True
        _remove_reserve(self.path)
        raise BagError(self._rescue(exc)) from None

    def _rescue(self, exc: Exception) -> str:
        reason = _os_reason(exc)
        self._writer.abort()
        self._unlock()
        try:
            summary = reindex(self.path)
        except (StorageError, *STORAGE_ERRORS) as again:
            return (f"{self.path}: {reason}: recording stopped; the bag could not be finished "
                    f"({again}): run `wmr reindex {self.path}` once that is fixed")
        return (f"{self.path}: {reason}: recording stopped; the bag holds the "
                f"{summary.message_count} messages written until then")


def _only_bag_files(path: Path) -> bool:
    """An empty folder, or one that holds only what a killed recorder leaves."""
    return all(p.is_file() and (p.suffix in (".mcap", ".db3") or p.name.endswith("-journal")
                                or p.name in (RESERVE_NAME, "metadata.yaml.tmp"))
               for p in path.iterdir())


def _os_reason(exc: Exception) -> str:
    return getattr(exc, "strerror", None) or str(exc) or type(exc).__name__


def _write_reserve(path: Path) -> None:
    """Room for the summary and metadata.yaml when the disk fills up while recording."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
    try:
        os.write(fd, bytes(RESERVE_BYTES))
        os.fsync(fd)
    finally:
        os.close(fd)


def _remove_reserve(bag: Path) -> None:
    try:
        (bag / RESERVE_NAME).unlink()
    except OSError:
        pass


# Reading -------------------------------------------------------------------------------------

METADATA_LIMIT = 16 * 1024 * 1024  # bytes of metadata.yaml read at most


def _open(path: str | Path) -> Reader:
    path = Path(path)
    if not path.exists():
        raise BagError(f"{path}: no such bag")
    if not path.is_dir():
        raise BagError(f"{path}: not a rosbag2 bag (a bag is a directory)")
    _check_metadata(path)
    for db3 in sorted(path.glob("*.db3")):
        if (damage := sqlite_damage(db3)) is not None:
            raise BagError(f"{path}: the bag is damaged: {damage}")
    try:
        reader = Reader(path)
        reader.open()
    except Exception as exc:  # rosbags raises several kinds for broken files
        raise BagError(f"{path}: cannot open the bag: {_storage_problem(path, exc)}") from None
    return reader


def _check_metadata(path: Path) -> dict[str, Any]:
    """``metadata.yaml``'s bag information, or one line on why it cannot be used (and, when
    the bag has a storage file, that ``wmr reindex`` rebuilds it)."""
    meta = path / "metadata.yaml"
    if not meta.exists():
        try:
            storage_file(path)
        except StorageError:
            raise BagError(f"{path}: not a rosbag2 bag (no metadata.yaml)") from None
        raise BagError(f"{path}: no metadata.yaml (was the recorder killed?): run "
                       f"`wmr reindex {path}` to rebuild it")
    hint = f"; `wmr reindex {path}` rebuilds it from the storage file"
    try:
        if meta.stat().st_size > METADATA_LIMIT:
            raise BagError(f"{meta}: larger than {METADATA_LIMIT >> 20} MB: not a bag's "
                           f"metadata{hint}")
        doc = yaml.safe_load(meta.read_bytes().decode("utf-8"))
    except OSError as exc:
        raise BagError(f"{meta}: cannot read: {_os_reason(exc)}") from None
    except UnicodeDecodeError:
        raise BagError(f"{meta}: not text (not UTF-8){hint}") from None
    except yaml.YAMLError as exc:
        where = getattr(exc, "problem_mark", None)
        at = f" at line {where.line + 1}" if where is not None else ""
        raise BagError(f"{meta}: malformed YAML{at}{hint}") from None
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        raise BagError(f"{meta}: no rosbag2_bagfile_information mapping{hint}")
    return info


def _mcap_closed(path: Path) -> bool:
    """Whether an MCAP file ends with its footer."""
    try:
        with open(path, "rb") as f:
            size = os.fstat(f.fileno()).st_size
            if size < 2 * len(MAGIC) + 37:
                return False
            f.seek(size - 37)
            tail = f.read()
    except OSError:
        return True  # not ours to judge: rosbags' own error follows
    return tail[0] == 0x02 and tail[-len(MAGIC):] == MAGIC


def _storage_problem(path: Path, exc: Exception) -> str:
    """rosbags' reason, in user terms where it is cryptic."""
    try:
        storage = storage_file(path)
    except StorageError:
        storage = None
    if storage is not None and storage.suffix == ".mcap" and not _mcap_closed(storage):
        return (f"{storage.name} was not closed or is cut short (no MCAP footer): run "
                f"`wmr reindex {path}`")
    if isinstance(exc, (TypeError, IndexError, KeyError, ValueError, OverflowError)) and \
            not isinstance(exc, UnicodeDecodeError):
        return f"{storage.name if storage else 'the storage file'} is truncated or damaged"
    return _one_line(exc)


def _one_line(exc: Exception) -> str:
    text = str(exc).strip().splitlines()
    return text[0][:300] if text else type(exc).__name__


def bag_topics(path: str | Path) -> dict[str, tuple[str, int]]:
    """``{topic: (type, message count)}``."""
    reader = _open(path)
    try:
        return {t: (info.msgtype or "", info.msgcount) for t, info in reader.topics.items()}
    finally:
        reader.close()


def bag_span(path: str | Path) -> tuple[int, int]:
    """First and last bag time [ns] (0, 0 for an empty bag)."""
    reader = _open(path)
    try:
        if not reader.message_count:
            return 0, 0
        return reader.start_time, reader.end_time - 1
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


TRAILING_LIMIT = 16  # bytes after a message's end tolerated (rclpy's serializer pads some)


def deserialize(raw: bytes, msgtype: str) -> Any:
    """A serialized message as a rosbags message object; raises for bytes that are not one.

    rosbags refuses more than 3 bytes after the message's end, but rclpy's
    ``serialize_message`` leaves 8-12 for some types (JointState): up to ``TRAILING_LIMIT``
    are accepted when everything before them deserializes."""
    store = typestore()
    try:
        return store.deserialize_cdr(raw, msgtype)
    except Exception as exc:
        if "size mismatch" not in str(exc):
            raise
    msgdef = store.get_msgdef(msgtype)
    func = msgdef.deserialize_cdr_le if raw[1] == 1 else msgdef.deserialize_cdr_be
    message, pos = func(raw[4:], 0, msgdef.cls, store)
    if len(raw) - 4 - pos > TRAILING_LIMIT:
        raise ValueError(f"{len(raw) - 4 - pos} bytes after the end of a {msgtype}")
    return message


class MessageStream:
    """The messages of a bag deserialized, ``(topic, type, bag time, raw, message)``; those
    that do not deserialize are counted in ``undecodable`` (per topic) and left out."""

    def __init__(self, path: str | Path, topics: Iterable[str] | None = None) -> None:
        self.path = path
        self.topics = list(topics) if topics is not None else None
        self.undecodable: Counter[str] = Counter()
        self.total = 0

    def __iter__(self) -> Iterator[tuple[str, str, int, bytes, Any]]:
        for topic, msgtype, t_ns, raw in raw_messages(self.path, self.topics):
            self.total += 1
            try:
                msg = deserialize(raw, msgtype)
            except Exception:  # rosbags raises SerdeError, IndexError, ... for bad bytes
                self.undecodable[topic] += 1
                continue
            yield topic, msgtype, t_ns, raw, msg

    def damage(self) -> str | None:
        """One line on the undecodable messages, or None."""
        if not self.undecodable:
            return None
        n = sum(self.undecodable.values())
        where = ", ".join(f"{t} {k}" for t, k in sorted(self.undecodable.items()))
        return (f"{self.path}: the bag is damaged: {n} of {self.total} messages do not "
                f"deserialize ({where})")


def custom_data(path: str | Path) -> dict[str, str]:
    """The bag's ``custom_data`` (strings; ``wmr_control.parameters`` a YAML mapping), {} for
    a bag without metadata.yaml; one line naming the key for anything else."""
    path = Path(path)
    if not (path / "metadata.yaml").exists():
        return {}
    data = _check_metadata(path).get("custom_data") or {}
    meta = path / "metadata.yaml"
    if not isinstance(data, dict):
        raise BagError(f"{meta}: custom_data is not a mapping")
    for key, value in data.items():
        if not isinstance(key, str) or not isinstance(value, str):
            raise BagError(f"{meta}: custom_data {key!r} is not a string "
                           f"(got {type(value).__name__})")
    text = data.get(PARAMETERS_KEY)
    if text is not None:
        try:
            values = yaml.safe_load(text)
        except yaml.YAMLError:
            raise BagError(f"{meta}: custom_data {PARAMETERS_KEY} is not valid YAML") from None
        if not isinstance(values, dict) or not all(
                isinstance(k, str) and isinstance(v, (str, int, float)) and
                not isinstance(v, bool) for k, v in values.items()):
            raise BagError(f"{meta}: custom_data {PARAMETERS_KEY} is not a mapping of "
                           "parameter names to numbers or strings")
    return dict(data)


def recorded_parameters(path: str | Path) -> dict[str, Any]:
    """The run's parameters kept in ``custom_data`` (checked by :func:`custom_data`)."""
    text = custom_data(path).get(PARAMETERS_KEY)
    return dict(yaml.safe_load(text)) if text else {}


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


# wmr reindex ---------------------------------------------------------------------------------

def reindex_bag(path: str | Path) -> StorageSummary:
    try:
        return reindex(path)
    except StorageError as exc:
        raise BagError(str(exc)) from None
