"""Episode runner, metrics, evaluation CLIs and the Modified-Jaya tuner.

Offline (process pool) and as a ROS 2 node driving the live graph.
"""

# Before anything imports numpy: the batched engine and the LQR design must round alike on every
# CPU (balancebot_sim.numerics; importing balancebot_sim pins the numpy and OpenBLAS dispatch).
import balancebot_sim  # noqa: F401
