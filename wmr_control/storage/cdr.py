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
#: Per byte order: a uint32, and the header's stamp (int32 sec, uint32 nanosec) with the
#: length of its frame_id.
_STRUCTS = {e: (struct.Struct(e + "I"), struct.Struct(e + "iII")) for e in _ORDER.values()}


def _align(pos: int, size: int) -> int:
    return _HEADER + ((pos - _HEADER + size - 1) & -size)


def _string(data: bytes, pos: int, u32: struct.Struct) -> tuple[str, int]:
    """The string at ``pos`` (aligned first) and the position after it."""
    pos = _HEADER + ((pos - _HEADER + 3) & -4)
    (n,) = u32.unpack_from(data, pos)  # length with the terminating NUL
    end = pos + 4 + n
    if n == 0 or end > len(data):
        raise ValueError("CDR string runs past the end")
    return data[pos + 4:end - 1].decode("utf-8"), end


def _doubles(data: bytes, pos: int, count: int, e: str) -> tuple[tuple[float, ...], int]:
    if count == 0:
        return (), pos
    pos = _HEADER + ((pos - _HEADER + 7) & -8)
    end = pos + 8 * count
    if end > len(data):
        raise ValueError("CDR doubles run past the end")
    return struct.unpack_from(f"{e}{count}d", data, pos), end


def _header(data: bytes) -> tuple[View, int, str, struct.Struct] | None:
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
    frame = data[_HEADER + 12:end - 1].decode("utf-8")
    return View(stamp=View(sec=sec, nanosec=nanosec), frame_id=frame), end, e, u32


def _xyz(values: tuple[float, ...]) -> View:
    return View(x=values[0], y=values[1], z=values[2])


def read_odometry(data: bytes) -> View | None:
    """nav_msgs/Odometry: header, child_frame_id, pose.pose (position, orientation) and
    twist.twist (linear, angular); the covariances are skipped."""
    start = _header(data)
    if start is None:
        return None
    header, pos, e, u32 = start
    try:
        child, pos = _string(data, pos, u32)
    except struct.error:
        raise ValueError("CDR Odometry cut short") from None
    p, pos = _doubles(data, pos, 7, e)  # position x y z, orientation x y z w
    v, pos = _doubles(data, pos + 8 * 36, 6, e)  # after the pose covariance: linear, angular
    if pos + 8 * 36 > len(data):  # the twist covariance
        raise ValueError("CDR doubles run past the end")
    return View(header=header, child_frame_id=child,
                pose=View(pose=View(position=_xyz(p[:3]),
                                    orientation=View(x=p[3], y=p[4], z=p[5], w=p[6]))),
                twist=View(twist=View(linear=_xyz(v[:3]), angular=_xyz(v[3:]))))


def read_joint_state(data: bytes) -> View | None:
    """sensor_msgs/JointState: header, name, position, velocity, effort."""
    start = _header(data)
    if start is None:
        return None
    header, pos, e, u32 = start
    try:
        pos = _HEADER + ((pos - _HEADER + 3) & -4)
        (count,) = u32.unpack_from(data, pos)
        if 5 * count > len(data):
            raise ValueError("CDR name sequence runs past the end")
        pos += 4
        names = []
        for _ in range(count):
            name, pos = _string(data, pos, u32)
            names.append(name)
        fields = []
        for _ in range(3):  # position, velocity, effort
            pos = _HEADER + ((pos - _HEADER + 3) & -4)
            (count,) = u32.unpack_from(data, pos)
            values, pos = _doubles(data, pos + 4, count, e)
            fields.append(values)
    except struct.error:
        raise ValueError("CDR JointState cut short") from None
    return View(header=header, name=names, position=fields[0], velocity=fields[1],
                effort=fields[2])


def read_vector3_stamped(data: bytes) -> View | None:
    """geometry_msgs/Vector3Stamped: header, vector."""
    start = _header(data)
    if start is None:
        return None
    header, pos, e, _ = start
    vector, _ = _doubles(data, pos, 3, e)
    return View(header=header, vector=_xyz(vector))
