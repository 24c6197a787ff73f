# Paper Section 4, Case 2: as Case 1 but released from 15 deg.
name: case2
duration_s: 10.0
sample_time_s: 0.01
initial_state: {x_m: 0.0, x_dot_mps: 0.0, theta_deg: 15.0, theta_dot_dps: 0.0}
plant: {body_mass_kg: 0.52, chassis_mass_kg: 1.80, com_distance_m: 0.25, wheel_radius_m: 0.04,
        wheel_mass_kg: 0.10, wheel_base_m: 0.14, gravity_mps2: 9.80}
actuator: {torque_limit_nm: 2.0, dead_zone_nm: 0.0}
noise: {process_std: 0.05, sensor_std: 0.03}
disturbances: [{t_s: 2.0, duration_s: 0.02, torque_nm: 3.0}]
seed: 0
# Wheel encoders (not on the paper's prototype): sensors.encoders=false runs without them
# (docs/encoderless.md).
sensors: {encoders: true}
