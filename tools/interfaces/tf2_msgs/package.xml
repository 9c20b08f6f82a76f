<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<!-- Only TFMessage of ROS 2 Jazzy's tf2_msgs (ros2/geometry2), built by tools/build_interfaces.sh
     into the venv where no tf2_msgs exists. Same package name, message name and definition, so
     the type hash on the wire equals Jazzy's and real tf2/RViz peers match it. -->
<package format="3">
  <name>tf2_msgs</name>
  <version>0.36.0</version>
  <description>tf2_msgs/msg/TFMessage only (a local build for the wmr_control venv).</description>
  <maintainer email="wmr-control@example.com">wmr_control maintainers</maintainer>
  <license>BSD-3-Clause</license>

  <buildtool_depend>ament_cmake</buildtool_depend>
  <buildtool_depend>rosidl_default_generators</buildtool_depend>

  <depend>geometry_msgs</depend>

  <exec_depend>rosidl_default_runtime</exec_depend>

  <member_of_group>rosidl_interface_packages</member_of_group>

  <export>
    <build_type>ament_cmake</build_type>
  </export>
</package>
