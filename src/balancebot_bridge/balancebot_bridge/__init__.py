"""Real-robot link: serial protocol, bridge node, firmware, simulated board.

COBS/CRC-16 frames to the Arduino Mega 2560; a simulated board for hardware-in-the-loop tests.
"""

# Before anything imports numpy: the batched engine and the LQR design must round alike on every
# CPU (balancebot_sim.numerics; importing balancebot_sim pins the numpy and OpenBLAS dispatch).
import balancebot_sim  # noqa: F401
