# Fair tuning (balancebot_tuner.fair), controller mjaya-dflc: training J 669.175 (default eta 734.658), protocol 9e0210dcb075f89a
# command: python -m balancebot_tuner.fair --controllers mjaya-dflc --population 20 --iterations 30 --seeds 2 --draws 5 --out /tmp/fair/fuzzy --write-defaults /tmp/fair/fair_defaults.yaml --params-copy /tmp/fair/tuned_eta.yaml
# date 2026-12-18T12:09:57Z, git commit 08360f9d3f9990abcd8e8db93c6f430373a1180d
tilt_dflc:
  ros__parameters:
    eta_w: 0.0065487605743239094
    eta_c: 0.0001
    eta_sigma: 1.0e-05
wheel_dflc:
  ros__parameters:
    eta_w: 0.0065487605743239094
    eta_c: 0.0001
    eta_sigma: 1.0e-05
