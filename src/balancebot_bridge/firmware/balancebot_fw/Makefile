# arduino-mk (Debian package arduino-mk) build of the balancebot firmware for the Mega 2560.
#   make            build (build-mega-atmega2560/balancebot_fw_.hex: arduino-mk appends '_')
#   make upload     flash through the bootloader on MONITOR_PORT (default /dev/ttyACM0)
# src/balancebot_bridge/firmware/build.sh wraps this, fails on warnings in our files and prints
# the flash/RAM use.
ARDUINO_DIR ?= /usr/share/arduino
ARDMK_DIR ?= /usr/share/arduino
AVR_TOOLS_DIR ?= /usr
BOARD_TAG = mega
BOARD_SUB = atmega2560
ARDUINO_LIBS = Wire
MONITOR_PORT ?= /dev/ttyACM0
OBJDIR ?= build-$(BOARD_TAG)-$(BOARD_SUB)
# avr-gcc 5.4 + avr-libc 2.0 miss DECIMAL_DIG, which the Debian core's Print.h needs.
CXXFLAGS += -DDECIMAL_DIG=__DECIMAL_DIG__ -Wall -Wextra
CFLAGS += -Wall -Wextra
include $(ARDMK_DIR)/Arduino.mk
