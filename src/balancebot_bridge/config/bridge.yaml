# balancebot_bridge parameters (loaded by balancebot_bringup.graph for source: serial).
# Descriptions and ranges: `ros2 param describe /serial_bridge <name>` or bridge_node.py.
serial_bridge:
  ros__parameters:
    port: /dev/ttyACM0            # prefer /dev/serial/by-id/usb-Arduino...-if00 on the robot
    baud_rate: 115200
    sample_rate_hz: 100
    accel_range_g: 4              # MPU6050 full scales (the simulator's defaults)
    gyro_range_dps: 500
    dlpf_cfg: 3                   # 44 Hz accel / 42 Hz gyro bandwidth
    board_watchdog_ms: 100        # board: motors off without a valid PWM frame for this long
    fall_limit_deg: 45.0          # board: motors off beyond this |tilt|
    imu_axis_map: [1, 2, 3]       # body x, y, z = chip +X, +Y, +Z
    encoder_counts_per_rev: 2200  # 11-pulse Hall x4 edges x 1:50 gearbox
    frame_id: imu_link
    gyro_noise_std_radps: 0.03    # imu/data_raw covariances = std^2 (the paper's sensor noise;
    accel_noise_std_mps2: 0.294   # measure your board at rest and set them)
    reset_wait_s: 2.0             # Mega bootloader after the DTR reset (~1.6 s)
    reconnect_period_s: 1.0
    link_timeout_s: 0.5
    heartbeat_period_s: 0.1
    diagnostics_period_s: 1.0
    command_timeout_s: 0.1        # host watchdog: PWM 0 when wheel_torque_cmd goes stale
    supply_voltage_v: 12.0        # motor map (motor_map.py), same values as balancebot_sim
    driver_drop_v: 2.0
    rated_voltage_v: 12.0
    stall_torque_nm: 1.2
    no_load_speed_radps: 20.94
    pwm_dead_zone: 20
    back_emf_compensation: true
    link_process: true            # the serial link in its own OS process (a DDS stall cannot stop it)
    auto_arm: false               # the board starts disarmed: arm with ~/arm (tests/HIL only: true)
    hold_after_s: 0.025           # board hold mode: engages after this long without a fresh command
    hold_timeout_s: 1.5           # board: motors off after this long without a command
    hold_handback_periods: 5      # board: blend back to the host's PWM over this many periods
    hold_gains: [12.43, 1.05, 0.047]  # N*m/rad tilt, N*m/(rad/s) rate, N*m/(rad/s) wheel
