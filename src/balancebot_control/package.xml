<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>balancebot_control</name>
  <version>0.1.0</version>
  <description>Tilt Kalman filter, MJaya-DFLC decomposed fuzzy branches, T1FNN/FCMAC baselines, LQR/PID, fusion, and their ROS 2 nodes.</description>
  <maintainer email="balancebot@example.com">balancebot developers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every exec_depend below is imported by the package (checked against its sources). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <!-- odometry_node.py publishes /tf when tf2_msgs is importable (full ROS 2 installs; the
       pip-only wheels lack it and the node then publishes odom only). -->
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>balancebot_node_helpers</exec_depend>
  <exec_depend>balancebot_sim</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- pyproject.toml's pytest addopts pass timeout=600: the plugin must be installed. -->
  <test_depend>python3-pytest-timeout</test_depend>
  <!-- Not declared on purpose (pip-only, no rosdep key in ros/rosdistro rosdep/*.yaml;
       requirements.txt pins them):
       * skfuzzy (PyPI `scikit-fuzzy`): test_fuzzy_cores.py checks the membership functions
         against it.
       * balancebot_tuner: test_classical_lqr.py, test_classical_pid.py,
         test_fuzzy_controllers.py and test_batch_control_episodes.py run episodes with its
         runner; it depends on this package, so a test_depend would make a cycle (colcon orders
         by test dependencies too). Run them in a workspace with the tuner built.
       * balancebot_tuner, balancebot_bringup (integration tests of the encoder-less estimate):
         test_wheel_estimator.py (the tuner's episode runner), test_wheel_estimator_graph.py
         (the bringup's graph runner + the tuner's runner), test_wheel_estimator_node.py (the
         bringup's test helpers); both depend on this package (a cycle as above).
       * balancebot_bringup: test_fusion_yaw.py and test_fusion_yaw_graph.py (the fusion's yaw
         torque, with the bringup's test helpers and graph); a cycle as above. -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
