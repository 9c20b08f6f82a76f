"""Nav2's loopback interface on our dynamic plant: ``map -> odom`` on /tf_static (moved by an
``initialpose`` in ``map`` as nav2_loopback_sim moves it, the robot not moved), the carrot
taking plans and follow_path goals in ``map``, the base on plain ``Twist`` with /clock; the
planar transforms against hand-worked values."""

import math

import numpy as np
import pytest
from geometry_msgs.msg import PoseWithCovarianceStamped, Twist
from nav2_msgs.action import FollowPath
from rclpy.parameter import Parameter
from ros_helpers import BaseGraph, Collector
from rosgraph_msgs.msg import Clock
from test_follow_path import SUCCEEDED, LockstepGraph, mixed_points, path_poses
from tf2_msgs.msg import TFMessage

from wmr_control.graph import launch_plan
from wmr_control.model.frames import Transform2D, map_to_odom
from wmr_control.nodes.harness import base_overrides
from wmr_control.nodes.messages import DATA_QOS, LATCHED_QOS, stamp_of, yaw_of, yaw_quaternion


def test_planar_transforms():
    t = Transform2D(1.0, 2.0, math.pi / 2)
    assert t.apply(1.0, 0.0, 0.0) == pytest.approx((1.0, 3.0, math.pi / 2))
    assert t.inverse().apply(*t.apply(0.3, -0.7, 0.2)) == pytest.approx((0.3, -0.7, 0.2))
    assert t.compose(t.inverse()) == pytest.approx((0.0, 0.0, 0.0), abs=1e-12)
    # nav2_loopback_sim: the robot at (1, 0, 0) in odom is at (5, 5, pi/2) in the map
    m = map_to_odom((5.0, 5.0, math.pi / 2), (1.0, 0.0, 0.0))
    assert m.apply(1.0, 0.0, 0.0) == pytest.approx((5.0, 5.0, math.pi / 2))
    assert (m.x, m.y, m.yaw) == pytest.approx((5.0, 4.0, math.pi / 2))


def _map_odom(messages, frame="map"):
    for msg in reversed(messages):
        for t in msg.transforms:
            if t.header.frame_id == frame and t.child_frame_id == "odom":
                tr = t.transform.translation
                return Transform2D(tr.x, tr.y, yaw_of(t.transform.rotation))
    return None


def _initial_pose(x, y, yaw, frame, stamp_ns):
    msg = PoseWithCovarianceStamped()
    msg.header.frame_id, msg.header.stamp = frame, stamp_of(stamp_ns)
    msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
    msg.pose.pose.orientation = yaw_quaternion(yaw)
    return msg


def test_the_loopback_base_drives_on_twist_with_clock_and_map_to_odom(context):
    """The base as Nav2 meets it: /clock, map -> odom (identity), odom -> base_link on /tf, a
    plain Twist on cmd_vel moves the robot; an initialpose in map moves map -> odom so the
    robot is there in the map, and the robot itself stays where it was."""
    g = BaseGraph(context, plant_params=[Parameter("map_frame", value="map")],
                  drive_params=[Parameter("use_stamped_cmd_vel", value=False)], lockstep=True)
    try:
        static = Collector(g.watcher, TFMessage, "/tf_static", LATCHED_QOS)
        tf = Collector(g.watcher, TFMessage, "/tf", 100)
        clock = Collector(g.watcher, Clock, "/clock", 10)
        cmd = g.watcher.create_publisher(Twist, "cmd_vel", DATA_QOS)
        g.spin(until=lambda: _map_odom(static.messages) is not None)
        assert _map_odom(static.messages) == (0.0, 0.0, 0.0)
        drive = Twist()
        drive.linear.x = 0.3
        g.spin(until=lambda: (cmd.publish(drive), g.plant.plant.state.pose.x > 0.3)[1],
               timeout=30.0)
        assert clock.messages and any(t.child_frame_id == "base_link" and
                                      t.header.frame_id == "odom"
                                      for m in tf.messages for t in m.transforms)
        with g.plant_lock:
            pose = g.plant.plant.state.pose
            before = (pose.x, pose.y, pose.theta)
            now = g.plant.sim_ns
        pub = g.watcher.create_publisher(PoseWithCovarianceStamped, "initialpose", DATA_QOS)
        g.spin(until=lambda: g.plant.count_subscribers("initialpose") >= 1)
        pub.publish(_initial_pose(5.0, 5.0, math.pi / 2, "map", now))
        g.spin(until=lambda: _map_odom(static.messages) not in (None, (0.0, 0.0, 0.0)))
        moved = _map_odom(static.messages)
        with g.plant_lock:
            pose = g.plant.plant.state.pose
        # the robot where it was (it drives on; only by what it drove since)
        assert math.hypot(pose.x - before[0], pose.y - before[1]) < 0.05
        assert moved.apply(*before) == pytest.approx((5.0, 5.0, math.pi / 2), abs=1e-9)
    finally:
        g.close()


def test_a_follow_path_goal_in_map_is_followed_in_odom(graph_in_map):
    """With map -> odom moved by an initialpose, a goal on the mixed path given in map (the
    path moved by that transform) is followed in odom: success, the robot at the path's end."""
    g, to_map = graph_in_map
    points = mixed_points()[:40]  # the first 2 m
    in_map = np.array([to_map.apply(x, y)[:2] for x, y in points])
    handle, _ = g.send(path_poses(in_map, frame="map"))
    result = g.result(handle)
    assert result.status == SUCCEEDED
    p = g.plant.plant.state.pose
    assert math.hypot(p.x - points[-1][0], p.y - points[-1][1]) <= 0.25


def test_a_goal_in_map_without_map_to_odom_is_a_tf_error(context):
    g = LockstepGraph(context)
    try:
        g.start()
        g.run_to(0.1)
        handle, _ = g.send(path_poses([(0, 0), (1, 0)], frame="map"))
        result = g.result(handle)
        assert result.result.error_code == FollowPath.Result.TF_ERROR
        assert "no map -> odom transform" in result.result.error_msg
    finally:
        g.close()


@pytest.fixture
def graph_in_map(context):
    g = LockstepGraph(context, plant_params=[Parameter("map_frame", value="map")])
    try:
        g.start()
        g.run_to(0.05)
        pub = g.probe.create_publisher(PoseWithCovarianceStamped, "initialpose", DATA_QOS)
        start = g.plant.plant.state.pose
        to_map = map_to_odom((3.0, -2.0, 0.4), (start.x, start.y, start.theta))
        pub.publish(_initial_pose(*to_map.apply(start.x, start.y, start.theta), "map",
                                  g.plant.sim_ns))
        from ros_helpers import spin_until
        assert spin_until(g.ex, lambda: g.carrot.map_odom is not None
                          and abs(g.carrot.map_odom[1].x - to_map.x) < 1e-6)
        yield g, to_map
    finally:
        g.close()


def test_loopback_overrides_and_launch_plan():
    plant = {p.name: p.value for p in base_overrides({}, False, True, 1.0, loopback=True)
             ["sim_plant"]}
    assert plant["map_frame"] == "map" and plant["publish_clock"] is True
    plan = {n.name: n for n in launch_plan.plan({"base": "true", "loopback": "true"}, "/s")}
    assert plan["sim_plant"].parameters[-1]["map_frame"] == "map"
    assert plan["sim_plant"].parameters[-1]["publish_clock"] is True
    assert all(plan[n].parameters[-1]["use_sim_time"] is True
               for n in ("pid_controller", "diff_drive", "markers"))
    assert plan["diff_drive"].parameters[-1]["use_stamped_cmd_vel"] is False  # Nav2's Twist
    stamped = {n.name: n for n in launch_plan.plan(
        {"base": "true", "loopback": "true", "stamped_cmd_vel": "true"}, "/s")}
    assert stamped["diff_drive"].parameters[-1]["use_stamped_cmd_vel"] is True
    plain = {n.name: n for n in launch_plan.plan({"base": "true"}, "/s")}
    assert "use_stamped_cmd_vel" not in plain["diff_drive"].parameters[-1]
    with pytest.raises(launch_plan.LaunchArgumentError, match="base:=true"):
        launch_plan.plan({"loopback": "true"}, "/s")


def test_a_map_goal_moves_with_map_to_odom(graph_in_map):
    """A goal given in map: when an initialpose in map moves map -> odom, the path and the
    goal's end move with it in odom (as Nav2 transforms its plan every cycle)."""
    g, to_map = graph_in_map
    points = mixed_points()[:120]
    in_map = np.array([to_map.apply(x, y)[:2] for x, y in points])
    g.send(path_poses(in_map, frame="map"))
    g.run_to(g.plant.sim_time + 1.0)
    end = g.carrot.goal.end
    # the robot is said to be 1 m further along x in the map: map -> odom moves by -1 m
    pose = g.plant.plant.state.pose
    here = to_map.apply(pose.x, pose.y, pose.theta)
    pub = g.probe.create_publisher(PoseWithCovarianceStamped, "initialpose", DATA_QOS)
    pub.publish(_initial_pose(here[0] + 1.0, here[1], here[2], "map", g.plant.sim_ns))
    from ros_helpers import spin_until
    assert spin_until(g.ex, lambda: g.carrot.goal is not None
                      and abs(g.carrot.goal.end.x - end.x) > 0.5)
    moved = g.carrot.map_odom[1]
    expected = moved.inverse().apply(*in_map[-1], 0.0)
    assert (g.carrot.goal.end.x, g.carrot.goal.end.y) == pytest.approx(expected[:2], abs=1e-6)


def test_map_frame_cannot_name_the_robots_own_frames(context):
    from wmr_control.base.spec import ParameterError
    from wmr_control.nodes.carrot import Carrot
    from wmr_control.nodes.sim_plant import SimPlant
    for frame in ("odom", "base_link", "left_wheel"):
        with pytest.raises(ParameterError, match="own frames"):
            SimPlant(context=context, parameter_overrides=[Parameter("map_frame", value=frame)])
    with pytest.raises(ParameterError, match="frame itself"):
        Carrot(context=context, parameter_overrides=[Parameter("map_frame", value="odom")])


def test_the_map_frame_is_not_namespaced(context):
    """Under a namespace the robot's frames carry its prefix, the map does not (one map)."""
    from rclpy.executors import SingleThreadedExecutor
    from ros_helpers import spin_until

    from wmr_control.nodes.sim_plant import SimPlant
    plant = SimPlant(context=context, namespace="robot1",
                     parameter_overrides=[Parameter("map_frame", value="map")])
    import rclpy
    probe = rclpy.create_node("probe", context=context)
    ex = SingleThreadedExecutor(context=context)
    for n in (plant, probe):
        ex.add_node(n)
    try:
        static = Collector(probe, TFMessage, "/tf_static", LATCHED_QOS)
        assert spin_until(ex, lambda: _map_odom(static.messages, "map") is not None
                          or any(t.header.frame_id == "map" for m in static.messages
                                 for t in m.transforms))
        pairs = {(t.header.frame_id, t.child_frame_id) for m in static.messages
                 for t in m.transforms}
        assert ("map", "robot1/odom") in pairs
    finally:
        for n in (plant, probe):
            ex.remove_node(n)
        ex.shutdown()
        for n in (plant, probe):
            n.destroy_node()
