<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>balancebot_sim</name>
  <version>0.1.0</version>
  <description>Nonlinear two-wheel self-balancing robot plant (Euler-Lagrange model, MPU6050 and encoder models, scenarios) and its ROS 2 plant node.</description>
  <maintainer email="balancebot@example.com">balancebot developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every exec_depend below is imported by the package (checked against its sources). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>balancebot_node_helpers</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- pyproject.toml's pytest addopts pass timeout=600: the plugin must be installed. -->
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- Not declared on purpose: balancebot_control and balancebot_bringup, imported by the
       integration tests test_encoders_plant_node.py (the plant node without encoders, driven by
       the bringup's test helpers and the control estimator) and test_plant_node_yaw.py (the
       turning plant node against the core, with the control conversions); balancebot_tuner,
       imported by test_sim_golden.py (sha256 goldens of run_episode on the planar scenarios);
       all depend on this package, so a test_depend would make a cycle. -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
