<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>balancebot_description</name>
  <version>0.1.0</version>
  <description>balancebot URDF (Table 2 masses and inertias, IMU offset of the sensor model), its robot_description publisher, URDF kinematics, an RViz config and a Foxglove layout.</description>
  <maintainer email="balancebot@example.com">balancebot developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every exec_depend below is imported by the package (checked against its sources). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <!-- description_node.py publishes /tf_static and /tf when tf2_msgs is importable (full ROS 2
       installs; the pip-only wheels lack it: no TF then). -->
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>balancebot_node_helpers</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- pyproject.toml's pytest addopts pass timeout=600: the plugin must be installed. -->
  <test_depend>python3-pytest-timeout</test_depend>
  <!-- The URDF test checks the masses, inertias and the IMU offset against the scenario. -->
  <test_depend>balancebot_sim</test_depend>
  <test_depend>builtin_interfaces</test_depend>
  <test_depend>python3-numpy</test_depend>
  <test_depend>python3-yaml</test_depend>
  <!-- Not declared on purpose (pip-only, no rosdep key; requirements.txt pins it):
       * yourdfpy (PyPI `yourdfpy`): test_description_urdf.py loads the URDF with it. -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
