# Builds the counter sketch for an Arduino Uno with Debian's arduino-core-avr and arduino-mk.
#   apt-get install gcc-avr avr-libc binutils-avr arduino-core-avr arduino-mk
#   make            -> build-uno/firmware.elf and .hex
#   make upload     -> flash an Uno on /dev/ttyACM0 (set MONITOR_PORT to change it)
ARDUINO_DIR   = /usr/share/arduino
ARDMK_DIR     = /usr/share/arduino
AVR_TOOLS_DIR = /usr
BOARD_TAG     = uno
TARGET        = firmware
MONITOR_PORT ?= /dev/ttyACM0
CXXFLAGS_STD  = -std=gnu++11 -fno-threadsafe-statics -flto -DDECIMAL_DIG=__DECIMAL_DIG__
CFLAGS_STD    = -std=gnu11 -flto
ARDUINO_LIBS  =
OBJDIR        = build-$(BOARD_TAG)

include /usr/share/arduino/Arduino.mk
