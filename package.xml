<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>wmr_control</name>
  <version>0.1.0</version>
  <description>
    Differential-drive WMR trajectory tracking after "A Motion Control Scheme for a WMR based on
    Input-Output Feedback Linearization and PID": full robot and DC-motor plant, Follow-the-Carrot
    feedback linearisation (outer loop) and velocity-form PID (inner loop).
  </description>
  <maintainer email="wmr-control@example.com">wmr_control maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>  <!-- the managed nodes (rclpy.lifecycle) -->
  <exec_depend>nav2_msgs</exec_depend>  <!-- carrot's follow_path (FollowPath) -->
  <exec_depend>launch</exec_depend>  <!-- launch/wmr_sim.launch.py -->
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend version_gte="0.60" version_lt="0.69">python3-numba</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <!-- foxglove_bridge and wmr bringup --foxglove need foxglove-sdk (pip; no rosdep key): the
       rest runs without it, and a ROS install has the C++ foxglove_bridge as well -->
  <!-- rosbags (bags without rosbag2) has no rosdep key: pip install rosbags (setup.py);
       Dask (wmr sweep/tune dash-dash-dask) is the optional extra wmr_control[dask]. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
