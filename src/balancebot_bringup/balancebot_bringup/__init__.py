"""Graph description, runners, launch files, rosbag2 recorder and report.

One graph description serves the one-process and multi-process runners and the launch files.
"""

# Before anything imports numpy: the batched engine and the LQR design must round alike on every
# CPU (balancebot_sim.numerics; importing balancebot_sim pins the numpy and OpenBLAS dispatch).
import balancebot_sim  # noqa: F401
