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
  <!-- The recorded message types (recorder.py / play.py resolve them by name): -->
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
  <!-- live_view.py / live_view_node.py (the URDF and its kinematics); graph.py names its
       description_publisher node. -->
  <exec_depend>balancebot_description</exec_depend>
  <!-- launch/*.launch.py (full ROS 2 installs only; the pip-only runners do not need them). -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- balancebot.launch.py record:=DIR / play:=BAG run `ros2 bag record -s mcap` / `ros2 bag
       play` (the pip-only `record` / `play` executables use rosbags instead). -->
  <exec_depend>ros2bag</exec_depend>
  <exec_depend>rosbag2_storage_mcap</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- PyPI `rosbags` (recorder.py, play.py, report.py): rosdep key python3-rosbags-pip. -->
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- Not declared on purpose (pip-only, no rosdep key; requirements.txt pins them):
       * foxglove (PyPI `foxglove-sdk`): live_view.py serves the graph over the Foxglove
         WebSocket protocol with it.
       * websockets (PyPI `websockets`): test_bringup_live_view.py is a WebSocket client of the
         live view (a rosdep key python3-websockets may exist: not checked). -->

  <test_depend>python3-pytest</test_depend>
  <!-- pyproject.toml's pytest addopts pass timeout=600: the plugin must be installed. -->
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>builtin_interfaces</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
