"""Binary COBS/CRC serial protocol, serial bridge node to the Arduino Mega 2560 firmware, and a simulated board for hardware-in-the-loop tests."""
