<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>balancebot_bridge</name>
  <version>0.1.0</version>
  <description>Binary COBS/CRC serial protocol, serial bridge node to the Arduino Mega 2560 firmware, and a simulated board for hardware-in-the-loop tests.</description>
  <maintainer email="balancebot@example.com">balancebot developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every exec_depend below is imported by the package (checked against its sources). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>balancebot_node_helpers</exec_depend>
  <exec_depend>balancebot_sim</exec_depend>
  <!-- sim_board.py (Trajectory) and hil.py (metrics) import balancebot_tuner. -->
  <exec_depend>balancebot_tuner</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- pyserial: rosdep key python3-serial. -->
  <exec_depend>python3-serial</exec_depend>
  <!-- Not declared on purpose:
       * cobs (PyPI `cobs`, protocol.py): no rosdep key and no Debian package for Jazzy's
         platforms; install it with pip (requirements.txt pins it).
       * balancebot_bringup: hil.py imports its graph and runners (the `hil` entry point only),
         but balancebot_bringup already exec_depends on this package; declaring it here would
         make a dependency cycle. Install balancebot_bringup to use `hil`. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
