"""The robot model (URDF) generated from the robot parameters, read by an independent parser
(yourdfpy)."""

import io

import numpy as np
import pytest
import yourdfpy

from wmr_control.model.robot import RobotParams
from wmr_control.model.urdf import robot_urdf


def load(text):
    return yourdfpy.URDF.load(io.StringIO(text), load_meshes=False, build_scene_graph=True)


def test_joints_links_and_sizes_follow_the_parameters():
    robot = RobotParams().replace({"chassis.wheel_radius": 0.12, "chassis.track_width": 0.6,
                                   "chassis.length": 0.8, "chassis.front_distance": 0.55,
                                   "chassis.com_offset": 0.1, "chassis.mass": 90.0,
                                   "chassis.inertia": 6.0})
    urdf = load(robot_urdf(robot))
    joints = {j.name: j for j in urdf.robot.joints}
    assert joints["left_wheel_joint"].type == joints["right_wheel_joint"].type == "continuous"
    assert urdf.actuated_joint_names == ["left_wheel_joint", "right_wheel_joint"]
    for name, y in (("left_wheel_joint", 0.3), ("right_wheel_joint", -0.3)):
        assert joints[name].origin[:3, 3] == pytest.approx([0.0, y, 0.12])
        assert list(joints[name].axis) == pytest.approx([0.0, 1.0, 0.0])
    links = {link.name: link for link in urdf.robot.links}
    assert set(links) == {"base_link", "left_wheel", "right_wheel", "caster"}
    box = links["base_link"].visuals[0]
    assert box.geometry.box.size[0] == pytest.approx(0.8)  # length
    # the box spans from the rear (front_distance - length) to the front (front_distance)
    assert box.origin[0, 3] == pytest.approx(0.55 - 0.4)
    wheel = links["left_wheel"].visuals[0].geometry.cylinder
    assert wheel.radius == pytest.approx(0.12)
    inertial = links["base_link"].inertial
    assert inertial.mass == pytest.approx(90.0)
    assert inertial.inertia[2, 2] == pytest.approx(6.0)
    assert inertial.origin[0, 3] == pytest.approx(0.1)  # centre of mass at h ahead of R


def test_wheel_transforms_at_a_joint_position():
    urdf = load(robot_urdf(RobotParams()))
    urdf.update_cfg({"left_wheel_joint": np.pi / 2, "right_wheel_joint": -np.pi / 3})
    left = urdf.get_transform("left_wheel", "base_link")
    assert left[:3, 3] == pytest.approx([0.0, 0.25, 0.1])
    # a turn about the wheel axis (y): x goes to -z for +90 degrees
    assert left[:3, :3] @ np.array([1.0, 0.0, 0.0]) == pytest.approx([0.0, 0.0, -1.0], abs=1e-9)
    right = urdf.get_transform("right_wheel", "base_link")
    angle = -np.pi / 3
    assert right[:3, :3] @ np.array([1.0, 0.0, 0.0]) == pytest.approx(
        [np.cos(angle), 0.0, -np.sin(angle)], abs=1e-9)


def test_a_prefix_names_every_link():
    urdf = load(robot_urdf(RobotParams(), prefix="robot1/"))
    assert {link.name for link in urdf.robot.links} == {
        "robot1/base_link", "robot1/left_wheel", "robot1/right_wheel", "robot1/caster"}


def test_the_root_link_can_be_another_base_frame(capsys):
    """``wmr urdf --base`` roots the model where sim_plant's ``base_frame`` says."""
    from wmr_control.cli.main import main

    assert main(["urdf", "--base", "base_footprint"]) == 0
    urdf = load(capsys.readouterr().out)
    assert urdf.base_link == "base_footprint"
    assert {j.parent for j in urdf.robot.joints} == {"base_footprint"}
    assert main(["urdf", "--base", "/bad"]) == 2
    assert "--base" in capsys.readouterr().err
