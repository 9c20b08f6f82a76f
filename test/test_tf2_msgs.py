"""tf2_msgs where there is none: the venv's tf2_msgs (built by the set-up,
tools/build_interfaces.sh, or a ROS install's) carries /tf between two nodes with tf2_ros's QoS
and the type hash of ROS 2 Jazzy's tf2_msgs/msg/TFMessage. The build script's decisions are
tested in test_build_interfaces.py."""

from __future__ import annotations

import subprocess
from pathlib import Path

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from ros_helpers import spin_until

REPO = Path(__file__).resolve().parents[1]
# ROS 2 Jazzy's tf2_msgs/msg/TFMessage (`ros2 topic info -v /tf` on a Jazzy install)
JAZZY_TFMESSAGE_HASH = "RIHS01_e369d0f05a23ae52508854b66f6aa0437f3449d652e8cbf22d5abe85d020f087"
# tf2_ros's TransformBroadcaster / TransformListener QoS (DynamicBroadcasterQoS)
TF_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                    reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)


def rihs(type_hash) -> str:
    return f"RIHS{type_hash.version:02d}_{type_hash.value.hex()}"


def transform(stamp_ns: int, parent: str, child: str, xyz, quat):
    from geometry_msgs.msg import TransformStamped

    t = TransformStamped()
    t.header.stamp.sec, t.header.stamp.nanosec = divmod(stamp_ns, 10**9)
    t.header.frame_id, t.child_frame_id = parent, child
    t.transform.translation.x, t.transform.translation.y, t.transform.translation.z = xyz
    (t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z,
     t.transform.rotation.w) = quat
    return t


def test_tf_message_crosses_tf_with_jazzys_type_hash(context):
    from tf2_msgs.msg import TFMessage

    broadcaster = rclpy.create_node("tf_broadcaster", context=context)
    listener = rclpy.create_node("tf_listener", context=context)
    executor = SingleThreadedExecutor(context=context)
    for node in (broadcaster, listener):
        executor.add_node(node)
    received: list = []
    listener.create_subscription(TFMessage, "/tf", received.append, TF_QOS)
    pub = broadcaster.create_publisher(TFMessage, "/tf", TF_QOS)
    sent = TFMessage(transforms=[
        transform(12_345_678_901, "odom", "base_link", (1.25, -0.5, 0.0),
                  (0.0, 0.0, 0.3826834323650898, 0.9238795325112867)),
        transform(12_345_678_901, "base_link", "caster", (-0.2, 0.0, -0.05),
                  (0.0, 0.0, 0.0, 1.0)),
    ])
    assert spin_until(executor, lambda: pub.get_subscription_count() >= 1)
    pub.publish(sent)
    assert spin_until(executor, lambda: len(received) >= 1)
    assert received == [sent]
    assert [t.child_frame_id for t in received[0].transforms] == ["base_link", "caster"]

    (info,) = [i for i in listener.get_publishers_info_by_topic("/tf")
               if i.node_name == "tf_broadcaster"]
    assert info.topic_type == "tf2_msgs/msg/TFMessage"
    assert rihs(info.topic_type_hash) == JAZZY_TFMESSAGE_HASH
    assert info.qos_profile.reliability == ReliabilityPolicy.RELIABLE
    assert info.qos_profile.durability == DurabilityPolicy.VOLATILE
    (sub_info,) = [i for i in broadcaster.get_subscriptions_info_by_topic("/tf")
                   if i.node_name == "tf_listener"]
    assert rihs(sub_info.topic_type_hash) == JAZZY_TFMESSAGE_HASH


def test_rosbags_jazzy_typestore_has_the_same_hash():
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_JAZZY)
    assert store.hash_rihs01("tf2_msgs/msg/TFMessage") == JAZZY_TFMESSAGE_HASH


def test_tf2_msgs_is_in_the_ament_index_as_venv_sh_exports_it(monkeypatch):
    from ament_index_python.packages import get_package_share_directory

    proc = subprocess.run(["bash", "-c", 'source tools/venv.sh && printf %s "$AMENT_PREFIX_PATH"'],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    monkeypatch.setenv("AMENT_PREFIX_PATH", proc.stdout)
    share = Path(get_package_share_directory("tf2_msgs"))
    assert (share / "msg" / "TFMessage.msg").is_file()
    assert (share / "package.xml").is_file()
