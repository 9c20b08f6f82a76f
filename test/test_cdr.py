"""The light CDR readers give the serialized message's fields bit for bit (against rclpy's and
rosbags' serializers, both byte orders), and refuse what they cannot read."""

import math
import struct

import numpy as np
import pytest
from geometry_msgs.msg import TransformStamped, Vector3Stamped
from nav_msgs.msg import Odometry
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from tf2_msgs.msg import TFMessage

from wmr_control.storage.bag_storage import typestore
from wmr_control.storage.cdr import (
    JointStateWriter,
    OdometryWriter,
    Reader,
    TFMessageWriter,
    Vector3StampedWriter,
    clock_bytes,
    read_clock,
    read_joint_state,
    read_odometry,
    read_vector3_stamped,
)

RNG = np.random.default_rng(7)
FRAMES = ["", "o", "odom", "robot1/odom", "base_link_", "äö/x"]  # lengths that pad differently


def _numbers(n: int) -> list[float]:
    values = list(RNG.normal(0.0, 1e3, n) * 10.0 ** RNG.integers(-12, 12, n))
    return [math.nextafter(v, math.inf) for v in values]  # the last bit matters


def _odometry(frame: str, child: str) -> Odometry:
    msg = Odometry()
    msg.header.stamp.sec, msg.header.stamp.nanosec = int(RNG.integers(-2**31, 2**31)), 999_999_999
    msg.header.frame_id, msg.child_frame_id = frame, child
    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    p.x, p.y, p.z, q.x, q.y, q.z, q.w = _numbers(7)
    msg.pose.covariance = _numbers(36)
    v = msg.twist.twist
    v.linear.x, v.linear.y, v.linear.z, v.angular.x, v.angular.y, v.angular.z = _numbers(6)
    msg.twist.covariance = _numbers(36)
    return msg


def _joint_state(frame: str, names: list[str], lengths: tuple[int, int, int]) -> JointState:
    msg = JointState(name=names, position=_numbers(lengths[0]), velocity=_numbers(lengths[1]),
                     effort=_numbers(lengths[2]))
    msg.header.stamp.sec, msg.header.stamp.nanosec = 3, 5
    msg.header.frame_id = frame
    return msg


def _same_header(view, msg) -> None:
    assert (view.header.stamp.sec, view.header.stamp.nanosec, view.header.frame_id) == (
        msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id)


def _odometry_matches(view, msg) -> None:
    _same_header(view, msg)
    assert view.child_frame_id == msg.child_frame_id
    for part in ("position", "orientation"):
        a, b = getattr(view.pose.pose, part), getattr(msg.pose.pose, part)
        for axis in ("x", "y", "z") + (("w",) if part == "orientation" else ()):
            assert getattr(a, axis) == getattr(b, axis)
    for part in ("linear", "angular"):
        a, b = getattr(view.twist.twist, part), getattr(msg.twist.twist, part)
        assert (a.x, a.y, a.z) == (b.x, b.y, b.z)


def _rosbags(value, store):
    """The rosbags message of an rclpy message, field by field."""
    if isinstance(value, (str, int, float)):
        return value
    if not hasattr(value, "get_fields_and_field_types"):  # a sequence
        values = list(value)
        if values and hasattr(values[0], "get_fields_and_field_types"):  # of messages
            return [_rosbags(v, store) for v in values]
        return values if values and isinstance(values[0], str) else np.array(values, dtype=float)
    cls = store.types[f"{type(value).__module__.split('.')[0]}/msg/{type(value).__name__}"]
    return cls(**{f: _rosbags(getattr(value, f), store)
                  for f in value.get_fields_and_field_types()})


def _rosbags_bytes(msg, typename: str, little_endian: bool) -> bytes:
    store = typestore()
    return bytes(store.serialize_cdr(_rosbags(msg, store), typename,
                                     little_endian=little_endian))


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("child", FRAMES[:4])
def test_odometry_fields_bit_for_bit(frame, child):
    msg = _odometry(frame, child)
    _odometry_matches(read_odometry(serialize_message(msg)), msg)
    for little in (True, False):
        _odometry_matches(read_odometry(_rosbags_bytes(msg, "nav_msgs/msg/Odometry", little)),
                          msg)


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("names, lengths", [
    (["left_wheel_joint", "right_wheel_joint"], (2, 2, 2)),
    (["right_wheel_joint", "left_wheel_joint"], (0, 2, 0)),  # empty sequences pad nothing
    (["a", "bc", "def", "ghij", "klmno"], (5, 0, 5)),
    ([], (0, 0, 0)),
    (["j"], (3, 1, 0)),  # lengths that do not match the names are read as they are
])
def test_joint_state_fields_bit_for_bit(frame, names, lengths):
    msg = _joint_state(frame, names, lengths)
    for data in (serialize_message(msg),
                 _rosbags_bytes(msg, "sensor_msgs/msg/JointState", True),
                 _rosbags_bytes(msg, "sensor_msgs/msg/JointState", False)):
        view = read_joint_state(data)
        _same_header(view, msg)
        assert view.name == list(msg.name)
        for field in ("position", "velocity", "effort"):
            assert list(getattr(view, field)) == list(getattr(msg, field))


@pytest.mark.parametrize("frame", FRAMES)
def test_vector3_stamped_fields_bit_for_bit(frame):
    msg = Vector3Stamped()
    msg.header.frame_id = frame
    msg.vector.x, msg.vector.y, msg.vector.z = _numbers(3)
    for data in (serialize_message(msg),
                 _rosbags_bytes(msg, "geometry_msgs/msg/Vector3Stamped", False)):
        view = read_vector3_stamped(data)
        _same_header(view, msg)
        assert (view.vector.x, view.vector.y, view.vector.z) == (msg.vector.x, msg.vector.y,
                                                                 msg.vector.z)


def test_other_encapsulations_are_left_to_the_usual_deserializer():
    data = bytearray(serialize_message(_odometry("odom", "base_link")))
    data[1] = 0x07  # XCDR2, little endian: not read here
    assert read_odometry(bytes(data)) is None
    assert read_joint_state(bytes(data)) is None
    assert read_vector3_stamped(b"") is None


def test_bytes_cut_short_raise_value_error():
    # rosbags' bytes end where the message does (rclpy's may carry a few bytes more)
    odom = _rosbags_bytes(_odometry("odom", "base_link"), "nav_msgs/msg/Odometry", True)
    joints = _rosbags_bytes(_joint_state("", ["left_wheel_joint", "right_wheel_joint"],
                                         (2, 2, 2)), "sensor_msgs/msg/JointState", True)
    for read, data in ((read_odometry, odom), (read_joint_state, joints)):
        for cut in (6, 20, len(data) // 2, len(data) - 1):
            with pytest.raises(ValueError):
                read(data[:cut])
    with pytest.raises(ValueError):  # a sequence announcing more elements than there are bytes
        read_joint_state(joints[:20] + b"\xff\xff\xff\x0f" + joints[24:])  # names


def test_a_string_without_its_terminating_nul_is_refused():
    """CDR's strings end in a NUL that their length counts: 'odomX' with the X where the NUL
    belongs was read as 'odom' (rclpy reads 'odomX'), also by a Reader holding the layout."""
    m = Odometry()
    m.header.frame_id, m.child_frame_id = "odom", "base_link"
    m.pose.pose.orientation.w = 1.0
    good = bytes(serialize_message(m))
    at = good.index(b"odom\x00")
    header = good[:at + 4] + b"X" + good[at + 5:]
    at = good.index(b"base_link\x00")
    child = good[:at + 9] + b"X" + good[at + 10:]
    reader = Reader("odometry")
    assert reader(good).header.frame_id == "odom"  # the layout kept
    for bad in (header, child):
        with pytest.raises(ValueError):
            read_odometry(bad)
        with pytest.raises(ValueError):
            reader(bad)
    assert read_odometry(good).header.frame_id == "odom"


def test_the_nodes_inputs_read_as_views_with_an_rclpy_stamp_and_garbage_is_rejected():
    """The controllers' and the plant's subscriptions take serialized messages
    (nodes.messages.light): a view of the fields, its stamp an rclpy Time where it is to go
    into an outgoing rclpy message as is (the nodes' own, written serialized, take the view's
    sec and nanosec: rclpy_stamp=False); bytes that are no such message are a logged
    rejection, never an exception in the executor."""
    from builtin_interfaces.msg import Time

    from wmr_control.nodes.messages import light, read_message

    odom = _odometry("odom", "base_link")
    odom.header.stamp = Time(sec=12, nanosec=345)
    view = read_message(serialize_message(odom), Odometry)
    assert isinstance(view.header.stamp, Time) and view.header.stamp == odom.header.stamp
    assert view.pose.pose.position.x == odom.pose.pose.position.x
    assert view.twist.twist.angular.z == odom.twist.twist.angular.z
    got, rejected = [], []
    callback = light(Odometry, "odom", got.append, lambda topic, why: rejected.append((topic, why)))
    callback(b"\x00\x01\x00\x00" + b"\xff" * 7)  # classic CDR, cut short
    callback(b"not a message at all")
    assert got == [] and rejected == [("odom", "not a nav_msgs/Odometry")] * 2
    callback(serialize_message(odom))
    assert len(got) == 1 and got[0].child_frame_id == "base_link"
    assert isinstance(got[0].header.stamp, Time)
    plain = light(Odometry, "odom", got.append, rejected.append, rclpy_stamp=False)
    for _ in range(2):  # the second with the layout kept
        plain(serialize_message(odom))
        assert (got[-1].header.stamp.sec, got[-1].header.stamp.nanosec) == (12, 345)
        assert not isinstance(got[-1].header.stamp, Time)


def test_the_monitor_drops_bytes_that_are_no_message():
    """One malformed message on a signal topic ended wmr bringup (the monitor deserialized it
    without a guard, found by a hostile pass); it is no sample, and the run goes on."""
    import rclpy

    from wmr_control.model.robot import RobotParams
    from wmr_control.nodes.harness import Monitor

    context = rclpy.Context()
    rclpy.init(context=context)
    try:
        monitor = Monitor(RobotParams(), context=context)
        for topic, msg_type in (("joint_states", JointState), ("odom", Odometry),
                                ("tracking_error", Vector3Stamped)):
            record = monitor._recorder_for(topic, msg_type, 1.0)
            record(b"\x00\x01\x00\x00" + b"\xff" * 9)
            record(b"garbage")
        assert all(monitor.builder.count(part) == 0 for part in ("wheels", "pose", "errors"))
        odom = _odometry("odom", "base_link")
        monitor._recorder_for("odom", Odometry, 1.0)(serialize_message(odom))
        assert monitor.builder.count("pose") == 1
        monitor.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


# Writing -------------------------------------------------------------------------------------
# rosbags' little-endian bytes are those rmw_fastrtps publishes for an rclpy message (zero
# padding, no trailing padding; test_nodes checks the wire itself): the writers' must equal them
# byte for byte, and rclpy must read them back as the same message.

def _written_as(data: bytes, msg, typename: str) -> None:
    assert data == _rosbags_bytes(msg, typename, True)
    assert deserialize_message(data, type(msg)) == msg


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("child", FRAMES[:4])
def test_odometry_writer_writes_the_message_byte_for_byte(frame, child):
    first = _odometry(frame, child)
    writer = OdometryWriter(frame, child, list(first.pose.covariance), first.twist.covariance)
    for msg in (first, _odometry(frame, child)):  # the same writer again, other numbers
        msg.pose.covariance, msg.twist.covariance = first.pose.covariance, first.twist.covariance
        p, q, v = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
        data = writer.pack(msg.header.stamp.sec, msg.header.stamp.nanosec,
                           (p.x, p.y, p.z, q.x, q.y, q.z, q.w),
                           (v.linear.x, v.linear.y, v.linear.z, v.angular.x, v.angular.y,
                            v.angular.z))
        _written_as(data, msg, "nav_msgs/msg/Odometry")
    with pytest.raises(ValueError):
        OdometryWriter("odom", "base_link", [0.0] * 35)


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("names, fields", [
    (["left_wheel_joint", "right_wheel_joint"], (True, True, True)),
    (["left_wheel_joint", "right_wheel_joint"], (False, True, False)),
    (["left_wheel_joint", "right_wheel_joint"], (False, False, True)),
    (["a", "bc", "def", "ghij", "klmno"], (True, False, True)),
    ([], (False, False, False)),
    ([], (True, True, False)),
    (["j"], (False, True, True)),
])
def test_joint_state_writer_writes_the_message_byte_for_byte(frame, names, fields):
    writer = JointStateWriter(names, fields, frame)
    for _ in range(2):
        msg = _joint_state(frame, names, tuple(len(names) * f for f in fields))
        carried = [getattr(msg, f) for f, on in zip(("position", "velocity", "effort"), fields,
                                                    strict=True) if on]
        data = writer.pack(msg.header.stamp.sec, msg.header.stamp.nanosec, *carried)
        _written_as(data, msg, "sensor_msgs/msg/JointState")
    with pytest.raises(ValueError):  # a field too many
        writer.pack(0, 0, *carried, [])


@pytest.mark.parametrize("frames", [[], [("odom", "base_link")],
                                    [("odom", "base_link"), ("base_link", "right_wheel"),
                                     ("b", "äö/left_wheel")]])
def test_tf_message_writer_writes_the_message_byte_for_byte(frames):
    writer = TFMessageWriter(frames)
    for _ in range(2):
        msg = TFMessage()
        packed = []
        for parent, child in frames:
            t = TransformStamped()
            t.header.stamp.sec, t.header.stamp.nanosec = int(RNG.integers(0, 2**31)), 7
            t.header.frame_id, t.child_frame_id = parent, child
            tr, r = t.transform.translation, t.transform.rotation
            tr.x, tr.y, tr.z, r.x, r.y, r.z, r.w = _numbers(7)
            msg.transforms.append(t)
            packed.append((t.header.stamp.sec, 7, tr.x, tr.y, tr.z, r.x, r.y, r.z, r.w))
        _written_as(writer.pack(packed), msg, "tf2_msgs/msg/TFMessage")
    with pytest.raises(ValueError):
        writer.pack(packed + [(0, 0, *[0.0] * 7)])


@pytest.mark.parametrize("frame", FRAMES)
def test_vector3_stamped_writer_and_clock_write_the_message_byte_for_byte(frame):
    msg = Vector3Stamped()
    msg.header.frame_id = frame
    msg.header.stamp.sec, msg.header.stamp.nanosec = 2**31 - 1, 999_999_999
    msg.vector.x, msg.vector.y, msg.vector.z = _numbers(3)
    _written_as(Vector3StampedWriter(frame).pack(2**31 - 1, 999_999_999, msg.vector.x,
                                                 msg.vector.y, msg.vector.z),
                msg, "geometry_msgs/msg/Vector3Stamped")
    clock = Clock()
    clock.clock.sec, clock.clock.nanosec = 12, 5_000_000
    _written_as(clock_bytes(12, 5_000_000), clock, "rosgraph_msgs/msg/Clock")


def test_the_writers_bytes_are_those_rmw_fastrtps_sends_for_the_rclpy_message(context):
    """On the wire, byte for byte: a publisher of the rclpy message and a publisher of the
    writer's bytes deliver the same serialized message (what every node of the lockstep loop
    publishes at every step)."""
    import rclpy
    from rclpy.experimental import EventsExecutor
    from ros_helpers import let_go, spin_until

    odom = _odometry("robot1/odom", "robot1/base_link")
    p, q, v = odom.pose.pose.position, odom.pose.pose.orientation, odom.twist.twist
    joints = _joint_state("", ["left_wheel_joint", "right_wheel_joint"], (2, 2, 2))
    tf = TFMessage(transforms=[TransformStamped(), TransformStamped()])
    for t, (parent, child) in zip(tf.transforms, [("odom", "base_link"),
                                                  ("base_link", "right_wheel")], strict=True):
        t.header.stamp.sec, t.header.frame_id, t.child_frame_id = 9, parent, child
        t.transform.translation.y, t.transform.rotation.w = -0.2, 1.0
    error = Vector3Stamped()
    error.header.frame_id = "base_link"
    error.vector.x, error.vector.z = 1e-5, 3.0
    clock = Clock()
    clock.clock.sec = 4
    cases = [
        (odom, OdometryWriter("robot1/odom", "robot1/base_link", odom.pose.covariance,
                              odom.twist.covariance).pack(
            odom.header.stamp.sec, odom.header.stamp.nanosec, (p.x, p.y, p.z, q.x, q.y, q.z, q.w),
            (v.linear.x, v.linear.y, v.linear.z, v.angular.x, v.angular.y, v.angular.z))),
        (joints, JointStateWriter(joints.name, (True, True, True)).pack(
            3, 5, joints.position, joints.velocity, joints.effort)),
        (tf, TFMessageWriter([("odom", "base_link"), ("base_link", "right_wheel")]).pack(
            [(9, 0, 0.0, -0.2, 0.0, 0.0, 0.0, 0.0, 1.0)] * 2)),
        (error, Vector3StampedWriter("base_link").pack(0, 0, 1e-5, 0.0, 3.0)),
        (clock, clock_bytes(4, 0)),
    ]
    node = rclpy.create_node("wire", context=context)
    executor = EventsExecutor(context=context)
    executor.add_node(node)
    try:
        received: dict[int, list[bytes]] = {}
        for k, (msg, data) in enumerate(cases):
            pub = node.create_publisher(type(msg), f"wire_{k}", 10)
            node.create_subscription(type(msg), f"wire_{k}", received.setdefault(k, []).append,
                                     10, raw=True)
            assert spin_until(executor, lambda pub=pub: pub.get_subscription_count() == 1)
            pub.publish(msg)
            pub.publish(data)
            assert spin_until(executor, lambda k=k: len(received[k]) == 2)
            assert received[k][0] == received[k][1] == data, type(msg).__name__
    finally:
        let_go(executor, node)


# Reading the same layout again ------------------------------------------------------------

def _reads_as_the_reader(reader, read, data) -> None:
    try:
        want = read(data)
    except ValueError:
        with pytest.raises(ValueError):
            reader(data)
        return
    assert repr(reader(data)) == repr(want)


@pytest.mark.parametrize("little", [True, False])
def test_a_reader_keeps_the_layout_and_reads_what_the_readers_read(little):
    """A topic's messages step after step (one layout, new numbers and covariances), then
    others: other frames or names of the same size, garbage in the padding (rclpy's
    serialize_message leaves it uninitialised), sequences of other lengths, bytes cut short
    or of another encapsulation. Every view is the general reader's, and a message of the
    kept layout is read with it (the layout stays)."""
    from wmr_control.storage.cdr import Reader

    def odometry(frame, child):
        return _rosbags_bytes(_odometry(frame, child), "nav_msgs/msg/Odometry", little)

    def joints(names, lengths, frame=""):
        return _rosbags_bytes(_joint_state(frame, names, lengths), "sensor_msgs/msg/JointState",
                              little)

    def vector(frame):
        msg = Vector3Stamped()
        msg.header.frame_id = frame
        msg.vector.x, msg.vector.y, msg.vector.z = _numbers(3)
        return _rosbags_bytes(msg, "geometry_msgs/msg/Vector3Stamped", little)

    wheels = ["left_wheel_joint", "right_wheel_joint"]
    cases = {
        "odometry": (read_odometry, [odometry("odom", "base_link") for _ in range(5)],
                     [odometry("odon", "base_link"), odometry("odom", "base_lin"),
                      odometry("", "base_link"),
                      serialize_message(_odometry("odom", "base_link"))]),
        "joint_state": (read_joint_state, [joints(wheels, (2, 2, 2)) for _ in range(5)],
                        [joints(wheels[::-1], (2, 2, 2)), joints(wheels, (2, 0, 4)),
                         joints(wheels, (0, 2, 2)), joints(wheels, (2, 2, 2), "x"),
                         joints(["a", "b"], (2, 2, 2)),
                         serialize_message(_joint_state("", wheels, (2, 2, 2)))]),
        "vector3_stamped": (read_vector3_stamped, [vector("base_link") for _ in range(5)],
                            [vector("base_lin"), vector("base_linx")]),
    }
    for kind, (read, same, others) in cases.items():
        reader = Reader(kind)
        _reads_as_the_reader(reader, read, same[0])
        kept = reader.layout
        for data in same[1:]:
            _reads_as_the_reader(reader, read, data)
            assert reader.layout is kept  # read with the kept layout
        shuffled = [*others, same[0], *others[::-1], same[1], same[1][:-3], same[1][:30],
                    b"\x00\x07" + same[1][2:], same[2]]
        for data in shuffled:
            _reads_as_the_reader(reader, read, data)
        garbage = bytearray(same[3])  # padding bytes are not read: the layout holds
        start = _header_end(same[3])
        for k in range(start, min(start + 3, len(garbage))):
            if garbage[k] == 0:
                garbage[k] = 0xA5
        kept = reader.layout
        _reads_as_the_reader(reader, read, bytes(garbage))
        assert reader.layout is kept


def _header_end(data: bytes) -> int:
    """Where the header's frame_id ends (its NUL; the padding after it)."""
    order = "<" if data[1] == 1 else ">"
    (n,) = struct.unpack_from(order + "I", data, 12)
    return 16 + n


@pytest.mark.parametrize("little", [True, False])
def test_clock_is_read_bit_for_bit(little):
    """The lockstep carrot takes /clock serialized too."""
    from wmr_control.storage.cdr import Reader

    reader = Reader("clock")
    for sec, nanosec in ((0, 0), (12, 5_000_000), (-2**31, 999_999_999), (2**31 - 1, 1)):
        clock = Clock()
        clock.clock.sec, clock.clock.nanosec = sec, nanosec
        for data in (_rosbags_bytes(clock, "rosgraph_msgs/msg/Clock", little),
                     serialize_message(clock)):
            for view in (read_clock(data), reader(data)):
                assert (view.clock.sec, view.clock.nanosec) == (sec, nanosec)
            assert reader.numbers(data) == (sec, nanosec)
    assert read_clock(b"\x00\x07" + bytes(10)) is None
    with pytest.raises(ValueError):
        read_clock(b"\x00\x01\x00\x00\x01")
