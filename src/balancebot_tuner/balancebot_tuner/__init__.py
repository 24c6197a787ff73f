"""Episode runner, metrics, evaluation CLIs and the Modified-Jaya tuner.

Offline (process pool) and as a ROS 2 node driving the live graph.
"""
