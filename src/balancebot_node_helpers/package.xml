<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>balancebot_node_helpers</name>
  <version>0.1.0</version>
  <description>Helpers shared by every balancebot node process and CLI: the Jazzy main() idiom, executor choice, the spin loops used by runners and tests, and one-line CLI errors.</description>
  <maintainer email="balancebot@example.com">balancebot developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every exec_depend below is imported by the package (checked against its sources). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- pyproject.toml's pytest addopts pass timeout=600: the plugin must be installed. -->
  <test_depend>python3-pytest-timeout</test_depend>
  <!-- The probe node of the executor tests. -->
  <test_depend>std_msgs</test_depend>
  <test_depend>std_srvs</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
