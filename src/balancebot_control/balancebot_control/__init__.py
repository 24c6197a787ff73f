"""Tilt estimation and the balancing controllers, with their ROS 2 nodes.

Kalman filter, MJaya-DFLC decomposed fuzzy branches, T1FNN/FCMAC baselines, LQR/PID, fusion.
"""

# Before anything imports numpy: the batched engine and the LQR design must round alike on every
# CPU (balancebot_sim.numerics; importing balancebot_sim pins the numpy and OpenBLAS dispatch).
import balancebot_sim  # noqa: F401
