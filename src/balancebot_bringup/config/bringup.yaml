# Graph-level settings of balancebot_bringup (graph.py). Node parameters live in the packages'
# config/*.yaml (balancebot_sim/config/plant.yaml, balancebot_control/config/control.yaml);
# these values are the defaults of the runners, the launch files and `make demo`.
graph:
  source: sim              # sim (plant node) | serial (balancebot_bridge serial_bridge) | none
                           # (controllers only, use_sim_time: replay a bag into them)
  mode: lockstep           # lockstep | realtime (serial is always realtime)
  controller: mjaya-dflc   # mjaya-dflc | dflc | dflc-literal | t1fnn | fcmac | lqr | pid
  scenario: case1
  seed: -1                 # -1: the scenario's own seed
  port: /dev/ttyACM0       # serial only
  drive: false             # true: the drive node (cmd_vel); a scenario with a drive profile
                           # adds it anyway, playing the profile
  lockstep:
    # The lockstep plant re-sends a sample after resend_period_s (0.25 s); the fusion must wait
    # longer than that before declaring an input stale, or lockstep would not be deterministic.
    fusion_stale_timeout_s: 2.0
    # Driving: a sample waits this long (wall) for its drive/reference before the controllers
    # take the newest; longer than the plant's re-send keeps lockstep deterministic.
    drive_wait_s: 1.0
  realtime:
    fusion_stale_timeout_s: 0.05
    plant_command_timeout_s: 0.05
    drive_wait_s: 0.02        # well inside the fusion's 0.05 s
    imu_max_age_s: 0.2        # serial and none: the bridge stamps with ROS time; none checks
                              # the age against the replayed /clock (use_sim_time)
recorder:
  storage: mcap            # mcap | sqlite3 (falls back to sqlite3 if rosbags lacks mcap)
  topics: ['/clock', 'imu/data_raw', 'imu/data', 'joint_states', 'u_theta', 'u_x',
           'wheel_torque_cmd', 'plant/ground_truth', 'plant/applied_torque',
           'plant/episode_status']
