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

from xml.sax.saxutils import escape

from wmr_control.base.wheels import LEFT_JOINT, RIGHT_JOINT
from wmr_control.model.robot import RobotParams

WHEEL_WIDTH_SHARE = 0.15  # wheel width as a share of the track width
WHEEL_MASS = 2.0  # kg: the wheel disc of model.robot.MotorParams.rotor_inertia's source
CHASSIS_HEIGHT_SHARE = 1.0  # chassis box height as a share of the wheel radius


def _inertial(mass: float, ixx: float, iyy: float, izz: float, xyz: str = "0 0 0") -> str:
    return (f'<inertial><origin xyz="{xyz}" rpy="0 0 0"/><mass value="{mass:.9g}"/>'
            f'<inertia ixx="{ixx:.9g}" ixy="0" ixz="0" iyy="{iyy:.9g}" iyz="0" '
            f'izz="{izz:.9g}"/></inertial>')


def robot_urdf(robot: RobotParams, name: str = "wmr", prefix: str = "") -> str:
    """URDF of ``robot``; ``prefix`` goes before every link name (``robot1/base_link``)."""
    c = robot.chassis
    r, b, length = c.wheel_radius, c.track_width, c.length
    height = CHASSIS_HEIGHT_SHARE * r
    width = WHEEL_WIDTH_SHARE * b
    box_x = c.front_distance - length / 2  # box centre ahead of the axle
    caster_r = r / 2
    caster_x = c.front_distance - length + caster_r  # at the rear end

    def link(n: str) -> str:
        return escape(prefix + n, {'"': "&quot;"})

    wheel_izz = WHEEL_MASS * r * r / 2
    wheel_ixx = WHEEL_MASS * (3 * r * r + width * width) / 12
    parts = [
        '<?xml version="1.0"?>',
        f'<robot name="{escape(name)}">',
        f'<link name="{link("base_link")}">',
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
    for joint, side in ((LEFT_JOINT, 1.0), (RIGHT_JOINT, -1.0)):
        wheel = joint.replace("_joint", "")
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
            f'<parent link="{link("base_link")}"/><child link="{link(wheel)}"/>'
            f'<origin xyz="0 {side * b / 2:.9g} {r:.9g}" rpy="0 0 0"/><axis xyz="0 1 0"/>'
            "</joint>",
        ]
    parts += [
        f'<link name="{link("caster")}">',
        f'<visual><geometry><sphere radius="{caster_r:.9g}"/></geometry></visual>',
        f'<collision><geometry><sphere radius="{caster_r:.9g}"/></geometry></collision>',
        _inertial(0.1, 0.4e-1 * caster_r ** 2, 0.4e-1 * caster_r ** 2, 0.4e-1 * caster_r ** 2),
        "</link>",
        f'<joint name="caster_joint" type="fixed"><parent link="{link("base_link")}"/>'
        f'<child link="{link("caster")}"/>'
        f'<origin xyz="{caster_x:.9g} 0 {caster_r:.9g}" rpy="0 0 0"/></joint>',
        "</robot>",
    ]
    return "\n".join(parts) + "\n"
