<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>balancebot_tuner</name>
  <version>0.1.0</version>
  <description>Episode runner, metrics, evaluation/comparison CLIs and the Modified-Jaya learning-rate tuner (offline and as a ROS 2 node).</description>
  <maintainer email="balancebot@example.com">balancebot developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every exec_depend below is imported by the package (checked against its sources). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>balancebot_node_helpers</exec_depend>
  <exec_depend>balancebot_sim</exec_depend>
  <exec_depend>balancebot_control</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- tune.py's progress bar (imported unless the no-progress flag is given). -->
  <exec_depend>python3-tqdm</exec_depend>
  <!-- Not declared on purpose: distributed / dask (PyPI, executors.py, only for
       `executor: dask`): no rosdep key in ros/rosdistro rosdep/*.yaml; pip-only
       (requirements.txt pins them). The default process executor needs neither. -->

  <test_depend>python3-pytest</test_depend>
  <!-- pyproject.toml's pytest addopts pass timeout=600: the plugin must be installed. -->
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <!-- Not declared on purpose:
       * balancebot_bringup: test_tuner_node_graph.py / test_tuner_node_settings.py run the tuner
         in its graph; it depends on this package, so a test_depend would make a cycle. -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
