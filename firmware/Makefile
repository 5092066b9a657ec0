# firmware/Makefile - `make -C firmware` builds everything into build/ (gitignored):
#
#   build/labkit_motor.hex, .elf          the sketch for the Uno + MC33926 shield (arduino-mk)
#   build/labkit_motor_l6207.hex, .elf    the same for an L6207 bridge (-DLK_DRIVER_L6207=1)
#   build/test_units                      host-compiled unit tests of src/ (parser, PI, device)
#   build/fuzz_parser                     the parser/device fuzzer (ASan + UBSan)
#   build/pi_stdin                        src/lk_pi.c driven from stdin (compared with labkit.control.controller.PID)
#   build/pos_stdin                       src/lk_pos.c driven from stdin (compared with labkit.control.position)
#   build/labkit-hil                      the simulated Arduino (simavr harness)
#
#   make -C firmware check     also runs the unit tests and the fuzzer
#   make -C firmware flash PORT=/dev/ttyACM0    uploads build/labkit_motor.hex with avrdude
#
# Incremental: each product is rebuilt only when its sources change.

ARDUINO_DIR ?= /usr/share/arduino
BUILD       := build
SKETCH      := labkit_motor
SRC_DIR     := $(SKETCH)/src
CORE_SRCS   := $(wildcard $(SRC_DIR)/*.c)
CORE_HDRS   := $(wildcard $(SRC_DIR)/*.h)
SKETCH_DEPS := $(SKETCH)/$(SKETCH).ino $(CORE_SRCS) $(CORE_HDRS) sketch.mk

CC          ?= cc
HOST_CFLAGS := -std=c99 -O2 -g -Wall -Wextra -Wpedantic -Wshadow -Werror -I$(SRC_DIR)
SAN_FLAGS   := -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
SIMAVR_CFLAGS := $(shell pkg-config --cflags simavr 2>/dev/null)
SIMAVR_LIBS   := $(shell pkg-config --libs simavr 2>/dev/null) -lelf -lm
HIL_SRCS      := hil/labkit_hil.c hil/motor.c hil/uart_bridge.c

PORT        ?= /dev/ttyACM0

.PHONY: all sketch host hil check clean flash

all: sketch host hil

sketch: $(BUILD)/labkit_motor.hex $(BUILD)/labkit_motor.elf \
        $(BUILD)/labkit_motor_l6207.hex $(BUILD)/labkit_motor_l6207.elf
host: $(BUILD)/test_units $(BUILD)/fuzz_parser $(BUILD)/pi_stdin $(BUILD)/pos_stdin
hil: $(BUILD)/labkit-hil

# ---- the sketch (Debian's arduino-mk; see sketch.mk) -----------------------
$(BUILD)/uno/$(SKETCH).elf: $(SKETCH_DEPS)
	@test -f $(ARDUINO_DIR)/Arduino.mk || { echo "arduino-mk not found in $(ARDUINO_DIR): run scripts/system-deps.sh" >&2; exit 1; }
	$(MAKE) --no-print-directory -s -C $(SKETCH) -f ../sketch.mk ARDUINO_DIR=$(ARDUINO_DIR) \
	    OBJDIR=../$(BUILD)/uno LK_DEFINES= >/dev/null
	@touch $@

$(BUILD)/l6207/$(SKETCH).elf: $(SKETCH_DEPS)
	$(MAKE) --no-print-directory -s -C $(SKETCH) -f ../sketch.mk ARDUINO_DIR=$(ARDUINO_DIR) \
	    OBJDIR=../$(BUILD)/l6207 LK_DEFINES=-DLK_DRIVER_L6207=1 >/dev/null
	@touch $@

$(BUILD)/uno/$(SKETCH).hex $(BUILD)/l6207/$(SKETCH).hex: %.hex: %.elf
	@test -f $@

$(BUILD)/labkit_motor.%: $(BUILD)/uno/$(SKETCH).%
	cp $< $@

$(BUILD)/labkit_motor_l6207.%: $(BUILD)/l6207/$(SKETCH).%
	cp $< $@

# ---- host-compiled tests ---------------------------------------------------
$(BUILD):
	mkdir -p $@

$(BUILD)/test_units: tests/test_units.c $(CORE_SRCS) $(CORE_HDRS) | $(BUILD)
	$(CC) $(HOST_CFLAGS) $(SAN_FLAGS) -o $@ tests/test_units.c $(CORE_SRCS) -lm

$(BUILD)/fuzz_parser: tests/fuzz_parser.c $(CORE_SRCS) $(CORE_HDRS) | $(BUILD)
	$(CC) $(HOST_CFLAGS) $(SAN_FLAGS) -o $@ tests/fuzz_parser.c $(CORE_SRCS) -lm

$(BUILD)/pi_stdin: tests/pi_stdin.c $(SRC_DIR)/lk_pi.c $(SRC_DIR)/lk_pi.h | $(BUILD)
	$(CC) $(HOST_CFLAGS) -o $@ tests/pi_stdin.c $(SRC_DIR)/lk_pi.c -lm

$(BUILD)/pos_stdin: tests/pos_stdin.c $(SRC_DIR)/lk_pos.c $(SRC_DIR)/lk_pos.h $(SRC_DIR)/lk_pi.c $(SRC_DIR)/lk_pi.h | $(BUILD)
	$(CC) $(HOST_CFLAGS) -o $@ tests/pos_stdin.c $(SRC_DIR)/lk_pos.c $(SRC_DIR)/lk_pi.c -lm

# ---- the simulated Arduino -------------------------------------------------
$(BUILD)/labkit-hil: $(HIL_SRCS) hil/motor.h hil/uart_bridge.h | $(BUILD)
	@pkg-config --exists simavr || { echo "simavr development files missing: run scripts/system-deps.sh" >&2; exit 1; }
	$(CC) -std=gnu99 -O2 -g -Wall -Wextra -Werror -Wno-unused-parameter $(SIMAVR_CFLAGS) \
	    -o $@ $(HIL_SRCS) $(SIMAVR_LIBS)

# ---- convenience -----------------------------------------------------------
check: host
	$(BUILD)/test_units
	$(BUILD)/fuzz_parser

flash: $(BUILD)/labkit_motor.hex
	avrdude -p atmega328p -c arduino -P $(PORT) -b 115200 -D -U flash:w:$<:i

clean:
	rm -rf $(BUILD)
