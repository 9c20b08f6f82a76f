"""The graph live in Foxglove: ``wmr bringup --foxglove`` (run_bringup with a live view) and the
``foxglove_bridge`` executable, checked with a headless WebSocket client whose payloads are
decoded by mcap-ros2-support from the schemas the server advertised."""

from __future__ import annotations

import re
import selectors
import threading
import time

import numpy as np
import pytest
import rclpy
from foxglove_client import LiveClient
from nav_msgs.msg import Odometry
from rclpy.experimental import EventsExecutor
from rclpy.parameter import Parameter
from ros_helpers import let_go, spin_until
from std_msgs.msg import String

from wmr_control.base.spec import ParameterError
from wmr_control.cli.main import main as wmr
from wmr_control.model.robot import RobotParams
from wmr_control.model.urdf import robot_urdf
from wmr_control.nodes.foxglove_bridge import FoxgloveBridge
from wmr_control.nodes.harness import LiveOptions, run_bringup
from wmr_control.nodes.messages import DATA_QOS, LATCHED_QOS

DURATION = 3.0  # s of lockstep graph time
WATCHED = ["/tf", "/odom", "/robot_description", "/markers"]
LEAVE_AFTER = 10  # odom messages the client that leaves mid-stream takes first
# A lockstep run goes as fast as it can, and the clients here share the test's interpreter:
# the view drops what a client cannot take in time (by design), so a few pairs, not all 600
MIN_PAIRS = 10


def wait_relaying(bridge: FoxgloveBridge, topics: list[str], timeout: float = 10.0) -> None:
    """Until the bridge takes each topic from its publisher (it subscribes when a client
    first asks: asynchronously, on its own thread)."""
    end = time.monotonic() + timeout
    while not all(bridge.relaying(t) for t in topics):
        assert time.monotonic() < end, [t for t in topics if not bridge.relaying(t)]
        time.sleep(0.005)  # polling the condition, bounded by the deadline


def stamp_ns(header) -> int:
    return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec


@pytest.fixture(scope="module")
def live_run():
    """One lockstep bringup served live: a client watching four topics, one that leaves
    mid-stream, one that sends garbage; and the same run without a view."""
    clients: dict[str, LiveClient] = {}
    leaving: list[threading.Thread] = []

    def ready(bridge: FoxgloveBridge) -> None:
        url = bridge.view.url
        watcher = clients["watcher"] = LiveClient(url)
        watcher.wait_for_channels(WATCHED)
        watcher.start().subscribe(WATCHED)
        leaver = clients["leaver"] = LiveClient(url)
        leaver.wait_for_channels(["/odom"])
        leaver.start().subscribe(["/odom"])
        bad = clients["bad"] = LiveClient(url).start()
        bad.send_raw("{not json")
        bad.send_raw(b"\x42\x00")
        assert bridge.view.wait_for_subscribers(WATCHED)
        assert bridge.view.wait_for_subscribers(["/odom"], count=2)
        wait_relaying(bridge, WATCHED)

        def leave() -> None:
            leaver.wait_for("/odom", LEAVE_AFTER, timeout=30)
            leaver.close()
        leaving.append(threading.Thread(target=leave))
        leaving[0].start()

    try:
        live = run_bringup("mixed", DURATION, lockstep=True, live=LiveOptions(port=0,
                                                                             ready=ready))
        for c in clients.values():
            assert c.wait_closed()  # the view closed with the run
    finally:
        for t in leaving:
            t.join(timeout=60)
        for c in clients.values():
            c.close()
    plain = run_bringup("mixed", DURATION, lockstep=True)
    return live, plain, clients


def test_the_run_is_unchanged_by_its_view(live_run):
    """Lockstep output with three clients connected (one leaving mid-stream, one sending
    garbage) is bit-identical to the run without a view."""
    live, plain, clients = live_run
    assert not live.interrupted
    assert live.series["t"][-1] == pytest.approx(DURATION)
    assert set(live.series) == set(plain.series)
    assert all(np.array_equal(live.series[k], plain.series[k]) for k in plain.series)
    assert len(clients["leaver"].messages["/odom"]) >= LEAVE_AFTER
    assert [s["level"] for s in clients["bad"].status] == [2, 2]  # both answered as errors


def test_tf_carries_the_odometry(live_run):
    """Each odom -> base_link transform on /tf equals the odom message of the same stamp."""
    _, _, clients = live_run
    watcher = clients["watcher"]
    odom = {stamp_ns(m.header): m.pose.pose for _, m in watcher.decoded("/odom")}
    tf = {}
    for _, msg in watcher.decoded("/tf"):
        for t in msg.transforms:
            if (t.header.frame_id, t.child_frame_id) == ("odom", "base_link"):
                tf[stamp_ns(t.header)] = t.transform
    common = sorted(set(odom) & set(tf))
    assert len(common) >= MIN_PAIRS, (len(odom), len(tf))
    for k in common:
        p, q, t = odom[k].position, odom[k].orientation, tf[k]
        assert (t.translation.x, t.translation.y, t.translation.z) == (p.x, p.y, p.z)
        assert (t.rotation.x, t.rotation.y, t.rotation.z, t.rotation.w) == (q.x, q.y, q.z, q.w)
    assert odom[common[-1]].position.x != odom[common[0]].position.x  # the robot moved


def test_the_robot_model_is_wmr_urdf(live_run, capsys):
    _, _, clients = live_run
    models = {m.data for _, m in clients["watcher"].decoded("/robot_description")}
    assert wmr(["urdf"]) == 0
    assert models == {capsys.readouterr().out} == {robot_urdf(RobotParams())}


def test_the_markers_show_the_run(live_run):
    """The footprint, the trail, the carrot, the segment to it and the errors' text, in odom."""
    _, _, clients = live_run
    arrays = [m for _, m in clients["watcher"].decoded("/markers")]
    assert arrays
    last = {m.ns: m for m in arrays[-1].markers}
    assert set(last) == {"footprint", "trail", "carrot", "segment", "errors"}
    assert {m.header.frame_id for m in last.values()} == {"odom"}
    assert re.fullmatch(r"e_l = [+-]\d+\.\d mm, e_theta = [+-]\d+\.\d\d deg", last["errors"].text)


def test_the_bridge_as_its_own_process(processes, context):
    """``foxglove_bridge`` started alone on port 0 logs its URL, advertises a topic once it has
    a publisher and relays what is published there."""
    node = rclpy.create_node("talker", context=context)
    pub = node.create_publisher(String, "robot_description", LATCHED_QOS)
    pub.publish(String(data="<robot name='r'/>"))
    proc = processes.start("foxglove_bridge", "--ros-args", "-p", "port:=0")
    url = None
    with selectors.DefaultSelector() as sel:  # the node's log, read with a deadline
        sel.register(proc.stderr, selectors.EVENT_READ)
        end = time.monotonic() + 60.0
        while url is None and time.monotonic() < end and sel.select(end - time.monotonic()):
            line = proc.stderr.readline()
            if not line:
                break  # it ended
            found = re.search(r"open (ws://127\.0\.0\.1:\d+)", line)
            url = found.group(1) if found else None
    assert url is not None, f"no URL logged (exit {proc.poll()})"
    client = LiveClient(url)
    try:
        client.wait_for_channels(["/robot_description"])
        client.start().subscribe(["/robot_description"])
        assert client.wait_for("/robot_description")
        assert client.decoded("/robot_description")[0][1].data == "<robot name='r'/>"
    finally:
        client.close()
        node.destroy_node()


@pytest.mark.parametrize("value, words", [(70000, "0..65535"), (-1, "0..65535"),
                                          ("", "address"), ("a b", "address")])
def test_bad_settings_are_refused(context, value, words):
    name = "port" if isinstance(value, int) else "address"
    with pytest.raises(ParameterError, match=words):
        FoxgloveBridge(context=context, parameter_overrides=[Parameter(name, value=value)])


def test_port_and_address_are_read_at_start(context):
    bridge = FoxgloveBridge(context=context, parameter_overrides=[Parameter("port", value=0)])
    try:
        for name, value in (("port", 9000), ("address", "0.0.0.0")):
            result = bridge.set_parameters([Parameter(name, value=value)])[0]
            assert not result.successful and "read at start" in result.reason
        assert bridge.view.port > 0
    finally:
        bridge.destroy_node()


def test_a_data_topic_is_read_only_once_a_client_watches_it(context):
    """No client, no reader on the graph: ``odom`` is advertised as soon as it has a
    publisher, and subscribed when a client first asks for it (kept after it leaves)."""
    talker = rclpy.create_node("talker", context=context)
    pub = talker.create_publisher(Odometry, "odom", DATA_QOS)
    bridge = FoxgloveBridge(context=context, parameter_overrides=[Parameter("port", value=0)])
    ex = EventsExecutor(context=context)
    for node in (talker, bridge):
        ex.add_node(node)
    client = LiveClient(bridge.view.url)
    try:
        assert spin_until(ex, lambda: "/odom" in bridge.view.topics)
        client.wait_for_channels(["/odom"])
        assert pub.get_subscription_count() == 0  # advertised, not read
        client.start().subscribe(["/odom"])
        assert spin_until(ex, lambda: bridge.relaying("/odom"))

        def sent_and_received() -> bool:
            pub.publish(Odometry())
            return client.wait_for("/odom", 1, timeout=0.01)

        assert spin_until(ex, sent_and_received)
        client.close()
        assert spin_until(ex, lambda: bridge.view.subscribers("/odom") == 0)
        assert pub.get_subscription_count() == 1
    finally:
        client.close()
        let_go(ex, talker, bridge)


LAYOUT_TYPES = {"/tracking_error": "geometry_msgs/msg/Vector3Stamped",
                "/motor_voltage": "sensor_msgs/msg/JointState",
                "/joint_states": "sensor_msgs/msg/JointState",
                "/wheel_speed_ref": "sensor_msgs/msg/JointState"}


def test_the_layout_shows_what_the_bridge_serves():
    """Every topic docs/foxglove_layout.json names is one the bridge serves, and every plotted
    field path exists in its message type (rosbags' Jazzy definitions)."""
    import json

    from conftest import REPO

    from wmr_control.nodes.foxglove_bridge import LIVE_TOPICS
    from wmr_control.storage.bag_storage import typestore

    layout = json.loads((REPO / "docs" / "foxglove_layout.json").read_text())
    served = {t if t.startswith("/") else "/" + t for t in LIVE_TOPICS}
    panels = layout["configById"]
    named = set(panels["3D!wmr"]["topics"]) | {layer["topic"] for layer in
                                               panels["3D!wmr"]["layers"].values()
                                               if "topic" in layer}
    named.add(panels["DiagnosticSummary!health"]["topicToRender"])
    plotted = [p["value"] for k, panel in panels.items() if k.startswith("Plot!")
               for p in panel["paths"]]
    assert len(plotted) == 8
    store = typestore()
    for path in plotted:
        topic, _, fields = path.partition(".")
        named.add(topic)
        msgtype = LAYOUT_TYPES[topic]
        for name in fields.split("."):
            name, _, index = name.partition("[")
            kinds = dict(store.fielddefs[msgtype][1])
            assert name in kinds, (path, name)
            kind = kinds[name]
            if index:  # a sequence of a base type: an element of it
                assert kind[0].name == "SEQUENCE" and kind[1][0][0].name == "BASE", path
            elif kind[0].name == "NAME":
                msgtype = kind[1]
            else:
                assert kind[0].name == "BASE", path
    assert named <= served, named - served
    assert {"/robot_description", "/markers", "/path", "/tracking_error"} <= named


def test_the_commands_print_the_url_and_record_beside_the_view(processes, tmp_path):
    """``wmr bringup --foxglove 0 --record`` and ``--base --foxglove 0``: the URL line on
    stderr, the run as without a view, the markers in the bag."""
    from wmr_control.storage.bag import bag_topics

    bag = tmp_path / "viewed"
    done = processes.run("wmr", "bringup", "--lockstep", "--trajectory", "circle",
                         "--duration", "1", "--foxglove", "0", "--record", str(bag))
    assert done.returncode == 0, done.stderr[-2000:]
    assert re.search(r"^foxglove: ws://127\.0\.0\.1:\d+ \(", done.stderr, re.M), done.stderr
    counts = {topic: n for topic, (_, n) in bag_topics(bag).items()}
    assert all(counts.get(t, 0) > 0 for t in ("/markers", "/odom", "/tf")), counts
    base = processes.run("wmr", "bringup", "--base", "--lockstep", "--duration", "0.5",
                         "--foxglove", "0")
    assert base.returncode == 0, base.stderr[-2000:]
    assert re.search(r"^foxglove: ws://127\.0\.0\.1:\d+ \(", base.stderr, re.M), base.stderr
