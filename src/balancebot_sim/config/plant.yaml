# balancebot_sim plant node parameters (ros2 run balancebot_sim plant --ros-args --params-file ...).
# The bringup graph (balancebot_bringup/graph.py) loads this file and overrides scenario/seed/mode.
plant:
  ros__parameters:
    scenario: case1          # built-in name (case1, case2, experiment) or a scenario YAML path
    seed: -1                 # -1: the scenario file's seed
    duration_s: 0.0          # 0: the scenario's duration
    mode: lockstep           # lockstep | realtime (read-only)
    command_timeout_s: 0.05  # realtime: zero torque when the newest command is older (s)
    resend_period_s: 0.25    # lockstep: re-publish the sample when its command is late (s)
    autostart: true
    publish_clock: true
