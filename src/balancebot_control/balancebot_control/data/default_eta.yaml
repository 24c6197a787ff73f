# Default learning rates of the working DFLC and of the T1FNN/FCMAC baselines (docs/dflc.md):
# the consequents learn at the Table 1 upper bound (eta_w = 1e-2), the antecedents (centres,
# spreads) at the Table 1 lower bounds (eta_c = 1e-4, eta_sigma = 1e-5): with the upper bounds
# the centre/spread gradients (which scale with 1/sigma^2) reshape the prior within 0.2 s of a
# large tilt and the robot falls from 30 deg (docs/paper-deviations.md).
# Used until the Modified-Jaya tuner writes tuned_eta.yaml (same format, a ROS 2 parameters file).
tilt_dflc:
  ros__parameters:
    eta_w: 1.0e-2
    eta_c: 1.0e-4
    eta_sigma: 1.0e-5
wheel_dflc:
  ros__parameters:
    eta_w: 1.0e-2
    eta_c: 1.0e-4
    eta_sigma: 1.0e-5
