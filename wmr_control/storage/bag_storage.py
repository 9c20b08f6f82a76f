"""Storage files that survive their recorder: MCAP and sqlite3 writers that make everything
they were given readable at least every ``FLUSH_PERIOD_S``, and ``reindex``, which rebuilds a
bag's ``metadata.yaml`` from its storage file as ``ros2 bag reindex`` does (finishing an MCAP
file whose writer died first).

MCAP (https://mcap.dev/spec): schemas, channels and a metadata record with the bag's
``custom_data`` are written outside chunks as soon as they are known; messages go into chunks
(each with its CRC-32 and followed by its message indexes) that are written and ``fsync``-ed at
every flush, so a killed writer leaves a file of complete chunks plus at most a partial last
record, with only the summary and footer missing. sqlite3: one transaction per flush, the
rollback journal making a half-written transaction vanish at the next open.
"""

from __future__ import annotations

import fcntl
import mmap
import os
import re
import sqlite3
import struct
from binascii import crc32
from collections import defaultdict
from collections.abc import Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from io import BytesIO
from pathlib import Path
from typing import Any

import yaml
from rosbags.interfaces import (
    Connection,
    ConnectionExtRosbag2,
    MessageDefinitionFormat,
)
from rosbags.rosbag2 import Writer
from rosbags.rosbag2.enums import CompressionMode, StoragePlugin
from rosbags.rosbag2.errors import ReaderError, WriterError
from rosbags.rosbag2.metadata import dump_qos_v9, parse_qos
from rosbags.rosbag2.storage_mcap import decompress
from rosbags.rosbag2.storage_sqlite3 import Sqlite3Writer
from rosbags.typesys import Stores, get_typestore

FLUSH_PERIOD_S = 0.5  # longest time a received message stays in memory only
CHUNK_BYTES = 1 << 20  # a chunk is also written when it reaches this size
CUSTOM_DATA_RECORD = "wmr_control.custom_data"  # MCAP metadata record / sqlite3 table
CRC_TABLE = "wmr_control.crc32"  # sqlite3: message id -> CRC-32 of its data
ROS_DISTRO = "jazzy"  # what `ros2 bag record` on Jazzy writes (rosbags writes "rosbags")
RESERVE_NAME = ".wmr_reserve"  # room kept for the summary and metadata.yaml on a full disk
RESERVE_BYTES = 256 * 1024

MAGIC = b"\x89MCAP0\r\n"
OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE = 0x01, 0x02, 0x03, 0x04, 0x05
OP_CHUNK, OP_MESSAGE_INDEX, OP_CHUNK_INDEX, OP_STATISTICS = 0x06, 0x07, 0x08, 0x0B
OP_METADATA, OP_METADATA_INDEX, OP_SUMMARY_OFFSET, OP_DATA_END = 0x0C, 0x0D, 0x0E, 0x0F
SUMMARY_OPS = {OP_FOOTER, OP_CHUNK_INDEX, OP_STATISTICS, OP_METADATA_INDEX, OP_SUMMARY_OFFSET,
               OP_DATA_END}


class StorageError(Exception):
    """A storage file that cannot be written, read or recovered; one line."""


# MCAP records --------------------------------------------------------------------------------

def _u16(v: int) -> bytes:
    return struct.pack("<H", v)


def _u32(v: int) -> bytes:
    return struct.pack("<I", v)


def _u64(v: int) -> bytes:
    return struct.pack("<Q", v)


def _str(text: str) -> bytes:
    data = text.encode()
    return _u32(len(data)) + data


def _map(items: Mapping[str, str]) -> bytes:
    body = b"".join(_str(k) + _str(v) for k, v in items.items())
    return _u32(len(body)) + body


def _record(op: int, body: bytes) -> bytes:
    return bytes([op]) + _u64(len(body)) + body


@dataclass(frozen=True)
class McapSchema:
    id: int
    name: str
    encoding: str
    data: str

    def record(self) -> bytes:
        return _record(OP_SCHEMA, _u16(self.id) + _str(self.name) + _str(self.encoding)
                       + _str(self.data))


@dataclass(frozen=True)
class McapChannel:
    id: int
    schema_id: int
    topic: str
    encoding: str
    metadata: dict[str, str]

    def record(self) -> bytes:
        return _record(OP_CHANNEL, _u16(self.id) + _u16(self.schema_id) + _str(self.topic)
                       + _str(self.encoding) + _map(self.metadata))


@dataclass
class McapChunk:
    """A chunk written to the file: where, its time span and its messages per channel."""

    start: int  # offset of the chunk record
    length: int  # bytes of the chunk record
    start_time: int
    end_time: int
    compression: str
    compressed_size: int
    uncompressed_size: int
    messages: dict[int, list[tuple[int, int]]]  # channel -> [(log time, offset in chunk)]
    index_offsets: dict[int, int] = field(default_factory=dict)  # of its message indexes
    index_end: int = 0  # offset after them

    def message_indexes(self, at: int) -> tuple[bytes, dict[int, int]]:
        """The message index records written at offset ``at``, and their offsets."""
        out, offsets = BytesIO(), {}
        for cid, entries in self.messages.items():
            offsets[cid] = at + out.tell()
            body = b"".join(_u64(t) + _u64(o) for t, o in sorted(entries))
            out.write(_record(OP_MESSAGE_INDEX, _u16(cid) + _u32(len(body)) + body))
        return out.getvalue(), offsets

    def index_record(self, index_offsets: Mapping[int, int], index_length: int) -> bytes:
        offsets = b"".join(_u16(c) + _u64(o) for c, o in index_offsets.items())
        return _record(OP_CHUNK_INDEX, _u64(self.start_time) + _u64(self.end_time)
                       + _u64(self.start) + _u64(self.length) + _u32(len(offsets)) + offsets
                       + _u64(index_length) + _str(self.compression)
                       + _u64(self.compressed_size) + _u64(self.uncompressed_size))


def _summary(at: int, schemas: list[McapSchema], channels: list[McapChannel],
             chunk_indexes: list[bytes], metadata: list[tuple[int, int, str]],
             counts: Mapping[int, int], start_time: int, end_time: int) -> bytes:
    """Data end, summary section and footer, to be written at offset ``at``."""
    out = BytesIO()
    out.write(_record(OP_DATA_END, _u32(0)))
    groups: list[tuple[int, int, int]] = []

    def group(op: int, records: list[bytes]) -> None:
        if records:
            start = at + out.tell()
            for rec in records:
                out.write(rec)
            groups.append((op, start, at + out.tell() - start))

    summary_start = at + out.tell()
    group(OP_SCHEMA, [s.record() for s in schemas])
    group(OP_CHANNEL, [c.record() for c in channels])
    group(OP_CHUNK_INDEX, chunk_indexes)
    group(OP_METADATA_INDEX, [_record(OP_METADATA_INDEX, _u64(o) + _u64(n) + _str(name))
                              for o, n, name in metadata])
    stats = (_u64(sum(counts.values())) + _u16(len(schemas)) + _u32(len(channels)) + _u32(0)
             + _u32(len(metadata)) + _u32(len(chunk_indexes))
             + _u64(start_time) + _u64(end_time) + _u32(10 * len(counts))
             + b"".join(_u16(c) + _u64(n) for c, n in sorted(counts.items())))
    group(OP_STATISTICS, [_record(OP_STATISTICS, stats)])
    offsets_start = at + out.tell()
    for op, start, length in groups:
        out.write(_record(OP_SUMMARY_OFFSET, bytes([op]) + _u64(start) + _u64(length)))
    out.write(_record(OP_FOOTER, _u64(summary_start) + _u64(offsets_start) + _u32(0)))
    out.write(MAGIC)
    return out.getvalue()


_HEADER = _record(OP_HEADER, _str("ros2") + _str("wmr_control"))


class _AppendOnly:
    """A file written with whole records at a time: a failed write is cut off again, so the
    file always ends after a complete record (``size``)."""

    def __init__(self, path: Path, size: int = 0, create: bool = True) -> None:
        flags = os.O_WRONLY | (os.O_CREAT | os.O_EXCL if create else 0)
        self.fd = os.open(path, flags, 0o644)
        self.size = size
        if not create:
            os.ftruncate(self.fd, size)
            os.lseek(self.fd, size, os.SEEK_SET)

    def append(self, data: bytes) -> None:
        view = memoryview(data)
        try:
            while view:
                view = view[os.write(self.fd, view):]
        except OSError:
            try:
                os.ftruncate(self.fd, self.size)
                os.lseek(self.fd, self.size, os.SEEK_SET)
            except OSError:
                pass
            raise
        self.size += len(data)

    def sync(self) -> None:
        os.fsync(self.fd)

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


def _sync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


class DurableMcapWriter:
    """The rosbags storage-writer interface for MCAP, durable at every :meth:`flush`."""

    def __init__(self, path: Path, compression: CompressionMode) -> None:
        if compression != CompressionMode.NONE:
            raise WriterError("the durable MCAP writer does not compress")
        self.path = path / f"{path.name}.mcap"
        self.file = _AppendOnly(self.path)
        self.file.append(MAGIC + _HEADER)
        _sync_dir(path)
        self.schemas: list[McapSchema] = []
        self.channels: list[McapChannel] = []
        self.chunk_indexes: list[bytes] = []
        self.metadata: list[tuple[int, int, str]] = []  # (offset, length, name)
        self.counts: dict[int, int] = {}
        self.start_time, self.end_time = 2**63 - 1, 0
        self._new_chunk()

    def _new_chunk(self) -> None:
        self.buffer = BytesIO()
        self.pending: dict[int, list[tuple[int, int]]] = defaultdict(list)
        self.chunk_start, self.chunk_end = 2**63 - 1, 0

    def _append_metadata(self, name: str, items: Mapping[str, str]) -> None:
        rec = _record(OP_METADATA, _str(name) + _map(items))
        self.metadata.append((self.file.size, len(rec), name))
        self.file.append(rec)

    def set_custom_data(self, items: Mapping[str, str]) -> None:
        """The bag's custom_data, kept in the file from the start (for ``reindex``)."""
        if items:
            self._append_metadata(CUSTOM_DATA_RECORD, items)

    def add_msgtype(self, connection: Connection) -> None:
        encoding = ("ros2msg" if connection.msgdef.format == MessageDefinitionFormat.MSG
                    else "ros2idl")
        schema = McapSchema(len(self.schemas) + 1, connection.msgtype, encoding,
                            connection.msgdef.data)
        self.file.append(schema.record())
        self.schemas.append(schema)

    def add_connection(self, connection: Connection, offered_qos_profiles: str) -> None:
        schema_id = next(s.id for s in self.schemas if s.name == connection.msgtype)
        ext = connection.ext
        assert isinstance(ext, ConnectionExtRosbag2)
        # the channel metadata of rosbag2's MCAP storage: QoS and the type hash
        channel = McapChannel(connection.id, schema_id, connection.topic,
                              ext.serialization_format,
                              {"offered_qos_profiles": offered_qos_profiles,
                               "topic_type_hash": connection.digest or ""})
        self.file.append(channel.record())
        self.channels.append(channel)
        self.counts[connection.id] = 0

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        self.pending[connection.id].append((timestamp, self.buffer.tell()))
        self.buffer.write(_record(OP_MESSAGE, _u16(connection.id) + _u32(0) + _u64(timestamp)
                                  + _u64(timestamp) + bytes(data)))
        self.counts[connection.id] += 1
        self.chunk_start = min(self.chunk_start, timestamp)
        self.chunk_end = max(self.chunk_end, timestamp)
        if self.buffer.tell() >= CHUNK_BYTES:
            self.write_chunk()

    def write_chunk(self) -> None:
        """Write the pending messages as one chunk with its message indexes (not synced)."""
        if not self.pending:
            return
        raw = self.buffer.getvalue()
        body = (_u64(self.chunk_start) + _u64(self.chunk_end) + _u64(len(raw))
                + _u32(crc32(raw)) + _str("") + _u64(len(raw)) + raw)
        chunk = McapChunk(self.file.size, 9 + len(body), self.chunk_start, self.chunk_end, "",
                          len(raw), len(raw), dict(self.pending))
        indexes, offsets = chunk.message_indexes(chunk.start + chunk.length)
        self.file.append(_record(OP_CHUNK, body) + indexes)
        self.chunk_indexes.append(chunk.index_record(offsets, len(indexes)))
        self.start_time = min(self.start_time, self.chunk_start)
        self.end_time = max(self.end_time, self.chunk_end)
        self._new_chunk()

    def flush(self) -> None:
        """Everything written so far is on disk and readable after ``reindex``."""
        self.write_chunk()
        self.file.sync()

    def close(self, version: int, metadata: str) -> None:
        """Last chunk, rosbag2's metadata record, summary and footer: a complete file."""
        self.write_chunk()
        self._append_metadata("rosbag2", {"serialized_metadata": as_jazzy(metadata)})
        start = self.start_time if self.chunk_indexes else 0
        self.file.append(_summary(self.file.size, self.schemas, self.channels,
                                  self.chunk_indexes, self.metadata, self.counts, start,
                                  self.end_time))
        self.file.sync()
        self.file.close()

    def abort(self) -> None:
        self.file.close()


class DurableSqlite3Writer(Sqlite3Writer):
    """rosbags' sqlite3 writer with a commit at every :meth:`flush`, the custom_data in a
    table of its own from the start, and a CRC-32 of every message in another (sqlite3 has no
    checksum of its data, MCAP's chunks have one): readers that know it check it, rosbag2
    ignores it."""

    def __init__(self, path: Path, compression: CompressionMode) -> None:
        super().__init__(path, compression)
        self.conn.execute("PRAGMA synchronous = FULL")
        self.conn.execute(f'CREATE TABLE "{CUSTOM_DATA_RECORD}" (key TEXT PRIMARY KEY, '
                          "value TEXT NOT NULL)")
        self.conn.execute(f'CREATE TABLE "{CRC_TABLE}" (id INTEGER PRIMARY KEY, '
                          "crc INTEGER NOT NULL)")
        self.conn.execute("UPDATE schema SET ros_distro = ?", (ROS_DISTRO,))
        self.conn.commit()
        _sync_dir(path)

    def set_custom_data(self, items: Mapping[str, str]) -> None:
        self.conn.executemany(f'INSERT INTO "{CUSTOM_DATA_RECORD}" VALUES (?, ?)',
                              list(items.items()))
        self.conn.commit()

    def write(self, connection: Connection, timestamp: int, data: bytes | memoryview) -> None:
        cursor = self.cursor.execute(
            "INSERT INTO messages (topic_id, timestamp, data) VALUES(?, ?, ?)",
            (connection.id, timestamp, data))
        self.cursor.execute(f'INSERT INTO "{CRC_TABLE}" VALUES (?, ?)',
                            (cursor.lastrowid, crc32(data)))

    def flush(self) -> None:
        self.conn.commit()

    def close(self, version: int, metadata: str) -> None:
        super().close(version, as_jazzy(metadata))


def sqlite_damage(path: Path) -> str | None:
    """Why the messages of a sqlite3 storage file written here do not match their CRC-32s,
    or None (also for a file without the table: nothing to check)."""
    try:
        with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as db:
            if not db.execute("SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = ?",
                              (CRC_TABLE,)).fetchone():
                return None
            bad = total = 0
            for data, crc in db.execute(f'SELECT m.data, c.crc FROM messages m LEFT JOIN '
                                        f'"{CRC_TABLE}" c ON m.id = c.id'):
                total += 1
                bad += crc is None or crc32(data) != crc
    except sqlite3.Error as exc:
        return f"{path.name}: {exc}"
    if bad:
        return f"{bad} of {total} messages in {path.name} fail their CRC-32"
    return None


def as_jazzy(metadata: str) -> str:
    """rosbags' metadata text with Jazzy's ``ros_distro``."""
    return re.sub(r"(?m)^(\s*ros_distro:) rosbags$", rf"\1 {ROS_DISTRO}", metadata)


class DurableWriter(Writer):
    """rosbags' bag writer over the durable storage writers."""

    STORAGE_PLUGINS = {StoragePlugin.SQLITE3: DurableSqlite3Writer,
                       StoragePlugin.MCAP: DurableMcapWriter}

    def open(self) -> None:
        super().open()
        assert self.storage is not None
        self.storage.set_custom_data(self.custom_data)  # type: ignore[attr-defined]

    def flush(self) -> None:
        if self.storage is not None:
            self.storage.flush()  # type: ignore[attr-defined]

    def close(self) -> None:
        super().close()
        text = self.metapath.read_text("utf8")
        if as_jazzy(text) != text:
            tmp = self.metapath.with_suffix(".yaml.tmp")
            tmp.write_text(as_jazzy(text), "utf8")
            tmp.replace(self.metapath)


# Reading storage files back ------------------------------------------------------------------

@dataclass
class StorageSummary:
    """What a storage file holds, for ``metadata.yaml``."""

    storage: str  # "mcap" | "sqlite3"
    file: Path
    topics: list[dict[str, Any]]  # name, type, qos (list[Qos]), hash, count
    start_ns: int
    end_ns: int
    custom_data: dict[str, str] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)  # what recovery did

    @property
    def message_count(self) -> int:
        return sum(t["count"] for t in self.topics)


class _Cursor:
    def __init__(self, data: bytes) -> None:
        self.data, self.pos = data, 0

    def take(self, n: int) -> bytes:
        if n < 0 or self.pos + n > len(self.data):
            raise ValueError("record ends early")
        out = self.data[self.pos:self.pos + n]
        self.pos += n
        return out

    def u16(self) -> int:
        return struct.unpack("<H", self.take(2))[0]

    def u32(self) -> int:
        return struct.unpack("<I", self.take(4))[0]

    def u64(self) -> int:
        return struct.unpack("<Q", self.take(8))[0]

    def string(self) -> str:
        return self.take(self.u32()).decode()

    def mapping(self) -> dict[str, str]:
        end = self.u32() + self.pos
        out = {}
        while self.pos < end:
            key = self.string()
            out[key] = self.string()
        return out


@dataclass
class McapScan:
    """A record-by-record reading of an MCAP file's data section."""

    schemas: dict[int, McapSchema] = field(default_factory=dict)
    channels: dict[int, McapChannel] = field(default_factory=dict)
    chunks: list[McapChunk] = field(default_factory=list)
    metadata: list[tuple[int, int, str, dict[str, str]]] = field(default_factory=list)
    end: int = 0  # offset after the last good record of the data section
    size: int = 0  # of the file
    complete: bool = False  # summary and footer present
    header: bool = False
    damaged: list[str] = field(default_factory=list)  # chunks left out, and why
    stopped: str | None = None  # why the scan stopped before the end of the data section


def scan_mcap(path: Path) -> McapScan:
    """Read the data section record by record (chunks decompressed and checked against their
    CRC) up to the summary, the end of the file, or the first record that is cut short. A
    damaged chunk is left out (noted in ``damaged``) and the scan goes on after it."""
    with open(path, "rb") as f:
        size = os.fstat(f.fileno()).st_size
        if size < len(MAGIC):
            raise StorageError(f"{path}: not an MCAP file ({size} bytes)")
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
            return _scan(path, data, size)


def _scan(path: Path, data: Any, size: int) -> McapScan:
    if data[:len(MAGIC)] != MAGIC:
        raise StorageError(f"{path}: not an MCAP file (no MCAP magic)")
    scan = McapScan(size=size)
    limit = size
    if size >= len(MAGIC) + 37 and data[size - 8:] == MAGIC and data[size - 37] == OP_FOOTER:
        (summary_start,) = struct.unpack_from("<Q", data, size - 28)
        scan.complete = True
        limit = summary_start if len(MAGIC) <= summary_start <= size - 37 else size - 37
    pos = scan.end = len(MAGIC)
    follows: McapChunk | None = None  # the chunk whose message indexes may come next
    while pos < limit:
        op = data[pos]
        if pos + 9 > limit:
            scan.stopped = f"incomplete record at offset {pos}"
            break
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        if pos + 9 + length > limit:
            scan.stopped = f"incomplete record at offset {pos}"
            break
        if op in SUMMARY_OPS:
            if not scan.complete:
                scan.stopped = f"an unfinished summary at offset {pos}"
            break
        body = _Cursor(data[pos + 9:pos + 9 + length])
        if op != OP_MESSAGE_INDEX:
            follows = None
        try:
            if op == OP_HEADER:
                body.string()
                scan.header = True
            elif op == OP_SCHEMA:
                s = McapSchema(body.u16(), body.string(), body.string(), body.string())
                scan.schemas[s.id] = s
            elif op == OP_CHANNEL:
                c = McapChannel(body.u16(), body.u16(), body.string(), body.string(),
                                body.mapping())
                scan.channels[c.id] = c
            elif op == OP_METADATA:
                scan.metadata.append((pos, 9 + length, body.string(), body.mapping()))
            elif op == OP_CHUNK:
                try:
                    follows = _read_chunk(body, pos, 9 + length, scan)
                    scan.chunks.append(follows)
                except (ValueError, UnicodeDecodeError, ReaderError, struct.error) as exc:
                    scan.damaged.append(f"chunk at offset {pos} ({_text(exc)})")
            elif op == OP_MESSAGE_INDEX:
                cid = body.u16()
                if follows is not None and cid in follows.messages:
                    follows.index_offsets[cid] = pos
                    follows.index_end = pos + 9 + length
            elif op == OP_MESSAGE:
                raise StorageError(f"{path}: a message outside chunks at offset {pos} (not "
                                   "written by wmr record): cannot reindex it")
            elif op > OP_DATA_END:
                raise ValueError(f"unknown record type 0x{op:02x}")
        except (ValueError, UnicodeDecodeError, struct.error) as exc:
            scan.stopped = f"damaged record at offset {pos} ({_text(exc)})"
            break
        pos += 9 + length
        scan.end = pos
    return scan


def _text(exc: Exception) -> str:
    lines = str(exc).strip().splitlines()
    return lines[0].rstrip(".") if lines else type(exc).__name__


def _read_chunk(body: _Cursor, start: int, length: int, scan: McapScan) -> McapChunk:
    t0, t1, size, crc = body.u64(), body.u64(), body.u64(), body.u32()
    compression = body.string()
    compressed = body.take(body.u64())
    try:
        raw = decompress(compressed, compression, size, crc)
    except ReaderError:
        raise
    except Exception as exc:  # the decompressors raise their own kinds
        raise ValueError(f"does not decompress: {_text(exc)}") from None
    inner = _Cursor(raw)
    messages: dict[int, list[tuple[int, int]]] = defaultdict(list)
    while inner.pos < len(raw):
        offset = inner.pos
        op = inner.take(1)[0]
        rec = _Cursor(inner.take(inner.u64()))
        if op == OP_MESSAGE:
            cid = rec.u16()
            rec.u32()
            log_time = rec.u64()
            if cid not in scan.channels:
                raise ValueError(f"a message of unknown channel {cid}")
            messages[cid].append((log_time, offset))
        elif op == OP_SCHEMA:
            s = McapSchema(rec.u16(), rec.string(), rec.string(), rec.string())
            scan.schemas[s.id] = s
        elif op == OP_CHANNEL:
            c = McapChannel(rec.u16(), rec.u16(), rec.string(), rec.string(), rec.mapping())
            scan.channels[c.id] = c
    return McapChunk(start, length, t0, t1, compression, len(compressed), size, dict(messages))


def recover_mcap(path: Path) -> McapScan:
    """Finish an MCAP file whose writer died: cut what follows the last complete record,
    write the message indexes the last chunk lacks, then the summary and the footer. A
    complete file is only checked (a damaged one cannot be repaired in place)."""
    scan = scan_mcap(path)
    if scan.complete:
        if scan.damaged or scan.stopped:
            raise StorageError(f"{path}: {(scan.damaged or [scan.stopped])[0]} is damaged; "
                               "the file cannot be repaired in place")
        return scan
    for chunk in scan.chunks[:-1]:
        if chunk.messages and set(chunk.index_offsets) != set(chunk.messages):
            raise StorageError(f"{path}: the chunk at offset {chunk.start} has no message "
                               "indexes (not written by wmr record): cannot finish it in place")
    end = scan.end
    last = scan.chunks[-1] if scan.chunks else None
    if last is not None and set(last.index_offsets) != set(last.messages):
        end = last.start + last.length  # its indexes were cut short: written again
        last.index_offsets, last.index_end = {}, 0
    dropped = scan.size - end
    out = _AppendOnly(path, size=end, create=False)
    try:
        if not scan.header:
            out.append(_HEADER)
        indexes: list[bytes] = []
        for chunk in scan.chunks:
            if chunk.messages and not chunk.index_offsets:
                records, chunk.index_offsets = chunk.message_indexes(out.size)
                out.append(records)
                chunk.index_end = out.size
            after = chunk.start + chunk.length
            indexes.append(chunk.index_record(chunk.index_offsets,
                                              max(0, chunk.index_end - after)))
        counts = {cid: 0 for cid in scan.channels}
        for chunk in scan.chunks:
            for cid, entries in chunk.messages.items():
                counts[cid] = counts.get(cid, 0) + len(entries)
        timed = [c for c in scan.chunks if c.messages]
        out.append(_summary(out.size, sorted(scan.schemas.values(), key=lambda s: s.id),
                            sorted(scan.channels.values(), key=lambda c: c.id), indexes,
                            [(o, n, name) for o, n, name, _ in scan.metadata], counts,
                            min((c.start_time for c in timed), default=0),
                            max((c.end_time for c in timed), default=0)))
        out.sync()
    finally:
        out.close()
    if dropped > 0:
        scan.stopped = f"{scan.stopped}: dropped its {dropped} bytes"
    return scan


def _mcap_summary(path: Path, scan: McapScan) -> StorageSummary:
    counts: dict[int, int] = defaultdict(int)
    for chunk in scan.chunks:
        for cid, entries in chunk.messages.items():
            counts[cid] += len(entries)
    custom: dict[str, str] = {}
    hashes: dict[str, str] = {}
    for _, _, name, items in scan.metadata:
        if name == CUSTOM_DATA_RECORD:
            custom.update(items)
        elif name == "rosbag2":  # a closed bag: its metadata as written then
            info = _yaml_mapping(items.get("serialized_metadata", ""))
            custom.update({k: v for k, v in (info.get("custom_data") or {}).items()
                           if isinstance(v, str)})
            for t in info.get("topics_with_message_count") or []:
                meta = t.get("topic_metadata", {}) if isinstance(t, dict) else {}
                if meta.get("type_description_hash"):
                    hashes[meta.get("name")] = meta["type_description_hash"]
    topics = []
    for cid, channel in sorted(scan.channels.items()):
        schema = scan.schemas.get(channel.schema_id)
        msgtype = schema.name if schema else ""
        topics.append({"name": channel.topic, "type": msgtype,
                       "serialization_format": channel.encoding,
                       "qos": parse_qos(channel.metadata.get("offered_qos_profiles", "[]")),
                       "hash": hashes.get(channel.topic) or _jazzy_hash(msgtype),
                       "count": counts.get(cid, 0)})
    timed = [c for c in scan.chunks if c.messages]
    return StorageSummary("mcap", path, topics,
                          min((c.start_time for c in timed), default=0),
                          max((c.end_time for c in timed), default=0), custom)


def _yaml_mapping(text: str) -> dict[str, Any]:
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        return {}
    return value if isinstance(value, dict) else {}


def _jazzy_hash(msgtype: str) -> str:
    store = typestore()
    return store.hash_rihs01(msgtype) if msgtype in store.types else ""


def sqlite_summary(path: Path) -> StorageSummary:
    """Open a rosbag2 sqlite3 file read-write (a half-written transaction of a killed writer
    is rolled back here) and summarise what it holds."""
    try:
        conn = sqlite3.connect(f"file:{path}?mode=rw", uri=True)
    except sqlite3.Error as exc:
        raise StorageError(f"{path}: cannot open the database: {exc}") from None
    try:
        check = conn.execute("PRAGMA quick_check").fetchone()
        if not check or check[0] != "ok":
            raise StorageError(f"{path}: the database is damaged ({check[0] if check else '?'})")
        tables = {r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if not {"topics", "messages"} <= tables:
            raise StorageError(f"{path}: not a rosbag2 database (no topics/messages tables)")
        columns = {r[1] for r in conn.execute("PRAGMA table_info(topics)")}
        qos_col = "offered_qos_profiles" if "offered_qos_profiles" in columns else "''"
        hash_col = "type_description_hash" if "type_description_hash" in columns else "''"
        rows = conn.execute(
            f"SELECT topics.name, topics.type, topics.serialization_format, {qos_col}, "
            f"{hash_col}, count(messages.id) FROM topics LEFT JOIN messages ON "
            "topics.id = messages.topic_id GROUP BY topics.id ORDER BY topics.id").fetchall()
        t0, t1 = conn.execute("SELECT MIN(timestamp), MAX(timestamp) FROM messages").fetchone()
        custom = {}
        if CUSTOM_DATA_RECORD in tables:
            custom = dict(conn.execute(f'SELECT key, value FROM "{CUSTOM_DATA_RECORD}"'))
    except sqlite3.Error as exc:
        raise StorageError(f"{path}: the database is damaged: {exc}") from None
    finally:
        conn.close()
    topics = [{"name": name, "type": msgtype, "serialization_format": fmt,
               "qos": parse_qos(qos or "[]"), "hash": digest or _jazzy_hash(msgtype),
               "count": count} for name, msgtype, fmt, qos, digest, count in rows]
    return StorageSummary("sqlite3", path, topics, t0 or 0, t1 or 0, custom)


# metadata.yaml -------------------------------------------------------------------------------

def metadata_document(summary: StorageSummary) -> dict[str, Any]:
    """``metadata.yaml`` (version 9) for one storage file, laid out as rosbags writes it."""
    count = summary.message_count
    start = summary.start_ns if count else 0
    duration = max(0, summary.end_ns - summary.start_ns) if count else 0
    return {"rosbag2_bagfile_information": {
        "version": 9,
        "storage_identifier": summary.storage,
        "relative_file_paths": [summary.file.name],
        "duration": {"nanoseconds": duration},
        "starting_time": {"nanoseconds_since_epoch": start},
        "message_count": count,
        "topics_with_message_count": [
            {"topic_metadata": {"name": t["name"], "type": t["type"],
                                "serialization_format": t["serialization_format"],
                                "offered_qos_profiles": dump_qos_v9(t["qos"]),
                                "type_description_hash": t["hash"]},
             "message_count": t["count"]} for t in summary.topics],
        "compression_format": "",
        "compression_mode": "",
        "files": [{"path": summary.file.name, "starting_time": {"nanoseconds_since_epoch": start},
                   "duration": {"nanoseconds": duration}, "message_count": count}],
        "custom_data": summary.custom_data or None,
        "ros_distro": ROS_DISTRO,
    }}


def write_metadata(bag: Path, document: Mapping[str, Any]) -> None:
    """Write ``metadata.yaml`` atomically (a temporary file renamed over it, synced)."""
    tmp = bag / "metadata.yaml.tmp"
    with open(tmp, "w", encoding="utf-8") as f:
        yaml.safe_dump(dict(document), f, sort_keys=False)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, bag / "metadata.yaml")
    _sync_dir(bag)


def storage_file(bag: Path) -> Path:
    """The one storage file of a bag directory (``*.mcap`` or ``*.db3``)."""
    files = sorted(p for p in bag.iterdir() if p.suffix in (".mcap", ".db3") and p.is_file())
    if not files:
        raise StorageError(f"{bag}: no storage file (*.mcap or *.db3) in it")
    if len(files) > 1:
        raise StorageError(f"{bag}: several storage files ({', '.join(p.name for p in files)}); "
                           "split bags are not supported")
    return files[0]


def lock_bag(bag: Path) -> int:
    """Hold the bag directory's lock while writing it (released when the writer's process
    ends, however it ends); a descriptor to pass to :func:`unlock_bag`."""
    fd = os.open(bag, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        raise StorageError(f"{bag} is being recorded (a running recorder holds it)") from None
    return fd


def unlock_bag(fd: int) -> None:
    os.close(fd)  # closing the descriptor releases the lock


def reindex(bag: str | Path) -> StorageSummary:
    """Rebuild ``metadata.yaml`` of ``bag`` from its storage file (finishing an MCAP file
    first when its writer died); keeps the custom_data of an existing metadata.yaml when the
    storage file has none. Refused while a recorder holds the bag."""
    bag = Path(bag)
    if not bag.is_dir():
        raise StorageError(f"{bag}: no such bag directory")
    path = storage_file(bag)
    lock = lock_bag(bag)
    try:
        return _reindex(bag, path)
    finally:
        unlock_bag(lock)


def _reindex(bag: Path, path: Path) -> StorageSummary:
    try:
        if path.suffix == ".mcap":
            scan = recover_mcap(path)
            summary = _mcap_summary(path, scan)
            summary.notes += [f"left out a damaged {d}" for d in scan.damaged]
            if scan.stopped:
                summary.notes.append(scan.stopped)
        else:
            summary = sqlite_summary(path)
        if not summary.custom_data:
            summary.custom_data = _old_custom_data(bag)
        write_metadata(bag, metadata_document(summary))
        reserve = bag / RESERVE_NAME
        if reserve.exists():
            reserve.unlink()
    except OSError as exc:
        raise StorageError(f"{exc.filename or path}: {exc.strerror}") from None
    return summary


def _old_custom_data(bag: Path) -> dict[str, str]:
    try:
        info = _yaml_mapping((bag / "metadata.yaml").read_text())
    except (OSError, UnicodeDecodeError):
        return {}
    data = (info.get("rosbag2_bagfile_information") or {})
    custom = data.get("custom_data") if isinstance(data, dict) else None
    return {k: v for k, v in custom.items() if isinstance(v, str)} if isinstance(custom,
                                                                                 dict) else {}


@lru_cache(maxsize=1)
def typestore() -> Any:
    """Message definitions of ROS 2 Jazzy (``Stores.LATEST`` is Kilted)."""
    return get_typestore(Stores.ROS2_JAZZY)
