# Driving with turning (issue #13): Case 1's plant, noise and sensors, released from 3 deg, a
# scripted cmd_vel played by time: stand 1 s, cruise at 0.3 m/s, turn left at 45 deg/s for 2 s
# (90 deg), cruise straight, a 3 N*m / 0.02 s push on the body at t = 8 s while cruising, stop
# at t = 10 s. Commands hold from their t_s until the next one. The yaw model is ours (the paper
# is planar): docs/model.md, "Yaw"; docs/paper-deviations.md.
base: case1
name: drive
duration_s: 14.0
initial_state: {x_m: 0.0, x_dot_mps: 0.0, theta_deg: 3.0, theta_dot_dps: 0.0}
disturbances: [{t_s: 8.0, duration_s: 0.02, torque_nm: 3.0}]
drive:
  - {t_s: 0.0, speed_mps: 0.0, yaw_rate_dps: 0.0}
  - {t_s: 1.0, speed_mps: 0.3, yaw_rate_dps: 0.0}
  - {t_s: 4.0, speed_mps: 0.3, yaw_rate_dps: 45.0}
  - {t_s: 6.0, speed_mps: 0.3, yaw_rate_dps: 0.0}
  - {t_s: 10.0, speed_mps: 0.0, yaw_rate_dps: 0.0}
