# balancebot_control node parameters, keyed by node name. Learning rates and branch gains are NOT set
# here: their defaults come from the core presets (learning.py, data/default_eta.yaml or eta_file),
# so the graph runs exactly the controller the episode runner builds. Override them per run
# (--ros-args -p eta_w:=...) or live (ros2 param set /tilt_dflc eta_w 0.002).
imu_filter:
  ros__parameters:
    filter: kalman
    init_from_accel: true
    q_angle: 0.001
    q_bias: 0.003
    r_measure: 0.03
    constant_dt: 0.0       # 0: dt from header stamps
    sample_grid_s: 0.0     # the bringup sets Ts for the simulated plant (bit-exact dt)
    input_timeout_s: 1.0
tilt_dflc:
  ros__parameters:
    branch: tilt
    learner: dflc
    eta_file: ''
    scenario: case1
    seed: -1
wheel_dflc:
  ros__parameters:
    branch: wheel
    learner: dflc
    eta_file: ''
    scenario: case1
    seed: -1
fusion:
  ros__parameters:
    scenario: case1
    alpha: 0.7
    stale_timeout_s: 0.1
classical:
  ros__parameters:
    controller: lqr
    scenario: case1
    seed: -1
    sample_grid_s: 0.0
odometry:
  ros__parameters:
    scenario: case1
    odometry_origin: encoder   # encoder (simulator) | start (encoders zeroed at power-on)
    yaw_mode: planar           # planar (yaw 0) | differential (yaw from the two wheels)
    odom_frame: odom
    base_frame: base_link
    publish_tf: true           # only where tf2_msgs is importable (full ROS 2 install)
    slip_variance_per_m: 1.0e-4
drive:
  ros__parameters:
    scenario: case1
    play_scenario: false       # true: the scenario's drive profile instead of cmd_vel
    yaw_rate_source: encoders  # encoders (r (w_R - w_L) / D) | gyro (imu/data_raw z)
    sample_grid_s: 0.0         # the bringup sets Ts for the simulated plant
    cmd_vel_timeout_s: 0.5     # no cmd_vel this long: stand still
    # The limits (max_speed_mps, max_accel_mps2, max_yaw_rate_dps, max_yaw_accel_dps2) and the
    # yaw-rate PI gains (yaw_kp_nms_per_rad, yaw_ki_nm_per_rad) default to the core's values
    # (balancebot_control/drive.py, where they are derived); override them here or live.
