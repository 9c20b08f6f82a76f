"""The wmr_control graph as processes: sim_plant, carrot, fbl_controller, pid_controller and
markers (what RViz shows of the run); with ``base:=true`` the simulated diff-drive base
instead: sim_plant, pid_controller, diff_drive (cmd_vel in) and markers.

    ros2 launch wmr_control wmr_sim.launch.py trajectory:=mixed
    ros2 launch wmr_control wmr_sim.launch.py lockstep:=true namespace:=robot1
    ros2 launch wmr_control wmr_sim.launch.py params_file:=my.yaml trajectory:=circle
    ros2 launch wmr_control wmr_sim.launch.py feedback:=wheel_odom
    ros2 launch wmr_control wmr_sim.launch.py base:=true
    ros2 launch wmr_control wmr_sim.launch.py lifecycle:=true autostart:=false

Each node reads the installed config/robot.yaml ('/**': the robot), config/wmr_control.yaml
(each node's defaults), then ``params_file`` if given, then the launch arguments, which win.
With ``lockstep:=true`` sim_plant owns /clock, advances only when the controllers have
answered, and every node runs on simulated time; with a namespace too, that clock is
``/<namespace>/clock``, so two robots in one domain keep their own times. What each node
gets, in which order, is decided by wmr_control.graph.launch_plan (tested without launch_ros); this
file only applies it.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, OpaqueFunction
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.substitutions import FindPackageShare

from wmr_control.graph import launch_plan


def _nodes(context) -> list:
    args = {a.name: LaunchConfiguration(a.name).perform(context) for a in launch_plan.ARGUMENTS}
    share = FindPackageShare("wmr_control").perform(context)
    return [Node(package="wmr_control", executable=node.executable, name=node.name,
                 namespace=node.namespace, parameters=node.parameters,
                 remappings=list(node.remappings), output="screen", emulate_tty=True)
            for node in launch_plan.plan(args, share)]


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription(
        [DeclareLaunchArgument(a.name, default_value=a.default, description=a.description)
         for a in launch_plan.ARGUMENTS]
        + [OpaqueFunction(function=_nodes)])
