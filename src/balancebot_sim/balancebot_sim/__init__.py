"""Nonlinear two-wheel self-balancing robot plant (Euler-Lagrange model, MPU6050 and encoder models, scenarios) and its ROS 2 plant node."""
