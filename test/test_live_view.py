"""The live view's server (storage/live_view.py) against a headless WebSocket client: what it
advertises, what a subscriber receives (decoded from the advertised schema by
mcap-ros2-support), latched topics for late subscribers, bad clients and many clients. No ROS:
the payloads are serialized here with rosbags."""

import socket

import numpy as np
import pytest
from foxglove_client import LiveClient

from wmr_control.storage.bag_storage import typestore
from wmr_control.storage.live_view import LiveView, LiveViewError, ros2msg_schema

STORE = typestore()
ODOM, STRING = "nav_msgs/msg/Odometry", "std_msgs/msg/String"
LIVE_TYPES = ("nav_msgs/msg/Odometry", "nav_msgs/msg/Path", "sensor_msgs/msg/JointState",
              "geometry_msgs/msg/Vector3Stamped", "geometry_msgs/msg/TwistStamped",
              "tf2_msgs/msg/TFMessage", "std_msgs/msg/String",
              "visualization_msgs/msg/MarkerArray", "diagnostic_msgs/msg/DiagnosticArray")


def odometry(x: float, sec: int = 1):
    T = STORE.types
    msg = T[ODOM](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=sec,
                                                                              nanosec=5),
                                        frame_id="odom"),
        child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=x, y=-2.5, z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.6, w=0.8)),
            covariance=np.arange(36, dtype=float)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](
                linear=T["geometry_msgs/msg/Vector3"](x=0.3, y=0.0, z=0.0),
                angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=-0.1)),
            covariance=np.zeros(36)))
    return bytes(STORE.serialize_cdr(msg, ODOM))


def string(text: str) -> bytes:
    return bytes(STORE.serialize_cdr(STORE.types[STRING](data=text), STRING))


@pytest.fixture
def view():
    v = LiveView(port=0)
    yield v
    v.close()


@pytest.mark.parametrize("msgtype", LIVE_TYPES)
def test_every_schema_is_the_type_with_its_dependencies(msgtype):
    """The schema a client gets names each type it uses once, after the separator MCAP's
    ros2msg schemas use, and starts with the type's own fields."""
    text = ros2msg_schema(msgtype).decode()
    parts = text.split("\n" + "=" * 80 + "\n")
    own = STORE.fielddefs[msgtype][1]
    assert [line.split()[1] for line in parts[0].strip().splitlines()
            if line and not line.startswith("#") and "=" not in line] == [f[0] for f in own]
    names = [p.splitlines()[0].removeprefix("MSG: ") for p in parts[1:]]
    assert len(names) == len(set(names))  # each dependency once


def test_unknown_type_is_refused_in_one_line(view):
    with pytest.raises(LiveViewError, match="no definition of my_msgs/msg/Nothing"):
        view.add_topic("/x", "my_msgs/msg/Nothing")


def test_a_subscriber_decodes_what_was_published(view):
    view.add_topic("/odom", ODOM)
    client = LiveClient(view.url)
    try:
        client.wait_for_channels(["/odom"])
        channel = client.channels["/odom"]
        assert (channel["encoding"], channel["schemaEncoding"], channel["schemaName"]) == (
            "cdr", "ros2msg", ODOM)
        assert client.server_info["op"] == "serverInfo"
        client.start()
        client.subscribe(["/odom"])
        assert view.wait_for_subscribers(["/odom"])
        for k in range(3):
            view.publish("/odom", odometry(1.0 + k), log_time_ns=7_000 + k)
        assert client.wait_for("/odom", 3)
        got = client.decoded("/odom")
        assert [t for t, _ in got] == [7_000, 7_001, 7_002]
        msg = got[2][1]
        assert (msg.header.stamp.sec, msg.header.stamp.nanosec, msg.header.frame_id) == (
            1, 5, "odom")
        assert (msg.pose.pose.position.x, msg.pose.pose.position.y) == (3.0, -2.5)
        assert msg.pose.pose.orientation.z == 0.6 and msg.twist.twist.angular.z == -0.1
        assert list(msg.pose.covariance) == list(range(36))
        assert msg.child_frame_id == "base_link"
    finally:
        client.close()


def test_a_latched_topic_reaches_a_client_that_subscribes_later(view):
    """The robot model published once, before anyone connected, still reaches each client
    that subscribes afterwards; a data topic published before the subscription does not."""
    view.add_topic("/robot_description", STRING, latched=True)
    view.add_topic("/odom", ODOM)
    view.publish("/robot_description", string("<robot name='a'/>"), 11)
    view.publish("/robot_description", string("<robot name='b'/>"), 12)  # the last one counts
    view.publish("/odom", odometry(1.0), 13)
    clients = []
    try:
        for _ in range(2):
            client = LiveClient(view.url)
            clients.append(client)
            client.wait_for_channels(["/robot_description", "/odom"])
            client.start()
            client.subscribe(["/robot_description", "/odom"])
            assert client.wait_for("/robot_description")
            assert view.wait_for_subscribers(["/odom"], count=len(clients))
        view.publish("/odom", odometry(2.0), 14)
        for client in clients:
            assert client.wait_for("/odom")
            assert [m.data for _, m in client.decoded("/robot_description")][-1] == (
                "<robot name='b'/>")
            assert [m.pose.pose.position.x for _, m in client.decoded("/odom")] == [2.0]
    finally:
        for client in clients:
            client.close()


def test_bad_clients_get_a_status_and_the_server_carries_on(view, caplog):
    """Malformed JSON, an unknown opcode, a subscription to a channel that does not exist,
    and a client that leaves mid-stream: each is answered or dropped, and a well-behaved
    client keeps receiving."""
    view.add_topic("/odom", ODOM)
    bad, good = LiveClient(view.url), LiveClient(view.url)
    try:
        for c in (bad, good):
            c.wait_for_channels(["/odom"])
            c.start()
        bad.send_raw("{not json")
        bad.send_raw(b"\x99\x00\x01")
        bad.send_raw('{"op": "subscribe", "subscriptions": [{"id": 1, "channelId": 99999}]}')
        bad.subscribe(["/odom"])
        good.subscribe(["/odom"])
        assert view.wait_for_subscribers(["/odom"], count=2)
        view.publish("/odom", odometry(1.0), 1)
        assert bad.wait_for("/odom") and good.wait_for("/odom")
        assert len(bad.status) == 3 and all(s["level"] == 2 for s in bad.status)  # errors
        assert not good.status
        logged = [r.getMessage() for r in caplog.records if r.name.startswith("foxglove")]
        assert any("Invalid message" in m for m in logged), logged  # and logged
        assert any("unknown channel: 99999" in m for m in logged), logged
        bad.close()  # mid-stream
        assert view.wait_for_subscribers(["/odom"], count=1)
        for k in range(2, 6):
            view.publish("/odom", odometry(float(k)), k)
        assert good.wait_for("/odom", 5)
        assert view.subscribers("/odom") == 1
    finally:
        bad.close()
        good.close()


def test_twenty_clients_at_once(view):
    view.add_topic("/odom", ODOM)
    clients = [LiveClient(view.url) for _ in range(20)]
    try:
        for c in clients:
            c.wait_for_channels(["/odom"])
            c.start()
            c.subscribe(["/odom"])
        assert view.wait_for_subscribers(["/odom"], count=20)
        view.publish("/odom", odometry(4.0), 1)
        assert all(c.wait_for("/odom") for c in clients)
        assert {c.decoded("/odom")[0][1].pose.pose.position.x for c in clients} == {4.0}
    finally:
        for c in clients:
            c.close()


def test_closing_disconnects_every_client(view):
    view.add_topic("/odom", ODOM)
    client = LiveClient(view.url)
    client.wait_for_channels(["/odom"])
    client.start()
    view.close()
    assert client.wait_closed()
    client.close()


def test_a_port_in_use_is_refused_in_one_line():
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        with pytest.raises(LiveViewError, match=f"cannot serve Foxglove on 127.0.0.1:{port}"):
            LiveView(port=port)

