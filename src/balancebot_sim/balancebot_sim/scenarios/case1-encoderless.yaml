# Case 1 on the paper's prototype as built: an MPU6050 and no wheel encoders. The plant publishes
# no joint_states; the controllers get x and x_dot from the wheel_estimator (x-momentum driven by
# the commanded torque, tilt from the IMU), see docs/encoderless.md. x drifts (measured 0.62 m
# mean, 1.85 m worst over 10 s on 20 held-out seeds): nothing observes it without a wheel or
# ground reference.
base: case1
name: case1-encoderless
sensors: {encoders: false}
