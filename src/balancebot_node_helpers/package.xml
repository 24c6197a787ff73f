<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>balancebot_node_helpers</name>
  <version>0.1.0</version>
  <description>Helpers shared by every balancebot node process: the Jazzy main() idiom, executor choice and the spin loops used by runners and tests.</description>
  <maintainer email="balancebot@example.com">balancebot developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every exec_depend below is imported by the package (checked against its sources). -->
  <exec_depend>rclpy</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
