# Builds the sketch with Debian's arduino-mk; run by firmware/Makefile as
#   $(MAKE) -C labkit_motor -f ../sketch.mk OBJDIR=... LK_DEFINES=...
ARDUINO_DIR    = /usr/share/arduino
BOARD_TAG      = uno
ARDUINO_LIBS   =
ARDUINO_QUIET  = 1
LOCAL_INO_SRCS = labkit_motor.ino
LOCAL_C_SRCS   = $(wildcard src/*.c)
LOCAL_CPP_SRCS =
# Debian's avr-libc lacks the C11 float macros the core's C++ needs.
CXXFLAGS_STD   = -std=gnu++11 -DDECIMAL_DIG=17
CFLAGS_STD     = -std=gnu11
OBJDIR        ?= ../build/uno
TARGET         = labkit_motor
CPPFLAGS      += $(LK_DEFINES) -Wno-deprecated-declarations
include $(ARDUINO_DIR)/Arduino.mk
# warnings for our sources only (the core has many)
$(OBJDIR)/labkit_motor.ino.o $(OBJDIR)/src/%.c.o: CPPFLAGS += -Wall -Wextra
