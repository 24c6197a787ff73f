# MJaya-tuned learning rates: J_best = 104.558 (default eta: J = 358.473), 1000 evaluations
# controller dflc, scenarios case1, seeds 1000..1004, P=20, K=50, optimizer seed 0, code fingerprint 0ab3042b817f
tilt_dflc:
  ros__parameters:
    eta_w: 0.006126721533922483
    eta_c: 0.0001
    eta_sigma: 1e-05
wheel_dflc:
  ros__parameters:
    eta_w: 0.006126721533922483
    eta_c: 0.0001
    eta_sigma: 1e-05
