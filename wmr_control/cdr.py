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

import struct
from types import SimpleNamespace as View

#: Encapsulation identifier (first two bytes) -> struct byte order: CDR_BE, CDR_LE.
_ORDER = {b"\x00\x00": ">", b"\x00\x01": "<"}
_HEADER = 4  # encapsulation header; alignment counts from its end
_STRUCTS = {e: (struct.Struct(e + "I"), struct.Struct(e + "iI")) for e in _ORDER.values()}


def _order(data: bytes) -> str | None:
    return _ORDER.get(bytes(data[:2]))


def _align(pos: int, size: int) -> int:
    return _HEADER + ((pos - _HEADER + size - 1) & -size)


class _Reader:
    """Reads primitives at CDR alignment from ``pos`` on."""

    __slots__ = ("data", "pos", "e", "u32", "stamp")

    def __init__(self, data: bytes, e: str) -> None:
        self.data = data
        self.pos = _HEADER
        self.e = e
        self.u32, self.stamp = _STRUCTS[e]

    def uint32(self) -> int:
        self.pos = _align(self.pos, 4)
        (value,) = self.u32.unpack_from(self.data, self.pos)
        self.pos += 4
        return value

    def string(self) -> str:
        n = self.uint32()  # length with the terminating NUL
        if n == 0 or self.pos + n > len(self.data):
            raise ValueError("CDR string runs past the end")
        text = bytes(self.data[self.pos:self.pos + n - 1]).decode("utf-8")
        self.pos += n
        return text

    def doubles(self, count: int) -> tuple[float, ...]:
        if count == 0:
            return ()
        self.pos = _align(self.pos, 8)
        values = struct.unpack_from(f"{self.e}{count}d", self.data, self.pos)
        self.pos += 8 * count
        return values

    def skip_doubles(self, count: int) -> None:
        self.pos = _align(self.pos, 8) + 8 * count
        if self.pos > len(self.data):
            raise ValueError("CDR doubles run past the end")

    def double_sequence(self) -> tuple[float, ...]:
        n = self.uint32()
        if 8 * n > len(self.data):
            raise ValueError("CDR sequence runs past the end")
        return self.doubles(n)

    def header(self) -> View:
        self.pos = _align(self.pos, 4)
        sec, nanosec = self.stamp.unpack_from(self.data, self.pos)
        self.pos += 8
        return View(stamp=View(sec=sec, nanosec=nanosec), frame_id=self.string())


def _reader(data: bytes) -> _Reader | None:
    e = _order(data)
    return None if e is None else _Reader(data, e)


def _xyz(values: tuple[float, ...]) -> View:
    return View(x=values[0], y=values[1], z=values[2])


def read_odometry(data: bytes) -> View | None:
    """nav_msgs/Odometry: header, child_frame_id, pose.pose (position, orientation) and
    twist.twist (linear, angular); the covariances are skipped."""
    r = _reader(data)
    if r is None:
        return None
    try:
        header = r.header()
        child = r.string()
        p = r.doubles(7)  # position x y z, orientation x y z w
        r.skip_doubles(36)
        v = r.doubles(6)  # linear x y z, angular x y z
        r.skip_doubles(36)  # (bytes cut short there too are refused)
    except struct.error as exc:
        raise ValueError(f"CDR Odometry too short: {exc}") from None
    return View(header=header, child_frame_id=child,
                pose=View(pose=View(position=_xyz(p[:3]),
                                    orientation=View(x=p[3], y=p[4], z=p[5], w=p[6]))),
                twist=View(twist=View(linear=_xyz(v[:3]), angular=_xyz(v[3:]))))


def read_joint_state(data: bytes) -> View | None:
    """sensor_msgs/JointState: header, name, position, velocity, effort."""
    r = _reader(data)
    if r is None:
        return None
    try:
        header = r.header()
        count = r.uint32()
        if 5 * count > len(data):
            raise ValueError("CDR name sequence runs past the end")
        names = [r.string() for _ in range(count)]
        position, velocity, effort = (r.double_sequence() for _ in range(3))
    except struct.error as exc:
        raise ValueError(f"CDR JointState too short: {exc}") from None
    return View(header=header, name=names, position=position, velocity=velocity, effort=effort)


def read_vector3_stamped(data: bytes) -> View | None:
    """geometry_msgs/Vector3Stamped: header, vector."""
    r = _reader(data)
    if r is None:
        return None
    try:
        header = r.header()
        vector = _xyz(r.doubles(3))
    except struct.error as exc:
        raise ValueError(f"CDR Vector3Stamped too short: {exc}") from None
    return View(header=header, vector=vector)
