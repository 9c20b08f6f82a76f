"""Light reading of the graph's serialized messages (no ROS): the fields of nav_msgs/Odometry,
sensor_msgs/JointState and geometry_msgs/Vector3Stamped straight from their CDR bytes.

rclpy builds a full Python message for every sample it delivers (an Odometry, with its two
36-double covariances and nine nested messages, costs about 70 us); a subscriber that reads a
few fields can take the bytes (``raw=True``) and read them here in a few microseconds. The
result is a view with the message's attribute names (``msg.header.stamp.sec``,
``msg.pose.pose.position.x``, ``msg.name``, ...), so code written for the message reads the
view unchanged; the values are the serialized doubles, bit for bit.

Only classic CDR (XCDR1, the encapsulation rmw_fastrtps and rmw_cyclonedds use for ROS 2 types)
is read: for any other encapsulation the readers return None and the caller deserializes the
message the usual way. Bytes too short for what they announce raise ``ValueError``.
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

#: Encapsulation identifier (first two bytes) -> struct byte order: CDR_BE, CDR_LE.
_ORDER = {b"\x00\x00": ">", b"\x00\x01": "<"}
_HEADER = 4  # encapsulation header; alignment counts from its end
#: Per byte order: a uint32, and the header's stamp (int32 sec, uint32 nanosec) with the
#: length of its frame_id.
_STRUCTS = {e: (struct.Struct(e + "I"), struct.Struct(e + "iII")) for e in _ORDER.values()}
_STAMPS = {e: struct.Struct(e + "iI") for e in _ORDER.values()}

#: What a reader read of a message, when asked (``reads``): (offset, struct code, whether it
#: is one of the message's numbers, the rest being what its layout depends on).
Reads = list[tuple[int, str, bool]]


# The views: the message's attribute names, only the fields read ----------------------------

@dataclass(slots=True)
class Stamp:
    sec: int
    nanosec: int


@dataclass(slots=True)
class Header:
    stamp: Any  # a Stamp (read_message may put an rclpy Time there)
    frame_id: str


@dataclass(slots=True)
class Vector3:
    x: float
    y: float
    z: float


@dataclass(slots=True)
class Quaternion:
    x: float
    y: float
    z: float
    w: float


@dataclass(slots=True)
class Pose:
    position: Vector3
    orientation: Quaternion


@dataclass(slots=True)
class Twist:
    linear: Vector3
    angular: Vector3


@dataclass(slots=True)
class PoseOf:
    """geometry_msgs/PoseWithCovariance without its covariance."""

    pose: Pose


@dataclass(slots=True)
class TwistOf:
    """geometry_msgs/TwistWithCovariance without its covariance."""

    twist: Twist


@dataclass(slots=True)
class OdometryView:
    header: Header
    child_frame_id: str
    pose: PoseOf
    twist: TwistOf


@dataclass(slots=True)
class JointStateView:
    header: Header
    name: list[str]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]


@dataclass(slots=True)
class Vector3StampedView:
    header: Header
    vector: Vector3


@dataclass(slots=True)
class ClockView:
    clock: Stamp


# Reading -----------------------------------------------------------------------------------

def _string(data: bytes, pos: int, u32: struct.Struct, reads: Reads | None = None
            ) -> tuple[str, int]:
    """The string at ``pos`` (aligned first) and the position after it."""
    pos = _HEADER + ((pos - _HEADER + 3) & -4)
    (n,) = u32.unpack_from(data, pos)  # length with the terminating NUL
    end = pos + 4 + n
    if n == 0 or end > len(data):
        raise ValueError("CDR string runs past the end")
    if data[end - 1] != 0:
        raise ValueError("CDR string without its terminating NUL")
    if reads is not None:  # its NUL too: a kept layout holds only what was checked
        reads += [(pos, "I", False), (pos + 4, f"{n}s", False)]
    return data[pos + 4:end - 1].decode("utf-8"), end


def _doubles(data: bytes, pos: int, count: int, e: str, reads: Reads | None = None
             ) -> tuple[tuple[float, ...], int]:
    if count == 0:
        return (), pos
    pos = _HEADER + ((pos - _HEADER + 7) & -8)
    end = pos + 8 * count
    if end > len(data):
        raise ValueError("CDR doubles run past the end")
    if reads is not None:
        reads.append((pos, f"{count}d", True))
    return struct.unpack_from(f"{e}{count}d", data, pos), end


def _header(data: bytes, reads: Reads | None = None
            ) -> tuple[Header, int, str, struct.Struct] | None:
    """The header, the position after it, the byte order and its uint32; None for an
    encapsulation other than classic CDR."""
    e = _ORDER.get(bytes(data[:2]))
    if e is None:
        return None
    u32, head = _STRUCTS[e]
    try:
        sec, nanosec, n = head.unpack_from(data, _HEADER)
    except struct.error:
        raise ValueError("CDR header cut short") from None
    end = _HEADER + 12 + n
    if n == 0 or end > len(data):
        raise ValueError("CDR string runs past the end")
    if data[end - 1] != 0:
        raise ValueError("CDR string without its terminating NUL")
    frame = data[_HEADER + 12:end - 1].decode("utf-8")
    if reads is not None:
        reads += [(0, "2s", False), (_HEADER, "iI", True), (_HEADER + 8, "I", False),
                  (_HEADER + 12, f"{n}s", False)]
    return Header(Stamp(sec, nanosec), frame), end, e, u32


def _xyz(values: tuple[float, ...]) -> Vector3:
    return Vector3(values[0], values[1], values[2])


def _odometry(data: bytes, reads: Reads | None = None) -> OdometryView | None:
    start = _header(data, reads)
    if start is None:
        return None
    header, pos, e, u32 = start
    try:
        child, pos = _string(data, pos, u32, reads)
    except struct.error:
        raise ValueError("CDR Odometry cut short") from None
    p, pos = _doubles(data, pos, 7, e, reads)  # position x y z, orientation x y z w
    v, pos = _doubles(data, pos + 8 * 36, 6, e, reads)  # after the pose covariance
    if pos + 8 * 36 > len(data):  # the twist covariance
        raise ValueError("CDR doubles run past the end")
    return OdometryView(header, child, PoseOf(Pose(_xyz(p[:3]), Quaternion(*p[3:]))),
                        TwistOf(Twist(_xyz(v[:3]), _xyz(v[3:]))))


def read_odometry(data: bytes) -> OdometryView | None:
    """nav_msgs/Odometry: header, child_frame_id, pose.pose (position, orientation) and
    twist.twist (linear, angular); the covariances are skipped."""
    return _odometry(data)


def _joint_state(data: bytes, reads: Reads | None = None) -> JointStateView | None:
    start = _header(data, reads)
    if start is None:
        return None
    header, pos, e, u32 = start
    try:
        pos = _HEADER + ((pos - _HEADER + 3) & -4)
        (count,) = u32.unpack_from(data, pos)
        if 5 * count > len(data):
            raise ValueError("CDR name sequence runs past the end")
        if reads is not None:
            reads.append((pos, "I", False))
        pos += 4
        names = []
        for _ in range(count):
            name, pos = _string(data, pos, u32, reads)
            names.append(name)
        fields = []
        for _ in range(3):  # position, velocity, effort
            pos = _HEADER + ((pos - _HEADER + 3) & -4)
            (count,) = u32.unpack_from(data, pos)
            if reads is not None:
                reads.append((pos, "I", False))
            values, pos = _doubles(data, pos + 4, count, e, reads)
            fields.append(values)
    except struct.error:
        raise ValueError("CDR JointState cut short") from None
    return JointStateView(header, names, fields[0], fields[1], fields[2])


def read_joint_state(data: bytes) -> JointStateView | None:
    """sensor_msgs/JointState: header, name, position, velocity, effort."""
    return _joint_state(data)


def _vector3_stamped(data: bytes, reads: Reads | None = None) -> Vector3StampedView | None:
    start = _header(data, reads)
    if start is None:
        return None
    header, pos, e, _ = start
    vector, _ = _doubles(data, pos, 3, e, reads)
    return Vector3StampedView(header, _xyz(vector))


def read_vector3_stamped(data: bytes) -> Vector3StampedView | None:
    """geometry_msgs/Vector3Stamped: header, vector."""
    return _vector3_stamped(data)


def _clock(data: bytes, reads: Reads | None = None) -> ClockView | None:
    e = _ORDER.get(bytes(data[:2]))
    if e is None:
        return None
    try:
        sec, nanosec = _STAMPS[e].unpack_from(data, _HEADER)
    except struct.error:
        raise ValueError("CDR Clock cut short") from None
    if reads is not None:
        reads += [(0, "2s", False), (_HEADER, "iI", True)]
    return ClockView(Stamp(sec, nanosec))


def read_clock(data: bytes) -> ClockView | None:
    """rosgraph_msgs/Clock: clock."""
    return _clock(data)


# Reading the same layout again -------------------------------------------------------------
#
# Step after step a topic carries messages of one layout: the same frames, joint names and
# sequence lengths, only the stamps and the numbers changing. A Reader keeps the layout of the
# last message it read field by field, as the readers above read it (where its numbers are,
# and the bytes those readers looked at to find them: lengths, strings, the encapsulation),
# and reads a message of the same size whose looked-at bytes are the same with one struct
# unpack. Such a message is read at the same places as the kept one, so the view is the one
# the readers above give, bit for bit; any other message is read by them, and its layout kept.

def _odometry_view(strings: tuple, counts: tuple) -> Callable[[tuple], OdometryView]:
    frame, child = strings

    def build(n: tuple) -> OdometryView:
        return OdometryView(Header(Stamp(n[0], n[1]), frame), child,
                            PoseOf(Pose(Vector3(n[2], n[3], n[4]),
                                        Quaternion(n[5], n[6], n[7], n[8]))),
                            TwistOf(Twist(Vector3(n[9], n[10], n[11]),
                                          Vector3(n[12], n[13], n[14]))))
    return build


def _joint_state_view(strings: tuple, counts: tuple) -> Callable[[tuple], JointStateView]:
    frame, names = strings
    a, b, c = counts
    ab, abc = 2 + a + b, 2 + a + b + c

    def build(n: tuple) -> JointStateView:
        return JointStateView(Header(Stamp(n[0], n[1]), frame), list(names), n[2:2 + a],
                              n[2 + a:ab], n[ab:abc])
    return build


def _vector3_stamped_view(strings: tuple, counts: tuple) -> Callable[[tuple], Vector3StampedView]:
    (frame,) = strings

    def build(n: tuple) -> Vector3StampedView:
        return Vector3StampedView(Header(Stamp(n[0], n[1]), frame), Vector3(n[2], n[3], n[4]))
    return build


def _clock_view(strings: tuple, counts: tuple) -> Callable[[tuple], ClockView]:
    def build(n: tuple) -> ClockView:
        return ClockView(Stamp(n[0], n[1]))
    return build


#: Per reader: what of its view the layout fixes (its strings, its sequences' lengths), and
#: the view of a message of that layout from its numbers.
_KINDS: dict[Callable, tuple[Callable[[Any], tuple[tuple, tuple]], Callable]] = {
    _odometry: (lambda v: ((v.header.frame_id, v.child_frame_id), ()), _odometry_view),
    _joint_state: (lambda v: ((v.header.frame_id, tuple(v.name)),
                              (len(v.position), len(v.velocity), len(v.effort))),
                   _joint_state_view),
    _vector3_stamped: (lambda v: ((v.header.frame_id,), ()), _vector3_stamped_view),
    _clock: (lambda v: ((), ()), _clock_view),
}
_READERS = {"odometry": _odometry, "joint_state": _joint_state,
            "vector3_stamped": _vector3_stamped, "clock": _clock}


@dataclass(frozen=True, slots=True)
class Layout:
    """The layout a Reader keeps (the last message it read in full)."""

    fixed: tuple[tuple, tuple]  # what it fixes of the view: its strings, sequence lengths
    size: int  # bytes
    unpack: Callable[[bytes], tuple]  # the whole message: what was read, the rest skipped
    looked_at: Callable[[tuple], tuple]  # the unpacked bytes the layout depends on
    expected: tuple  # ... as they are in this layout
    numbers: Callable[[tuple], tuple]  # the unpacked numbers, in the order read
    view: Callable[[tuple], Any]  # the view from the numbers


def _layout(data: bytes, reads: Reads, fixed: tuple[tuple, tuple],
            view: Callable[[tuple], Any]) -> Layout:
    e = _ORDER[bytes(data[:2])]
    fmt, pos, k = [e], 0, 0
    looked, numbers = [], []
    for offset, code, numeric in sorted(reads):
        if offset < pos:
            raise AssertionError(f"overlapping reads at {offset}")  # a reader's bug
        if offset > pos:
            fmt.append(f"{offset - pos}x")
        fmt.append(code)
        size = struct.calcsize(e + code)
        items = len(struct.unpack(e + code, bytes(size)))
        (numbers if numeric else looked).extend(range(k, k + items))
        k += items
        pos = offset + size
    fmt.append(f"{len(data) - pos}x")
    whole = struct.Struct("".join(fmt))
    # a message has numbers and bytes its layout depends on (one of each at least: then
    # itemgetter gives a tuple of two or more, or the one item: the same for the comparison)
    assert looked and len(numbers) >= 2
    looked_at, pick = operator.itemgetter(*looked), operator.itemgetter(*numbers)
    return Layout(fixed, len(data), whole.unpack_from, looked_at,
                  looked_at(whole.unpack_from(data)), pick, view)


class Reader:
    """:func:`read_odometry`, :func:`read_joint_state`, :func:`read_vector3_stamped` or
    :func:`read_clock` (``kind``: ``"odometry"``, ``"joint_state"``, ``"vector3_stamped"``,
    ``"clock"``), the layout of the last message read kept (one Reader per topic: a topic
    keeps its layout)."""

    def __init__(self, kind: str) -> None:
        self._read = _READERS[kind]
        self._fixed, self._view = _KINDS[self._read]
        self.layout: Layout | None = None  # the kept one

    def numbers(self, data: bytes) -> tuple | None:
        """The numbers of a message of the kept layout as the view has them, in the order read
        (``sec``, ``nanosec``, then the doubles: pose, twist; position, velocity, effort;
        vector); None for any other message (read it with the Reader itself)."""
        layout = self.layout
        if layout is not None and len(data) == layout.size:
            values = layout.unpack(data)
            if layout.looked_at(values) == layout.expected:
                return layout.numbers(values)
        return None

    def __call__(self, data: bytes) -> Any | None:
        """The view of ``data``, as the reader gives it (None for another encapsulation,
        ValueError for bytes cut short)."""
        numbers = self.numbers(data)
        if numbers is not None:
            return self.layout.view(numbers)
        reads: Reads = []
        view = self._read(data, reads)
        if view is not None:
            fixed = self._fixed(view)
            self.layout = _layout(data, reads, fixed, self._view(*fixed))
        return view


# Writing -------------------------------------------------------------------------------------
#
# The publishers of the lockstep loop send the same few messages at every step, only their
# stamps and numbers changing: a writer lays out such a message's bytes once (its frames, joint
# names, covariances) and packs the numbers in per message, the whole message with one struct
# (the constant bytes between the numbers as its ``s`` fields). The bytes are what rmw_fastrtps
# sends for the rclpy message with the same fields (classic CDR, little endian, zero padding,
# no trailing padding), and ``Publisher.publish`` sends ``bytes`` as they are: no rclpy message
# to convert, no serialization.

_STAMP_SIZE = 8  # builtin_interfaces/Time: int32 sec, uint32 nanosec ("iI")


class _Layout:
    """A message's bytes under construction: constant parts written as they come, the places
    of the numbers packed per message (slots) reserved."""

    def __init__(self) -> None:
        self.buf = bytearray(b"\x00\x01\x00\x00")  # CDR_LE, no options
        self.slots: list[tuple[int, str]] = []  # (offset, struct code)

    def align(self, size: int) -> None:
        self.buf += bytes(-(len(self.buf) - _HEADER) % size)

    def u32(self, n: int) -> None:
        self.align(4)
        self.buf += struct.pack("<I", n)

    def string(self, text: str) -> None:
        data = text.encode("utf-8")
        self.u32(len(data) + 1)
        self.buf += data + b"\x00"

    def doubles(self, values: tuple[float, ...]) -> None:
        if values:
            self.align(8)
            self.buf += struct.pack(f"<{len(values)}d", *values)

    def slot(self, code: str, align: int) -> None:
        """Room for numbers (``code``: ``"iI"``, ``"7d"``) at ``align``."""
        self.align(align)
        self.slots.append((len(self.buf), code))
        self.buf += bytes(struct.calcsize("<" + code))

    def header(self, frame_id: str) -> None:
        """std_msgs/Header: a slot for the stamp, ``frame_id`` written."""
        self.slot("iI", 4)
        self.string(frame_id)

    def compile(self) -> tuple[struct.Struct, list[bytes]]:
        """The struct of the whole message (constant bytes, slot, constant bytes, ..., constant
        bytes) and its constants, one before each slot and one after the last."""
        fmt, constants, pos = ["<"], [], 0
        for at, code in self.slots:
            constants.append(bytes(self.buf[pos:at]))
            fmt += [f"{at - pos}s", code]
            pos = at + struct.calcsize("<" + code)
        constants.append(bytes(self.buf[pos:]))
        fmt.append(f"{len(self.buf) - pos}s")
        return struct.Struct("".join(fmt)), constants


def _covariance(values: tuple[float, ...] | list[float], name: str) -> tuple[float, ...]:
    values = tuple(float(v) for v in values)
    if len(values) != 36:
        raise ValueError(f"{name} has {len(values)} values, not 36")
    return values


def _count(values: tuple[float, ...] | list[float], n: int, what: str) -> None:
    if len(values) != n:
        raise ValueError(f"{what}: {len(values)} values, not {n}")


class OdometryWriter:
    """nav_msgs/Odometry with fixed frames and covariances: :meth:`pack` takes the stamp, the
    pose (position x y z, orientation x y z w) and the twist (linear x y z, angular x y z)."""

    def __init__(self, frame_id: str, child_frame_id: str,
                 pose_covariance: tuple[float, ...] | list[float] = (0.0,) * 36,
                 twist_covariance: tuple[float, ...] | list[float] = (0.0,) * 36) -> None:
        out = _Layout()
        out.header(frame_id)
        out.string(child_frame_id)
        out.slot("7d", 8)
        out.doubles(_covariance(pose_covariance, "pose covariance"))
        out.slot("6d", 8)
        out.doubles(_covariance(twist_covariance, "twist covariance"))
        self._struct, self._constants = out.compile()

    def pack(self, sec: int, nanosec: int, pose: tuple[float, ...],
             twist: tuple[float, ...]) -> bytes:
        if len(pose) != 7 or len(twist) != 6:
            _count(pose, 7, "pose")
            _count(twist, 6, "twist")
        c0, c1, c2, c3 = self._constants
        return self._struct.pack(c0, sec, nanosec, c1, *pose, c2, *twist, c3)


class JointStateWriter:
    """sensor_msgs/JointState with fixed names and frame: ``fields`` says which of position,
    velocity and effort it carries (one value per name each; the others empty), :meth:`pack`
    takes the stamp and the values of those fields, in name order."""

    def __init__(self, names: tuple[str, ...] | list[str],
                 fields: tuple[bool, bool, bool], frame_id: str = "") -> None:
        out = _Layout()
        out.header(frame_id)
        out.u32(len(names))
        for name in names:
            out.string(name)
        n = self.size = len(names)
        self._fields = sum(map(bool, fields))
        for present in fields:
            out.u32(n if present else 0)
            if present and n:
                out.slot(f"{n}d", 8)
        self._struct, self._constants = out.compile()

    def pack(self, sec: int, nanosec: int, *values: tuple[float, ...] | list[float]) -> bytes:
        """``values``: one sequence per field carried (``len(names)`` numbers each)."""
        if len(values) != self._fields:
            raise ValueError(f"{len(values)} fields given, {self._fields} carried")
        n = self.size
        for field in values:
            if len(field) != n:
                _count(field, n, "a JointState field")
        c = self._constants
        if not self.size or not values:  # no slot but the stamp
            return self._struct.pack(c[0], sec, nanosec, c[1])
        if len(values) == 1:
            return self._struct.pack(c[0], sec, nanosec, c[1], *values[0], c[2])
        if len(values) == 2:
            return self._struct.pack(c[0], sec, nanosec, c[1], *values[0], c[2], *values[1],
                                     c[3])
        return self._struct.pack(c[0], sec, nanosec, c[1], *values[0], c[2], *values[1], c[3],
                                 *values[2], c[4])


class TFMessageWriter:
    """tf2_msgs/TFMessage with fixed transforms, (parent, child) frames each: :meth:`pack` takes
    one (sec, nanosec, translation x y z, rotation x y z w) per transform."""

    def __init__(self, frames: list[tuple[str, str]]) -> None:
        out = _Layout()
        out.u32(len(frames))
        for parent, child in frames:
            out.header(parent)
            out.string(child)
            out.slot("7d", 8)
        self._struct, self._constants = out.compile()
        self._pairs = list(zip(self._constants[:-1:2], self._constants[1:-1:2], strict=True))

    def pack(self, transforms: list[tuple[float, ...]]) -> bytes:
        if len(transforms) != len(self._pairs):
            raise ValueError(f"{len(transforms)} transforms given, {len(self._pairs)} laid out")
        args: list = []
        for (before, between), t in zip(self._pairs, transforms, strict=True):
            if len(t) != 9:
                _count(t, 9, "a transform (sec, nanosec, translation, rotation)")
            args += (before, t[0], t[1], between, *t[2:])
        return self._struct.pack(*args, self._constants[-1])


class Vector3StampedWriter:
    """geometry_msgs/Vector3Stamped with a fixed frame: :meth:`pack` takes the stamp and x y z."""

    def __init__(self, frame_id: str) -> None:
        out = _Layout()
        out.header(frame_id)
        out.slot("3d", 8)
        self._struct, self._constants = out.compile()

    def pack(self, sec: int, nanosec: int, x: float, y: float, z: float) -> bytes:
        c0, c1, c2 = self._constants
        return self._struct.pack(c0, sec, nanosec, c1, x, y, z, c2)


_CLOCK = struct.Struct("<4siI")


def clock_bytes(sec: int, nanosec: int) -> bytes:
    """rosgraph_msgs/Clock."""
    return _CLOCK.pack(b"\x00\x01\x00\x00", sec, nanosec)
