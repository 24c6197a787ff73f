"""Tilt Kalman filter, MJaya-DFLC decomposed fuzzy branches, T1FNN/FCMAC baselines, LQR/PID, fusion, and their ROS 2 nodes."""
