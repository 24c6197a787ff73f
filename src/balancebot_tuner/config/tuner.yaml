# balancebot_tuner `tuner` node parameters (ros2 run balancebot_tuner tuner --ros-args --params-file
# this-file). Every parameter is documented in its ParameterDescriptor (ros2 param describe
# /tuner <name>) and in docs/tuner-node.md. Start a run with `ros2 service call /tuner/tune
# std_srvs/srv/Trigger`; progress on the latched /tuner/status (std_msgs/String, JSON).
tuner:
  ros__parameters:
    population: 4            # P
    iterations: 3            # K (incl. the initial population): P*K evaluations
    seeds: [0]               # episode seeds; J = mean over them (case1's file seed is 0)
    optimizer_seed: 0
    p_second_worst: 0.3
    greedy: true
    classic: false
    log_space: false
    lipschitz: 1.0           # L_J of eq (23): eta < 2 / L_J
    eta_lower: [0.0001, 0.0001, 0.00001]   # Table 1 bounds of [eta_w, eta_c, eta_sigma]
    eta_upper: [0.01, 0.005, 0.001]
    weights:
      q_theta: 1.0           # 1/rad
      q_x: 0.2               # 1/m
      r_u: 0.01              # 1/(N*m)
      q_d: 1.0               # 1/rad, after the first disturbance
      fall_x_m: 1.0          # m
      fall_offset: 100.0
      effort: command        # command | applied
      disturbance_time_s: -1.0   # -1: the scenario's first disturbance
    scenario: case1          # must be the scenario the graph was started with
    duration_s: 0.0          # 0: the scenario's duration
    output_dir: results/tuner
    fresh: false             # true discards a checkpoint in output_dir (else: resume)
    evaluate_default: true
    apply_best: true
    plots: false
    service_timeout_s: 2.0
    stall_timeout_s: 5.0
    startup_timeout_s: 30.0   # joining a running episode: first command within this
    episode_timeout_s: 300.0
