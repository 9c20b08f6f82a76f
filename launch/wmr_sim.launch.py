"""The wmr_control graph as four processes: sim_plant, carrot, fbl_controller, pid_controller.

    ros2 launch wmr_control wmr_sim.launch.py trajectory:=mixed
    ros2 launch wmr_control wmr_sim.launch.py lockstep:=true namespace:=robot1

Parameters come from the installed config/robot.yaml ('/**': the robot, read by every node)
and config/wmr_control.yaml (each node's defaults), then from ``params_file`` (applied last;
by default wmr_control.yaml again). With ``lockstep:=true`` sim_plant owns /clock, advances
only when the controllers have answered, and every node runs on simulated time.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

NODES = ("sim_plant", "carrot", "fbl_controller", "pid_controller")


def generate_launch_description() -> LaunchDescription:
    share = FindPackageShare("wmr_control")
    node_defaults = PathJoinSubstitution([share, "config", "wmr_control.yaml"])
    lockstep = ParameterValue(LaunchConfiguration("lockstep"), value_type=bool)
    actions = [
        DeclareLaunchArgument("trajectory", default_value="lemniscate",
                              description="line, circle, square, mixed or lemniscate"),
        DeclareLaunchArgument("lockstep", default_value="false",
                              description="simulated time, one step per controller answer"),
        DeclareLaunchArgument("namespace", default_value="", description="namespace of the robot"),
        DeclareLaunchArgument("params_file", default_value=node_defaults,
                              description="a ROS params file applied last"),
    ]
    for name in NODES:
        extra = {"lockstep": lockstep}
        if name != "sim_plant":  # sim_plant owns the clock; the others follow it
            extra["use_sim_time"] = lockstep
        if name == "carrot":
            extra["trajectory"] = LaunchConfiguration("trajectory")
        actions.append(Node(
            package="wmr_control", executable=name, name=name,
            namespace=LaunchConfiguration("namespace"),
            parameters=[PathJoinSubstitution([share, "config", "robot.yaml"]), node_defaults,
                        extra, LaunchConfiguration("params_file")],
            output="screen", emulate_tty=True,
        ))
    return LaunchDescription(actions)
