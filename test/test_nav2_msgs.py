"""nav2_msgs where there is none: the venv's nav2_msgs (FollowPath only, built by the set-up,
tools/build_interfaces.sh, or a ROS install's) carries a FollowPath goal with a nav_msgs/Path,
its feedback and its result between an rclpy ActionServer and ActionClient, and its types have
the type hashes of ROS 2 Jazzy's nav2_msgs/action/FollowPath, so a real Nav2 controller_server
(or a client of it) matches them. The build script's decisions: test_build_interfaces.py."""

from __future__ import annotations

import ctypes
import hashlib
import json
from pathlib import Path

import rclpy
from rclpy.action import ActionClient, ActionServer
from rclpy.executors import SingleThreadedExecutor
from ros_helpers import spin_until

REPO = Path(__file__).resolve().parents[1]
DEFINITION = REPO / "tools" / "interfaces" / "nav2_msgs" / "action" / "FollowPath.action"
# sha256 of nav2_msgs/action/FollowPath.action on ros-navigation/navigation2's jazzy branch
# (git blob 80b0a1d4efcd5e50e240e0530764ad8ef4817fc6: the file of releases 1.3.3 to 1.3.13)
JAZZY_DEFINITION_SHA256 = "8c29c7286c5ee0616d19d15d1eec1aefb810a292e7c956499349b294232078ad"
# Jazzy's RIHS01 type hashes of nav2_msgs/action/FollowPath and the types rosidl makes of it, as
# compiled into nav2_msgs of the jazzy branch built against /opt/ros/jazzy in two unrelated
# public workspaces (build/nav2_msgs/rosidl_generator_c/nav2_msgs/action/detail/
# follow_path__description.c of github.com/Rudijs20/tb4_testing_workspace @ e65df821 and of
# github.com/MrTibbz2/CaveBot-ros @ b29cd476: the same values in both).
JAZZY_HASHES = {
    "FollowPath": "9d95513552fb578cfb933d7e0160273911269cbdf4b348f1acb87d8a903b13cf",
    "FollowPath_Goal": "7ec8732a3a001bf92b87db3989ef6984b1a4b9b9e62e166543ffa72344ecd194",
    "FollowPath_Result": "432bc8fc1c0de59f8181d00bf8dcc7d58e76cebcfd2de471361e62f468ad4428",
    "FollowPath_Feedback": "496acbe672234cdb70be4f93d28a22aabbf441958e2e1ff443a44a96e9f3185b",
    "FollowPath_SendGoal": "5b662aee1159e1d7e7b5f8fef21f556b8bc67c818c730a68e18bb29b85f66946",
    "FollowPath_SendGoal_Request":
        "a4dfc2a22f6a63df6bd1974e38e378ded55bfd959d0162bc3a52b85ce09cd2ab",
    "FollowPath_SendGoal_Response":
        "2c1d1ec5fc39c057ac9caca056b351a82fad6e395e92d0e5fa6c780de91a26bd",
    "FollowPath_GetResult": "8ab4c588c878f0e997316ec559f172bb56fc210b484c2f6b280d391d3bd6890f",
    "FollowPath_GetResult_Request":
        "36e9a26a637063ba2692fde90de56d1eb7f9ba374908e14e3aec90c7466e1c30",
    "FollowPath_GetResult_Response":
        "b5ec36b035c915310afffc3cb4941ce7c8ba34221c00ebfd8db911af5e381bde",
    "FollowPath_FeedbackMessage":
        "3f4008700ba56ac4c82b01ef2b7fdd3fc18dc194399c48e5c43ebf8008b891d5",
}
ACTION = "follow_path"  # Nav2's controller_server's action name


def rihs(type_hash) -> str:
    return f"RIHS{type_hash.version:02d}_{type_hash.value.hex()}"


def jazzy(name: str) -> str:
    return f"RIHS01_{JAZZY_HASHES[name]}"


def a_path(frame: str = "odom"):
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Path as NavPath

    path = NavPath()
    path.header.frame_id = frame
    path.header.stamp.sec, path.header.stamp.nanosec = 42, 500_000_000
    for i, (x, y, qz, qw) in enumerate([(0.0, 0.0, 0.0, 1.0), (0.5, 0.1, 0.0998, 0.995),
                                        (1.0, 0.4, 0.2955, 0.9553), (1.4, 0.9, 0.4794, 0.8776)]):
        pose = PoseStamped()
        pose.header.frame_id = frame
        pose.header.stamp.sec, pose.header.stamp.nanosec = 42, 500_000_000 + i
        pose.pose.position.x, pose.pose.position.y = x, y
        pose.pose.orientation.z, pose.pose.orientation.w = qz, qw
        path.poses.append(pose)
    return path


def test_the_definition_is_jazzys_byte_for_byte():
    assert hashlib.sha256(DEFINITION.read_bytes()).hexdigest() == JAZZY_DEFINITION_SHA256


def test_the_fields_and_constants_are_jazzys():
    from nav2_msgs.action import FollowPath

    assert FollowPath.Goal.get_fields_and_field_types() == {
        "path": "nav_msgs/Path", "controller_id": "string", "goal_checker_id": "string",
        "progress_checker_id": "string"}
    assert FollowPath.Result.get_fields_and_field_types() == {
        "result": "std_msgs/Empty", "error_code": "uint16", "error_msg": "string"}
    assert FollowPath.Feedback.get_fields_and_field_types() == {
        "distance_to_goal": "float", "speed": "float"}
    codes = {name: getattr(FollowPath.Result, name) for name in (
        "NONE", "UNKNOWN", "INVALID_CONTROLLER", "TF_ERROR", "INVALID_PATH", "PATIENCE_EXCEEDED",
        "FAILED_TO_MAKE_PROGRESS", "NO_VALID_CONTROL", "CONTROLLER_TIMED_OUT")}
    assert codes == {"NONE": 0, "UNKNOWN": 100, "INVALID_CONTROLLER": 101, "TF_ERROR": 102,
                     "INVALID_PATH": 103, "PATIENCE_EXCEEDED": 104,
                     "FAILED_TO_MAKE_PROGRESS": 105, "NO_VALID_CONTROL": 106,
                     "CONTROLLER_TIMED_OUT": 107}


def test_the_compiled_type_hashes_are_jazzys():
    """The hashes rmw and the type description service take, from the package's C library."""
    from nav2_msgs.action import FollowPath
    from rclpy.serialization import serialize_message

    serialize_message(FollowPath.Goal())  # loads the typesupport, and with it the library

    class TypeHash(ctypes.Structure):  # rosidl_type_hash_t
        _fields_ = [("version", ctypes.c_uint8), ("value", ctypes.c_uint8 * 32)]

    lib = ctypes.CDLL("libnav2_msgs__rosidl_generator_c.so")
    compiled = {}
    for name in JAZZY_HASHES:
        get = getattr(lib, f"nav2_msgs__action__{name}__get_type_hash")
        get.restype, get.argtypes = ctypes.POINTER(TypeHash), [ctypes.c_void_p]
        h = get(None).contents
        compiled[name] = f"RIHS{h.version:02d}_{bytes(h.value).hex()}"
    assert compiled == {name: jazzy(name) for name in JAZZY_HASHES}


def test_the_installed_type_description_has_jazzys_hashes():
    """share/nav2_msgs/action/FollowPath.json, rosidl_generator_type_description's output."""
    import nav2_msgs

    prefix = Path(nav2_msgs.__file__).parents[4]  # PREFIX/lib/pythonX.Y/site-packages/nav2_msgs
    description = json.loads((prefix / "share/nav2_msgs/action/FollowPath.json").read_text())
    hashes = {h["type_name"]: h["hash_string"] for h in description["type_hashes"]}
    assert {name: hashes[f"nav2_msgs/action/{name}"] for name in JAZZY_HASHES} == {
        name: jazzy(name) for name in JAZZY_HASHES}


def test_a_goal_its_feedback_and_its_result_cross_with_jazzys_type_hashes(context):
    from nav2_msgs.action import FollowPath

    controller = rclpy.create_node("controller_server", context=context)
    follower = rclpy.create_node("follower", context=context)
    executor = SingleThreadedExecutor(context=context)
    for node in (controller, follower):
        executor.add_node(node)
    goals: list = []
    feedback: list = []

    def execute(goal_handle):
        goal = goal_handle.request
        goals.append(goal)
        goal_handle.publish_feedback(FollowPath.Feedback(distance_to_goal=1.75, speed=0.25))
        goal_handle.succeed()
        return FollowPath.Result(error_code=FollowPath.Result.NONE,
                                 error_msg=f"followed {len(goal.path.poses)} poses")

    server = ActionServer(controller, FollowPath, ACTION, execute)
    client = ActionClient(follower, FollowPath, ACTION)
    try:
        assert spin_until(executor, client.server_is_ready)
        # the server's feedback publisher has the client's subscription: feedback is not lost
        assert spin_until(
            executor, lambda: controller.count_subscribers(f"/{ACTION}/_action/feedback") >= 1)
        sent = FollowPath.Goal(path=a_path(), controller_id="FollowPath",
                               goal_checker_id="general_goal_checker",
                               progress_checker_id="progress_checker")
        sending = client.send_goal_async(sent, feedback_callback=feedback.append)
        executor.spin_until_future_complete(sending, timeout_sec=10.0)
        goal_handle = sending.result()
        assert goal_handle is not None and goal_handle.accepted
        getting = goal_handle.get_result_async()
        executor.spin_until_future_complete(getting, timeout_sec=10.0)
        response = getting.result()
        assert response is not None
        assert spin_until(executor, lambda: len(feedback) >= 1)

        assert goals == [sent]
        assert [(p.pose.position.x, p.pose.position.y) for p in goals[0].path.poses] == [
            (0.0, 0.0), (0.5, 0.1), (1.0, 0.4), (1.4, 0.9)]
        assert goals[0].path.header.frame_id == "odom"
        assert response.status == 4  # action_msgs/GoalStatus STATUS_SUCCEEDED
        assert response.result == FollowPath.Result(error_code=0, error_msg="followed 4 poses")
        (message,) = feedback  # the FeedbackMessage: the goal's id and the feedback
        assert bytes(message.goal_id.uuid) == bytes(goal_handle.goal_id.uuid)
        assert message.feedback == FollowPath.Feedback(distance_to_goal=1.75, speed=0.25)

        # on the wire: the feedback topic and the send_goal / get_result services' DDS topics
        def seen(node, topic, publishers=True, **kw):
            get = (node.get_publishers_info_by_topic if publishers
                   else node.get_subscriptions_info_by_topic)
            return {(i.node_name, i.topic_type, rihs(i.topic_type_hash)) for i in get(topic, **kw)}

        feedback_type = "nav2_msgs/action/FollowPath_FeedbackMessage"
        assert seen(follower, f"/{ACTION}/_action/feedback") == {
            ("controller_server", feedback_type, jazzy("FollowPath_FeedbackMessage"))}
        assert seen(controller, f"/{ACTION}/_action/feedback", publishers=False) == {
            ("follower", feedback_type, jazzy("FollowPath_FeedbackMessage"))}
        dds = "nav2_msgs::action::dds_::"
        assert seen(controller, f"rq/{ACTION}/_action/send_goalRequest", no_mangle=True) == {
            ("follower", f"{dds}FollowPath_SendGoal_Request_",
             jazzy("FollowPath_SendGoal_Request"))}
        assert seen(follower, f"rr/{ACTION}/_action/send_goalReply", no_mangle=True) == {
            ("controller_server", f"{dds}FollowPath_SendGoal_Response_",
             jazzy("FollowPath_SendGoal_Response"))}
        assert seen(controller, f"rq/{ACTION}/_action/get_resultRequest", no_mangle=True) == {
            ("follower", f"{dds}FollowPath_GetResult_Request_",
             jazzy("FollowPath_GetResult_Request"))}
        assert seen(follower, f"rr/{ACTION}/_action/get_resultReply", no_mangle=True) == {
            ("controller_server", f"{dds}FollowPath_GetResult_Response_",
             jazzy("FollowPath_GetResult_Response"))}
    finally:
        client.destroy()
        server.destroy()
        executor.shutdown()
        for node in (controller, follower):
            node.destroy_node()
