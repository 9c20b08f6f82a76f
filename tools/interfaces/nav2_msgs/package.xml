<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<!-- Only the FollowPath action of ROS 2 Jazzy's nav2_msgs (ros-navigation/navigation2, branch
     jazzy, 1.3.13), built by tools/build_interfaces.sh into the venv where no nav2_msgs exists.
     action/FollowPath.action is that branch's file byte for byte, so the type hashes on the wire
     equal Jazzy's and a real Nav2 controller_server or its clients match them. -->
<package format="3">
  <name>nav2_msgs</name>
  <version>1.3.13</version>
  <description>nav2_msgs/action/FollowPath only (a local build for the wmr_control venv).</description>
  <maintainer email="wmr-control@example.com">wmr_control maintainers</maintainer>
  <license>Apache-2.0</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>action_msgs</depend>
  <depend>builtin_interfaces</depend>
  <depend>geometry_msgs</depend>
  <depend>nav_msgs</depend>
  <depend>std_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
