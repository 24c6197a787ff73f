<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>balancebot_bringup</name>
  <version>0.1.0</version>
  <description>Graph description, one-process and multi-process runners, launch files, rosbag2 recorder and report for balancebot.</description>
  <maintainer email="balancebot@example.com">balancebot developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every exec_depend below is imported by the package (checked against its sources). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <!-- recorder.py imports the recorded message types by name: -->
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>balancebot_node_helpers</exec_depend>
  <exec_depend>balancebot_sim</exec_depend>
  <exec_depend>balancebot_control</exec_depend>
  <exec_depend>balancebot_bridge</exec_depend>
  <exec_depend>balancebot_tuner</exec_depend>
  <!-- launch/*.launch.py (full ROS 2 installs only; the pip-only runners do not need them). -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- Not declared on purpose: rosbags (PyPI `rosbags`, recorder.py and report.py write and read
       the bags): it has no rosdep key; install it with pip (requirements.txt pins it). -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
