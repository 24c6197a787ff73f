"""Tilt estimation and the balancing controllers, with their ROS 2 nodes.

Kalman filter, MJaya-DFLC decomposed fuzzy branches, T1FNN/FCMAC baselines, LQR/PID, fusion.
"""
