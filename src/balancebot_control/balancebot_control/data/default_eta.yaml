# Default learning rates of the working DFLC and of the T1FNN/FCMAC baselines (docs/dflc.md):
# the Table 1 upper bounds, i.e. the fastest adaptation the paper admits (same as dflc-literal).
# Used until the Modified-Jaya tuner writes tuned_eta.yaml (same format, a ROS 2 parameters file).
tilt_dflc:
  ros__parameters:
    eta_w: 1.0e-2
    eta_c: 5.0e-3
    eta_sigma: 1.0e-3
wheel_dflc:
  ros__parameters:
    eta_w: 1.0e-2
    eta_c: 5.0e-3
    eta_sigma: 1.0e-3
