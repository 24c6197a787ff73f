# Small-budget reference of the fair tuning (test_fair_tuning.py): the outcome of
#   python -m balancebot_tuner.fair <args below> --out DIR
# (DIR/defaults.yaml: values, j_train). Deterministic; regenerate only after a deliberate change of
# the plant, estimator, objective or the classical controllers.
args:
- --controllers
- lqr
- pid
- --population
- '4'
- --iterations
- '2'
- --seeds
- '1'
- --draws
- '1'
- --eval-seeds
- '1'
- --eval-draws
- '1'
- --workers
- '1'
- --quiet
controllers:
  lqr:
    values:
      q_x: 46.722042258706644
      q_x_dot: 5783.201900821475
      q_theta: 8.046067741613127
      q_theta_dot: 0.24418044559705301
      r: 1.597987697547898
    j_train: 67.72611213208701
  pid:
    values:
      kp_theta: 42.319495174775334
      kd_theta: 6.298657106326142
      kp_x: 0.4338022121585965
      kd_x: 0.930870647820965
    j_train: 139.01419753825894
