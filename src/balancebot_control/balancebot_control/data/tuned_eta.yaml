# Fair tuning (balancebot_tuner.fair), controller mjaya-dflc: training J 77.6706 (default eta 79.7315), protocol 9e0210dcb075f89a
# command: python -m balancebot_tuner.fair --controllers mjaya-dflc --population 20 --iterations 30 --seeds 2 --draws 5 --out /tmp/fair/fuzzy --write-defaults src/balancebot_control/balancebot_control/data/fair_defaults.yaml --params-copy src/balancebot_control/balancebot_control/data/tuned_eta.yaml
# date 2026-12-24T10:34:18Z, git commit 62826d12dacf21a4e21eb15d4a098035c45b7d0a
tilt_dflc:
  ros__parameters:
    eta_w: 0.01
    eta_c: 0.00010121326275495792
    eta_sigma: 4.770273887952223e-05
wheel_dflc:
  ros__parameters:
    eta_w: 0.01
    eta_c: 0.00010121326275495792
    eta_sigma: 4.770273887952223e-05
