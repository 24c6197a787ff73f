<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>balancebot_bridge</name>
  <version>0.1.0</version>
  <description>Binary COBS/CRC serial protocol, serial bridge node to the Arduino Mega 2560 firmware, and a simulated board for hardware-in-the-loop tests.</description>
  <maintainer email="balancebot@example.com">balancebot developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every exec_depend below is imported by the package (checked against its sources). The
       robot driver depends on nothing above balancebot_control: no tuner, no matplotlib. -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <!-- ~/arm (std_srvs/SetBool), ~/estop (std_srvs/Trigger) and the estop topic (std_msgs/Empty). -->
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>balancebot_node_helpers</exec_depend>
  <!-- sim_board.py (the simulated board runs the plant core). -->
  <exec_depend>balancebot_sim</exec_depend>
  <!-- motor_map.py: the per-wheel split clamps the yaw torque with drive.limit_yaw_torque. -->
  <exec_depend>balancebot_control</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <!-- pyserial -->
  <exec_depend>python3-serial</exec_depend>
  <!-- PyPI `cobs` (protocol.py): rosdep key python-cobs-pip (ros/rosdistro rosdep/python.yaml,
       installed with pip by rosdep). -->
  <exec_depend>python-cobs-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- pyproject.toml's pytest addopts pass timeout=600: the plugin must be installed. -->
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- Not declared on purpose:
       * crc (PyPI `crc`, test_bridge_protocol.py: an independent CRC-16/CCITT-FALSE): no rosdep
         key; pip-only (requirements.txt pins it).
       * balancebot_bringup: test_bridge_firmware.py / test_bridge_simavr.py (its test helpers)
         and test_bridge_node.py (the link-cut tests drive its graph) import it; it depends on
         this package, so a test_depend would make a cycle. The HIL runner itself lives in
         balancebot_bringup. -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
