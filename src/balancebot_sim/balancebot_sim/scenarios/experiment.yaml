# Paper Section 4.3 (hardware experiment) emulated: released from a tilt similar to Case 1,
# continuous airflow from a fan for the whole run (mean force plus slow gusts on the body CoM)
# and a hand push at t = 12 s; 20 s long. The real robot has no impulse at 2 s, and its motors
# are driven through the L298N, so the DC-motor model and a small friction dead zone are on.
# Fan: ~2 m/s of air on a 0.15 m x 0.30 m body, 0.5 rho v^2 Cd A ~ 0.15 N (steady lean about
# -2 deg), gusts 0.05 N std with a 1.5 s time constant. Push: 3 N for 0.1 s (0.3 N*s; the
# project's LQR with the Kalman estimator then peaks at 12.6 deg on average over 20 seeds and
# never falls; the paper reports ~12 deg). These values are ours (the paper gives none), see
# docs/model.md.
name: experiment
duration_s: 20.0
sample_time_s: 0.01
initial_state: {x_m: 0.0, x_dot_mps: 0.0, theta_deg: 8.0, theta_dot_dps: 0.0}
plant: {body_mass_kg: 0.52, chassis_mass_kg: 1.80, com_distance_m: 0.25, wheel_radius_m: 0.04,
        wheel_mass_kg: 0.10, wheel_base_m: 0.14, gravity_mps2: 9.80}
actuator: {torque_limit_nm: 2.0, dead_zone_nm: 0.05, motor_model: true}
noise: {process_std: 0.05, sensor_std: 0.03}
disturbances:
  - {kind: fan, t_s: 0.0, duration_s: .inf, force_n: 0.15, gust_std_n: 0.05,
     gust_time_constant_s: 1.5}
  - {kind: pulse, t_s: 12.0, duration_s: 0.1, force_n: 3.0}
seed: 0
