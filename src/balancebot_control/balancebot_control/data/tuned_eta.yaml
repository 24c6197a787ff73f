# MJaya-tuned learning rates: J_best = 73.131 (default eta: J = 74.0798), 1000 evaluations
# controller dflc, scenarios case1, seeds 1000..1004, P=20, K=50, optimizer seed 0, code fingerprint b289044473fb
tilt_dflc:
  ros__parameters:
    eta_w: 0.0005354504231862384
    eta_c: 0.005
    eta_sigma: 0.001
wheel_dflc:
  ros__parameters:
    eta_w: 0.0005354504231862384
    eta_c: 0.005
    eta_sigma: 0.001
