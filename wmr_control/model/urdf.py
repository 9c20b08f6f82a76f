"""The robot model as URDF, generated from the robot parameters (no ROS): the simulated robot
and the one RViz shows are the same, never a second hand-kept copy.

``base_link`` is the axle midpoint R on the ground (REP-105; the pose of eq. 1-3), x forward.
The chassis is a box of ``length`` x ``track_width`` whose front is ``front_distance`` ahead of
the axle; the wheels (radius ``wheel_radius``) turn on continuous joints ``left_wheel_joint`` /
``right_wheel_joint`` at y = +-``track_width`` / 2; a caster ball carries the rear; the
centre of mass sits ``com_offset`` (h) ahead of R with the chassis ``mass`` and yaw
``inertia``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from xml.sax.saxutils import escape

from wmr_control.base.wheels import LEFT_JOINT, RIGHT_JOINT
from wmr_control.model.robot import RobotParams

WHEEL_WIDTH_SHARE = 0.15  # wheel width as a share of the track width
WHEEL_MASS = 2.0  # kg: the wheel disc of model.robot.MotorParams.rotor_inertia's source
CHASSIS_HEIGHT_SHARE = 1.0  # chassis box height as a share of the wheel radius
CASTER_JOINT = "caster_joint"


def _inertial(mass: float, ixx: float, iyy: float, izz: float, xyz: str = "0 0 0") -> str:
    return (f'<inertial><origin xyz="{xyz}" rpy="0 0 0"/><mass value="{mass:.9g}"/>'
            f'<inertia ixx="{ixx:.9g}" ixy="0" ixz="0" iyy="{iyy:.9g}" iyz="0" '
            f'izz="{izz:.9g}"/></inertial>')


@dataclass(frozen=True)
class JointOrigin:
    """A joint of the model: its name, parent and child links, and the child's origin in the
    parent (x, y, z) [m]; ``axis_y``: a wheel turning about y (continuous), else fixed."""

    name: str
    parent: str
    child: str
    xyz: tuple[float, float, float]
    axis_y: bool


def caster_radius(robot: RobotParams) -> float:
    return robot.chassis.wheel_radius / 2


def joint_origins(robot: RobotParams, base: str = "base_link") -> list[JointOrigin]:
    """The model's joints (left wheel, right wheel, caster) with their origins, from the robot
    parameters: what the URDF says and what ``sim_plant`` broadcasts on /tf and /tf_static."""
    c = robot.chassis
    r, b = c.wheel_radius, c.track_width
    joints = [JointOrigin(joint, base, joint.replace("_joint", ""), (0.0, side * b / 2, r), True)
              for joint, side in ((LEFT_JOINT, 1.0), (RIGHT_JOINT, -1.0))]
    caster_x = c.front_distance - c.length + caster_radius(robot)  # at the rear end
    joints.append(JointOrigin(CASTER_JOINT, base, "caster",
                              (caster_x, 0.0, caster_radius(robot)), False))
    return joints


def heading_rotation(theta: float) -> tuple[float, float, float, float]:
    """The quaternion (x, y, z, w) of a planar heading ``theta`` [rad] about z (REP-103)."""
    return 0.0, 0.0, math.sin(theta / 2), math.cos(theta / 2)


def wheel_rotation(angle: float) -> tuple[float, float, float, float]:
    """The quaternion (x, y, z, w) of a wheel turned by ``angle`` [rad] about its axis, y."""
    return 0.0, math.sin(angle / 2), 0.0, math.cos(angle / 2)


def _xyz(v: tuple[float, float, float]) -> str:
    return " ".join("0" if x == 0.0 else f"{x:.9g}" for x in v)


def robot_urdf(robot: RobotParams, name: str = "wmr", prefix: str = "",
               base: str = "base_link") -> str:
    """URDF of ``robot``; ``prefix`` goes before every link name (``robot1/base_link``);
    ``base``: the root link's name (``sim_plant``'s ``base_frame``)."""
    c = robot.chassis
    r, b, length = c.wheel_radius, c.track_width, c.length
    height = CHASSIS_HEIGHT_SHARE * r
    width = WHEEL_WIDTH_SHARE * b
    box_x = c.front_distance - length / 2  # box centre ahead of the axle
    caster_r = caster_radius(robot)
    joints = {j.name: j for j in joint_origins(robot, base)}

    def link(n: str) -> str:
        return escape(prefix + n, {'"': "&quot;"})

    wheel_izz = WHEEL_MASS * r * r / 2
    wheel_ixx = WHEEL_MASS * (3 * r * r + width * width) / 12
    parts = [
        '<?xml version="1.0"?>',
        f'<robot name="{escape(name)}">',
        f'<link name="{link(base)}">',
        f'<visual><origin xyz="{box_x:.9g} 0 {r:.9g}" rpy="0 0 0"/>'
        f'<geometry><box size="{length:.9g} {b - width:.9g} {height:.9g}"/></geometry></visual>',
        f'<collision><origin xyz="{box_x:.9g} 0 {r:.9g}" rpy="0 0 0"/>'
        f'<geometry><box size="{length:.9g} {b - width:.9g} {height:.9g}"/></geometry>'
        '</collision>',
        _inertial(c.mass, c.mass * (b * b + height * height) / 12,
                  c.mass * (length * length + height * height) / 12, c.inertia,
                  f"{c.com_offset:.9g} 0 {r:.9g}"),
        "</link>",
    ]
    for joint in (LEFT_JOINT, RIGHT_JOINT):
        wheel = joints[joint].child
        parts += [
            f'<link name="{link(wheel)}">',
            # a cylinder's axis is z: rolled by pi/2 about x so it lies along y
            f'<visual><origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><geometry>'
            f'<cylinder radius="{r:.9g}" length="{width:.9g}"/></geometry></visual>',
            f'<collision><origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><geometry>'
            f'<cylinder radius="{r:.9g}" length="{width:.9g}"/></geometry></collision>',
            _inertial(WHEEL_MASS, wheel_ixx, wheel_izz, wheel_ixx),
            "</link>",
            f'<joint name="{escape(joint)}" type="continuous">'
            f'<parent link="{link(base)}"/><child link="{link(wheel)}"/>'
            f'<origin xyz="{_xyz(joints[joint].xyz)}" rpy="0 0 0"/><axis xyz="0 1 0"/>'
            "</joint>",
        ]
    parts += [
        f'<link name="{link("caster")}">',
        f'<visual><geometry><sphere radius="{caster_r:.9g}"/></geometry></visual>',
        f'<collision><geometry><sphere radius="{caster_r:.9g}"/></geometry></collision>',
        _inertial(0.1, 0.4e-1 * caster_r ** 2, 0.4e-1 * caster_r ** 2, 0.4e-1 * caster_r ** 2),
        "</link>",
        f'<joint name="{CASTER_JOINT}" type="fixed"><parent link="{link(base)}"/>'
        f'<child link="{link("caster")}"/>'
        f'<origin xyz="{_xyz(joints[CASTER_JOINT].xyz)}" rpy="0 0 0"/></joint>',
        "</robot>",
    ]
    return "\n".join(parts) + "\n"
