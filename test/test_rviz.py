"""Seen like any ROS robot (issue 11): /tf, robot_description, markers, the path's headings and
RViz's 2D Pose Estimate and 2D Goal Pose, with messages actually received."""

import io
import math
import sqlite3

import numpy as np
import pytest
import rclpy
import yaml
import yourdfpy
from geometry_msgs.msg import PoseStamped, PoseWithCovarianceStamped, Vector3Stamped
from mcap.reader import make_reader
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMsg
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from ros_helpers import Collector, Graph, spin_until
from rosgraph_msgs.msg import Clock
from std_msgs.msg import String
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import Marker, MarkerArray

from wmr_control.analysis.series import bag_series
from wmr_control.model.robot import RobotParams
from wmr_control.nodes.carrot import Carrot
from wmr_control.nodes.harness import run_bringup
from wmr_control.nodes.markers import Markers
from wmr_control.nodes.messages import (
    LATCHED_QOS,
    carrot_msg,
    stamp_of,
    wheel_msg,
    yaw_of,
    yaw_quaternion,
)
from wmr_control.nodes.sim_plant import TF_QOS, SimPlant
from wmr_control.paths.reference import CarrotPoint
from wmr_control.storage.bag import raw_messages
from wmr_control.storage.bag_storage import typestore

LOCKSTEP = [Parameter("lockstep", value=True)]
SIM = [Parameter("use_sim_time", value=True)]


@pytest.fixture
def probe(context):
    node = rclpy.create_node("probe", context=context)
    ex = SingleThreadedExecutor(context=context)
    ex.add_node(node)
    yield node, ex
    node.destroy_node()


def started(context, ex, cls, **kwargs):
    node = cls(context=context, **kwargs)
    ex.add_node(node)
    return node


def test_tf_carries_the_odometry(context, probe):
    node, ex = probe
    # a namespace of its own: /tf is global, other robots of the domain publish there too
    tfs = Collector(node, TFMessage, "/tf", TF_QOS)
    odoms = Collector(node, Odometry, "/tfcheck/odom")
    plant = started(context, ex, SimPlant, namespace="tfcheck", parameter_overrides=[
        Parameter("initial.x", value=1.0), Parameter("initial.theta", value=0.5)])
    try:
        mine = lambda: [m for m in tfs.messages  # noqa: E731
                        if m.transforms[0].header.frame_id == "tfcheck/odom"]
        def pairs():  # tf messages with an odom of the same stamp (the two subscriptions
            # may match at different moments: wait for pairs, not for counts)
            stamps = {(o.header.stamp.sec, o.header.stamp.nanosec) for o in odoms.messages}
            return sum((m.transforms[0].header.stamp.sec, m.transforms[0].header.stamp.nanosec)
                       in stamps for m in mine())

        assert spin_until(ex, lambda: pairs() >= 5)
        info = node.get_publishers_info_by_topic("/tf")[0]
        assert info.qos_profile.reliability == ReliabilityPolicy.RELIABLE
        assert info.qos_profile.durability == DurabilityPolicy.VOLATILE
        by_stamp = {(o.header.stamp.sec, o.header.stamp.nanosec): o for o in odoms.messages}
        paired = 0
        for msg in mine():
            t = msg.transforms[0]  # odom -> base_link first (then the wheels)
            o = by_stamp.get((t.header.stamp.sec, t.header.stamp.nanosec))
            if o is None:
                continue
            paired += 1
            assert (t.header.frame_id, t.child_frame_id) == ("tfcheck/odom",
                                                             "tfcheck/base_link")
            assert t.transform.translation.x == o.pose.pose.position.x
            assert t.transform.translation.y == o.pose.pose.position.y
            assert t.transform.rotation == o.pose.pose.orientation
        assert paired >= 5
        assert mine()[0].transforms[0].transform.translation.x == pytest.approx(1.0)
    finally:
        plant.destroy_node()


def _matrix(t):
    """A geometry_msgs/Transform as a 4 x 4 matrix."""
    q, p = t.rotation, t.translation
    x, y, z, w = q.x, q.y, q.z, q.w
    m = np.eye(4)
    m[:3, :3] = [[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                 [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                 [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]
    m[:3, 3] = [p.x, p.y, p.z]
    return m


def test_the_whole_robot_is_in_tf_without_robot_state_publisher(context, probe):
    """Every link of robot_description is reachable from odom through /tf and /tf_static, and
    each wheel's transform is the URDF's (read by yourdfpy) at its joint_states position."""
    from sensor_msgs.msg import JointState

    from wmr_control.nodes.sim_plant import TF_STATIC_QOS

    node, ex = probe
    tfs = Collector(node, TFMessage, "/tf", TF_QOS)
    statics = Collector(node, TFMessage, "/tf_static", TF_STATIC_QOS)
    joints = Collector(node, JointState, "/wholetf/joint_states")
    described = Collector(node, String, "/wholetf/robot_description", LATCHED_QOS)
    volts = node.create_publisher(JointState, "/wholetf/motor_voltage", 10)
    plant = started(context, ex, SimPlant, namespace="wholetf", parameter_overrides=[
        Parameter("tf_frame_prefix", value="~"), Parameter("initial.theta", value=0.3)])
    try:
        mine = lambda: [m for m in tfs.messages  # noqa: E731
                        if m.transforms[0].header.frame_id.startswith("wholetf/")]

        def turned() -> bool:  # a fresh command on every check: turning, the wheels differ
            volts.publish(wheel_msg(node.get_clock().now().to_msg(), effort=(30.0, 10.0)))
            return (len(mine()) >= 40 and joints.messages and described.messages
                    and abs(joints.messages[-1].position[0] - joints.messages[-1].position[1])
                    > 0.5 and any(t.child_frame_id == "wholetf/caster"
                                  for m in statics.messages for t in m.transforms))

        assert spin_until(ex, turned)
        urdf = yourdfpy.URDF.load(io.StringIO(described.messages[-1].data), load_meshes=False,
                                  build_scene_graph=True)
        static = {t.child_frame_id: t for m in statics.messages for t in m.transforms}
        by_stamp = {(j.header.stamp.sec, j.header.stamp.nanosec): j for j in joints.messages}
        checked = 0
        for msg in mine()[10:]:
            tree = {t.child_frame_id: t for t in msg.transforms} | static
            stamp = msg.transforms[0].header.stamp
            joint = by_stamp.get((stamp.sec, stamp.nanosec))
            if joint is None:
                continue
            assert {t.header.stamp.sec * 10**9 + t.header.stamp.nanosec
                    for t in msg.transforms} == {stamp.sec * 10**9 + stamp.nanosec}
            urdf.update_cfg(dict(zip(joint.name, joint.position, strict=True)))
            for link in urdf.link_map:
                frame, chain = f"wholetf/{link}", np.eye(4)
                while frame != "wholetf/odom":  # up the tree to odom, or a KeyError
                    t = tree[frame]
                    chain = _matrix(t.transform) @ chain
                    frame = t.header.frame_id
                odom_to_base = _matrix(tree["wholetf/base_link"].transform)
                expected = odom_to_base @ urdf.get_transform(link, "base_link")
                assert chain == pytest.approx(expected, abs=1e-9), link
            checked += 1
        assert checked >= 10
        assert set(urdf.link_map) == {"base_link", "left_wheel", "right_wheel", "caster"}
        last = mine()[-1]
        angles = {t.child_frame_id: 2 * math.atan2(t.transform.rotation.y, t.transform.rotation.w)
                  for t in last.transforms[1:]}
        assert [t.child_frame_id for t in last.transforms] == [
            "wholetf/base_link", "wholetf/right_wheel", "wholetf/left_wheel"]
        assert abs(angles["wholetf/right_wheel"] - angles["wholetf/left_wheel"]) > 1e-3
    finally:
        plant.destroy_node()


def test_robot_tf_can_be_left_to_robot_state_publisher(context, probe):
    node, ex = probe
    tfs = Collector(node, TFMessage, "/tf", TF_QOS)
    plant = started(context, ex, SimPlant, namespace="rsptf", parameter_overrides=[
        Parameter("tf_frame_prefix", value="~"), Parameter("publish_robot_tf", value=False)])
    try:
        mine = lambda: [m for m in tfs.messages  # noqa: E731
                        if m.transforms[0].header.frame_id.startswith("rsptf/")]
        assert spin_until(ex, lambda: len(mine()) >= 5)
        assert all([t.child_frame_id for t in m.transforms] == ["rsptf/base_link"]
                   for m in mine())
        assert plant.tf_static_pub is None
    finally:
        plant.destroy_node()


def test_frames_get_the_namespace_as_prefix(context, probe):
    node, ex = probe
    tfs = Collector(node, TFMessage, "/tf", TF_QOS)
    odoms = Collector(node, Odometry, "/robot1/odom")
    plant = started(context, ex, SimPlant, namespace="robot1")
    plain = started(context, ex, SimPlant, namespace="robot2",
                    parameter_overrides=[Parameter("tf_frame_prefix", value="")])
    try:
        assert spin_until(ex, lambda: odoms.messages and len(tfs.messages) > 10)
        assert (odoms.messages[0].header.frame_id,
                odoms.messages[0].child_frame_id) == ("robot1/odom", "robot1/base_link")
        pairs = {(m.transforms[0].header.frame_id, m.transforms[0].child_frame_id)
                 for m in tfs.messages}
        # (other robots of the domain may add pairs of their own)
        assert {("robot1/odom", "robot1/base_link"), ("odom", "base_link")} <= pairs
        assert not any(frame.startswith("robot2") for pair in pairs for frame in pair)
    finally:
        plant.destroy_node()
        plain.destroy_node()


def test_robot_description_is_the_simulated_robot(context, probe, processes):
    node, ex = probe
    plant = started(context, ex, SimPlant, namespace="desc",
                    parameter_overrides=[Parameter("chassis.track_width", value=0.6)])
    try:
        descriptions = Collector(node, String, "/desc/robot_description", LATCHED_QOS)
        assert spin_until(ex, lambda: descriptions.messages)
        urdf = yourdfpy.URDF.load(io.StringIO(descriptions.messages[-1].data),
                                  load_meshes=False)
        joints = {j.name: j for j in urdf.robot.joints}
        assert joints["left_wheel_joint"].origin[1, 3] == pytest.approx(0.3)
        cli = processes.run("wmr", "urdf", "--set", "chassis.track_width=0.6", timeout=60)
        assert cli.stdout == descriptions.messages[-1].data  # `wmr urdf`: the same model
        plant.set_parameters([Parameter("chassis.track_width", value=0.7)])
        assert spin_until(ex, lambda: len(descriptions.messages) == 2)
        urdf = yourdfpy.URDF.load(io.StringIO(descriptions.messages[-1].data),
                                  load_meshes=False)
        assert {j.name: j for j in urdf.robot.joints}["right_wheel_joint"].origin[1, 3] == (
            pytest.approx(-0.35))
    finally:
        plant.destroy_node()


def test_markers_show_the_run_in_odom(context, probe):
    node, ex = probe
    markers = started(context, ex, Markers, parameter_overrides=[
        Parameter("rate", value=20.0)])
    arrays = Collector(node, MarkerArray, "markers")
    odom_pub = node.create_publisher(Odometry, "odom", 10)
    carrot_pub = node.create_publisher(Odometry, "carrot", 10)
    error_pub = node.create_publisher(Vector3Stamped, "tracking_error", 10)
    try:
        assert spin_until(ex, lambda: markers.count_publishers("odom") >= 1
                          and node.count_subscribers("tracking_error") >= 1)
        for k in range(5):
            odom = Odometry()
            odom.header.frame_id, odom.child_frame_id = "odom", "base_link"
            odom.pose.pose.position.x = 0.1 * k
            odom.pose.pose.orientation = yaw_quaternion(0.0)
            odom_pub.publish(odom)
            carrot_pub.publish(carrot_msg(stamp_of(0), "odom",
                                          CarrotPoint(0.0, 0.1 * k + 0.05, 0.0, 0.5, 0.0)))
            err = Vector3Stamped()
            err.vector.x, err.vector.y = 0.0012, 0.01
            error_pub.publish(err)
            spin_until(ex, lambda: False, timeout=0.02)
        def shows_the_last_pose() -> bool:  # published after the last odom and carrot
            if not arrays.messages or len(arrays.messages[-1].markers) != 5:
                return False
            shown = {m.ns: m for m in arrays.messages[-1].markers}
            return (len(shown["trail"].points) == 5
                    and abs(shown["carrot"].pose.position.x - 0.45) < 1e-9)

        assert spin_until(ex, shows_the_last_pose)
        last = {m.ns: m for m in arrays.messages[-1].markers}
        assert set(last) == {"footprint", "trail", "carrot", "segment", "errors"}
        assert all(m.header.frame_id == "odom" for m in last.values())
        front = max(p.x for p in last["footprint"].points)
        assert front == pytest.approx(0.4 + 0.5)  # robot at x = 0.4, front_distance 0.5
        assert last["carrot"].pose.position.x == pytest.approx(0.45)
        assert len(last["trail"].points) == 5
        assert "+1.2 mm" in last["errors"].text
    finally:
        markers.destroy_node()


def test_markers_start_a_new_trail_when_the_clock_goes_back(context, probe):
    """A restarted simulation (its /clock back at 1 s): one DELETEALL for RViz, then the new
    run's trail alone, not joined to the old one."""
    node, ex = probe
    markers = started(context, ex, Markers, parameter_overrides=[
        Parameter("rate", value=20.0), *SIM])
    arrays = Collector(node, MarkerArray, "markers")
    clock_pub = node.create_publisher(Clock, "/clock", 10)
    odom_pub = node.create_publisher(Odometry, "odom", 10)

    def clock(t: float) -> None:
        clock_pub.publish(Clock(clock=stamp_of(round(t * 1e9))))
        assert spin_until(ex, lambda: markers.get_clock().now().nanoseconds == round(t * 1e9))

    def at(t: float, x: float) -> None:
        """The clock at t, an odom at x, then the clock on by one marker period (it shows)."""
        clock(t)
        odom = Odometry()
        odom.header.stamp = stamp_of(round(t * 1e9))
        odom.header.frame_id, odom.child_frame_id = "odom", "base_link"
        odom.pose.pose.position.x = x
        odom.pose.pose.orientation = yaw_quaternion(0.0)
        odom_pub.publish(odom)
        assert spin_until(ex, lambda: markers.pose is not None and markers.pose.x == x)
        clock(t + 0.06)
        assert spin_until(ex, lambda: arrays.messages and trail()[-1:] == [x])

    def trail() -> list:
        shown = [m for m in arrays.messages[-1].markers if m.ns == "trail"]
        return [p.x for p in shown[0].points] if shown else []

    try:
        assert spin_until(ex, lambda: markers.count_publishers("odom") >= 1
                          and markers.count_publishers("/clock") >= 1)
        for k in range(4):
            at(10.0 + 0.1 * k, 0.1 * k)
        assert trail() == pytest.approx([0.0, 0.1, 0.2, 0.3])
        assert not any(m.action == Marker.DELETEALL for a in arrays.messages for m in a.markers)
        at(1.0, 5.0)  # the clock went back: a new run, far away
        cleared = [a for a in arrays.messages
                   if any(m.action == Marker.DELETEALL for m in a.markers)]
        assert len(cleared) == 1 and cleared[0].markers[0].header.frame_id == "odom"
        at(1.1, 5.1)
        assert trail() == pytest.approx([5.0, 5.1])
    finally:
        markers.destroy_node()


def test_path_poses_carry_the_tangent_heading(context, probe):
    node, ex = probe
    paths = Collector(node, PathMsg, "path", LATCHED_QOS)
    carrot = started(context, ex, Carrot, parameter_overrides=[
        Parameter("trajectory", value="circle")])
    try:
        assert spin_until(ex, lambda: paths.messages)
        poses = paths.messages[-1].poses
        for pose in poses[1:-1:50]:
            p = pose.pose.position
            # counter-clockwise about (0, R): the tangent is perpendicular to the radius
            expected = math.atan2(p.y - 2.0, p.x) + math.pi / 2
            err = math.remainder(yaw_of(pose.pose.orientation) - expected, 2 * math.pi)
            assert abs(err) < 0.02
    finally:
        carrot.destroy_node()


def test_initial_pose_places_the_robot_and_refuses_other_frames(context, probe):
    node, ex = probe
    odoms = Collector(node, Odometry, "odom")
    pub = node.create_publisher(PoseWithCovarianceStamped, "initialpose", 10)
    plant = started(context, ex, SimPlant)
    try:
        assert spin_until(ex, lambda: plant.count_subscribers("initialpose") >= 1
                          and odoms.messages)
        wrong = PoseWithCovarianceStamped()
        wrong.header.frame_id = "map"
        wrong.pose.pose.position.x = 9.0
        wrong.pose.pose.orientation.w = 1.0
        pub.publish(wrong)
        assert spin_until(ex, lambda: plant.guard.dropped.get("initialpose") == 1)
        broken = PoseWithCovarianceStamped()
        broken.header.frame_id = "odom"
        broken.pose.pose.position.x = float("nan")
        broken.pose.pose.orientation.w = 1.0
        pub.publish(broken)
        assert spin_until(ex, lambda: plant.guard.dropped.get("initialpose") == 2)
        assert math.isfinite(plant.plant.state.pose.x) and plant.plant.state.pose.x == 0.0
        broken.pose.pose.position.x = 1e300  # finite, but no pose initial.x would accept
        pub.publish(broken)
        assert spin_until(ex, lambda: plant.guard.dropped.get("initialpose") == 3)
        assert plant.plant.state.pose.x == 0.0
        msg = PoseWithCovarianceStamped()
        msg.header.frame_id = "odom"
        msg.header.stamp = plant.get_clock().now().to_msg()  # as RViz stamps it (issue 25)
        msg.pose.pose.position.x, msg.pose.pose.position.y = 2.0, -1.0
        msg.pose.pose.orientation = yaw_quaternion(1.0)
        pub.publish(msg)
        assert spin_until(ex, lambda: odoms.messages[-1].pose.pose.position.x == 2.0)
        last = odoms.messages[-1]
        assert last.pose.pose.position.y == -1.0
        assert yaw_of(last.pose.pose.orientation) == pytest.approx(1.0)
        assert last.twist.twist.linear.x == 0.0
    finally:
        plant.destroy_node()


def test_goal_pose_drives_the_robot_to_the_goal(context):
    """Lockstep graph: a goal 1.5 m ahead and 1 m left, facing +y. The robot ends at it,
    within the carrot gap rho (0.05 m) + 2 cm, with the goal's heading within 0.1 rad."""
    g = Graph(context, plant_params=LOCKSTEP, follower_params=LOCKSTEP + SIM,
              trajectory="line")
    try:
        pub = g.watcher.create_publisher(PoseStamped, "goal_pose", 10)
        assert g.spin(until=lambda: g.carrot.robot is not None, timeout=10.0)
        with g.plant_lock:
            g.plant.hold()
        wrong = PoseStamped()
        wrong.header.frame_id = "map"
        wrong.pose.orientation.w = 1.0
        pub.publish(wrong)
        goal = PoseStamped()
        goal.header.frame_id = "odom"
        goal.pose.position.x, goal.pose.position.y = 1.5, 1.0
        goal.pose.orientation = yaw_quaternion(math.pi / 2)
        pub.publish(goal)
        assert g.spin(until=lambda: getattr(g.carrot.path, "points", ((0, 0),))[-1]
                      == (1.5, 1.0), timeout=5.0)
        end = g.plant.sim_time + g.carrot.path.duration + 4.0
        with g.plant_lock:
            g.plant.release()
        assert g.spin(until=lambda: g.plant.sim_time >= end, timeout=60.0)
        pose = g.plant.plant.state.pose
        assert math.hypot(pose.x - 1.5, pose.y - 1.0) < 0.05 + 0.02
        assert abs(math.remainder(pose.theta - math.pi / 2, 2 * math.pi)) < 0.1
    finally:
        g.close()


TF_HASH = "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_recorded_run_keeps_tf_and_the_model_as_jazzy_writes_them(tmp_path, storage):
    """The bag of `wmr bringup --record` holds /tf, /tf_static and robot_description (Foxglove
    and RViz show the whole robot), says `jazzy`, and MCAP channels carry their type hash; read
    directly."""
    bag = tmp_path / "run"
    # in a namespace of its own: /tf is global, and other robots of the domain use it too
    result = run_bringup("line", 1.0, lockstep=True, namespace="rec",
                         record={"output": str(bag), "storage": storage})
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["ros_distro"] == "jazzy"
    topics = {t["topic_metadata"]["name"]: t for t in meta["topics_with_message_count"]}
    assert topics["/tf"]["topic_metadata"]["type_description_hash"] == TF_HASH
    assert topics["/rec/robot_description"]["message_count"] == 1
    (storage_file,) = [f for f in bag.iterdir() if f.name != "metadata.yaml"
                       and not f.name.startswith(".")]
    if storage == "mcap":
        with storage_file.open("rb") as f:
            summary = make_reader(f).get_summary()
        channels = {c.topic: c.metadata for c in summary.channels.values()}
        for topic, meta_topic in topics.items():
            assert channels[topic]["topic_type_hash"] == (
                meta_topic["topic_metadata"]["type_description_hash"]), topic
    else:
        with sqlite3.connect(storage_file) as db:
            assert db.execute("SELECT ros_distro FROM schema").fetchone() == ("jazzy",)
    # /tf read back equals odom, stamp by stamp (rosbags' reader and typestore)
    store = typestore()
    odom, tf = {}, {}
    for topic, msgtype, _, raw in raw_messages(bag, ["/rec/odom", "/tf"]):
        msg = store.deserialize_cdr(raw, msgtype)
        if topic == "/rec/odom":
            odom[(msg.header.stamp.sec, msg.header.stamp.nanosec)] = msg.pose.pose
        else:
            t = msg.transforms[0]  # odom -> base_link, then the wheels
            if (t.header.frame_id, t.child_frame_id) == ("rec/odom", "rec/base_link"):
                tf[(t.header.stamp.sec, t.header.stamp.nanosec)] = t.transform
                assert [w.child_frame_id for w in msg.transforms[1:]] == [
                    "rec/right_wheel", "rec/left_wheel"]
    assert len(tf) == len(odom) > 150
    # and the fixed joints, latched: the bag holds the whole robot (Foxglove draws it all)
    assert topics["/tf_static"]["message_count"] >= 1
    (static,) = [store.deserialize_cdr(raw, msgtype)
                 for _, msgtype, _, raw in raw_messages(bag, ["/tf_static"])][:1]
    assert [t.child_frame_id for t in static.transforms] == ["rec/caster"]
    for stamp, pose in odom.items():
        assert (tf[stamp].translation.x, tf[stamp].translation.y) == (pose.position.x,
                                                                    pose.position.y)
        assert tf[stamp].rotation.z == pose.orientation.z
    # analyze is unchanged by them: the bag gives the series the monitor received
    series = bag_series(bag, RobotParams(), namespace="/rec")
    assert np.array_equal(series["x"], result.series["x"][: len(series["x"])])
