<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>balancebot_bringup</name>
  <version>0.1.0</version>
  <description>Graph description, one-process and multi-process runners, launch files, rosbag2 recorder and report for balancebot.</description>
  <maintainer email="balancebot@example.com">balancebot developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>balancebot_sim</exec_depend>
  <exec_depend>balancebot_control</exec_depend>
  <exec_depend>balancebot_bridge</exec_depend>
  <exec_depend>balancebot_tuner</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
