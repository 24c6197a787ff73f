"""Two-wheel self-balancing robot plant and its ROS 2 node.

Euler-Lagrange model, MPU6050 and encoder models, scenarios, the stepping simulator.
"""
