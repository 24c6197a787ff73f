"""Two-wheel self-balancing robot plant and its ROS 2 node.

Euler-Lagrange model, MPU6050 and encoder models, scenarios, the stepping simulator.
"""

from balancebot_sim.numerics import pin_numpy_dispatch as _pin_numpy_dispatch

# Before anything imports numpy: its AVX-512 exp/arctan2 loops round differently from the C
# library, and the batched engine must reproduce the scalar runner (balancebot_sim.numerics).
_pin_numpy_dispatch()
