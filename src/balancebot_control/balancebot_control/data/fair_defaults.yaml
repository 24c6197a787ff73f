# Controller defaults produced by the fair tuning procedure (python -m balancebot_tuner.fair,
# docs/tuning.md). lqr.DEFAULT_Q / DEFAULT_R and pid.DEFAULT_GAINS are read from this file;
# the mjaya-dflc learning rates are also written to tuned_eta.yaml (tested equal).
# protocol: the budget, objective, training and evaluation set shared by every section.
protocol:
  format: 1
  mjaya:
    population: 20
    iterations: 30
    p_second_worst: 0.3
    greedy: true
    classic: false
    cap_margin: 0.999
    log_space: true
    optimizer_seed: 0
    evaluations_per_controller: 600
  objective:
    q_theta: 1.0
    q_x: 0.2
    r_u: 0.01
    q_d: 1.0
    disturbance_time_s: null
    fall_x_m: 1.0
    fall_offset: 100.0
    effort: command
  training:
    scenarios:
    - case1
    - case2
    seeds:
    - 2000
    - 2001
    family_seed: 2000
    draws: 5
    include_nominal: true
    cross: true
    episodes_per_candidate: 24
  evaluation:
    seeds:
    - 100
    - 101
    - 102
    - 103
    - 104
    - 105
    - 106
    - 107
    family_seed: 1000
    draws: 16
controllers:
  lqr:
    values:
      q_x: 6.903190850626422
      q_x_dot: 109.33061732435912
      q_theta: 199.08773276691227
      q_theta_dot: 0.014426325886889857
      r: 4.018114183102887
    space:
      names:
      - q_x
      - q_x_dot
      - q_theta
      - q_theta_dot
      - r
      lower:
      - 0.0001
      - 0.0001
      - 0.0001
      - 0.0001
      - 0.1
      upper:
      - 100000.0
      - 100000.0
      - 100000.0
      - 100000.0
      - 10.0
      search: log10
    j_train: 64.99828846120221
    protocol_digest: 9e0210dcb075f89a
    command: python -m balancebot_tuner.fair --controllers lqr --population 20 --iterations 30 --seeds
      2 --draws 5 --out /tmp/fair/lqr --write-defaults /tmp/fair/fair_defaults.yaml
    date: '2026-12-18T11:17:02Z'
    git_commit: 07c22df45853eb1fdde459b857b06c7a2fad8ae5
  pid:
    values:
      kp_theta: 14.28102945116031
      kd_theta: 1.000602804110461
      kp_x: 0.12760260199184648
      kd_x: 0.4043988921214274
    space:
      names:
      - kp_theta
      - kd_theta
      - kp_x
      - kd_x
      lower:
      - 1.0
      - 0.05
      - 0.01
      - 0.01
      upper:
      - 100.0
      - 10.0
      - 5.0
      - 5.0
      search: log10
    j_train: 54.21655045154546
    protocol_digest: 9e0210dcb075f89a
    command: python -m balancebot_tuner.fair --controllers lqr pid --population 20 --iterations 30 --seeds
      2 --draws 5 --out /tmp/fair/lqr_pid --write-defaults /tmp/fair/fair_defaults.yaml
    date: '2026-12-18T11:07:08Z'
    git_commit: a9e52642e8bf4bd44c44e546d06d3de284b85ca6
  mjaya-dflc:
    values:
      eta_w: 0.01
      eta_c: 0.00010121326275495792
      eta_sigma: 4.770273887952223e-05
    space:
      names:
      - eta_w
      - eta_c
      - eta_sigma
      lower:
      - 0.0001
      - 0.0001
      - 1.0e-05
      upper:
      - 0.01
      - 0.005
      - 0.001
      search: log10
    j_train: 77.6706441332621
    protocol_digest: 9e0210dcb075f89a
    command: python -m balancebot_tuner.fair --controllers mjaya-dflc --population 20 --iterations 30
      --seeds 2 --draws 5 --out /tmp/fair/fuzzy --write-defaults src/balancebot_control/balancebot_control/data/fair_defaults.yaml
      --params-copy src/balancebot_control/balancebot_control/data/tuned_eta.yaml
    date: '2026-12-24T10:34:18Z'
    git_commit: 62826d12dacf21a4e21eb15d4a098035c45b7d0a
