"""Real-robot link: serial protocol, bridge node, firmware, simulated board.

COBS/CRC-16 frames to the Arduino Mega 2560; a simulated board for hardware-in-the-loop tests.
"""
