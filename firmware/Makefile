# CareWatch board firmware (ATmega128) and its simavr test harness. See README.md.
#
#   make                 firmware ELF, Intel hex (flash) and .eep (EEPROM), sizes against the budget
#   make test            everything below, then the board on simavr through the real gateway
#   make harness         build/cwboard-sim, the emulated board on a pty
#   make hang            build/carewatch-board-hang.elf: a fault-injection build whose main loop hangs
#                        at sample HANG_AT_SAMPLE of a power-up, for the watchdog test (never flash it)
#   make run             the emulated board on a pty for `carewatch gateway --serial build/board.tty`
#   make flash           program a board with avrdude (PROGRAMMER=..., PORT=...)
#
# Debian packages: gcc-avr avr-libc binutils-avr simavr libsimavr-dev libelf-dev pkg-config.

MCU := atmega128
BUILD ?= build
OUT ?= $(BUILD)/test
RADIO_ID ?= 0xB0A1

AVR_CC ?= avr-gcc
AVR_OBJCOPY ?= avr-objcopy
AVR_SIZE ?= avr-size
HOST_CC ?= cc
AVRDUDE ?= avrdude
PROGRAMMER ?= avrispmkII
PORT ?= usb
PYTHON ?= $(if $(wildcard ../.venv/bin/python),../.venv/bin/python,python3)

# Budgets with room to spare on the ATmega128 (128 KB flash, 4 KB RAM); RAM is static
# data + bss, and the rest of the 4 KB is left to the stack.
FLASH_BUDGET ?= 16384
RAM_BUDGET ?= 2048

SOURCES := src/main.c src/sampler.c src/link.c src/frame.c src/identity.c
HEADERS := $(wildcard src/*.h)
OBJECTS := $(SOURCES:src/%.c=$(BUILD)/avr/%.o)
ELF := $(BUILD)/carewatch-board.elf
HEX := $(BUILD)/carewatch-board.hex
EEP := $(BUILD)/carewatch-board.eep
HARNESS := $(BUILD)/cwboard-sim
FRAME_TEST := $(BUILD)/frame-test
HANG_AT_SAMPLE ?= 324
HANG_OBJECTS := $(SOURCES:src/%.c=$(BUILD)/avr-hang/%.o)
HANG_ELF := $(BUILD)/carewatch-board-hang.elf

AVR_CFLAGS := -mmcu=$(MCU) -std=c99 -Os -g -Wall -Wextra -Wpedantic -Werror \
	-ffunction-sections -fdata-sections -DRADIO_ID=$(RADIO_ID)UL
AVR_LDFLAGS := -mmcu=$(MCU) -Wl,--gc-sections
HOST_CFLAGS := -std=c99 -O2 -g -Wall -Wextra -Werror
SIMAVR_CFLAGS = $(shell pkg-config --cflags simavr)
SIMAVR_LIBS = $(shell pkg-config --libs simavr) -lelf

.PHONY: all size harness hang test frame-test run fuses flash clean
.DELETE_ON_ERROR:

all: $(ELF) $(HEX) $(EEP) size

$(BUILD)/avr/%.o: src/%.c $(HEADERS) Makefile
	@mkdir -p $(@D)
	$(AVR_CC) $(AVR_CFLAGS) -c $< -o $@

$(ELF): $(OBJECTS)
	$(AVR_CC) $(AVR_LDFLAGS) -o $@ $(OBJECTS)

$(BUILD)/avr-hang/%.o: src/%.c $(HEADERS) Makefile
	@mkdir -p $(@D)
	$(AVR_CC) $(AVR_CFLAGS) -DTEST_HANG_AT_SAMPLE=$(HANG_AT_SAMPLE) -c $< -o $@

$(HANG_ELF): $(HANG_OBJECTS)
	$(AVR_CC) $(AVR_LDFLAGS) -o $@ $(HANG_OBJECTS)

hang: $(HANG_ELF)

$(HEX): $(ELF)
	$(AVR_OBJCOPY) -O ihex -R .eeprom -R .fuse -R .lock -R .signature $< $@

$(EEP): $(ELF)
	$(AVR_OBJCOPY) -O ihex -j .eeprom --change-section-lma .eeprom=0 $< $@

# Flash = .text + .data (the initial values live in flash), RAM = .data + .bss + .noinit.
size: $(ELF)
	@$(AVR_SIZE) -C --mcu=$(MCU) $<
	@$(AVR_SIZE) -A $< | awk -v flash_budget=$(FLASH_BUDGET) -v ram_budget=$(RAM_BUDGET) ' \
		$$1 == ".text" || $$1 == ".data" { flash += $$2 } \
		$$1 == ".data" || $$1 == ".bss" || $$1 == ".noinit" { ram += $$2 } \
		END { printf "flash %d of 131072 bytes (budget %d), static RAM %d of 4096 bytes (budget %d)\n", \
		             flash, flash_budget, ram, ram_budget; \
		      if (flash > flash_budget || ram > ram_budget) { print "over budget"; exit 1 } }'

harness: $(HARNESS)

$(HARNESS): sim/harness.c src/frame.c src/frame.h src/board.h Makefile
	@mkdir -p $(@D)
	$(HOST_CC) $(HOST_CFLAGS) $(SIMAVR_CFLAGS) -o $@ sim/harness.c src/frame.c $(SIMAVR_LIBS)

$(FRAME_TEST): tests/frame_test.c src/frame.c src/frame.h src/board.h Makefile
	@mkdir -p $(@D)
	$(HOST_CC) $(HOST_CFLAGS) -o $@ tests/frame_test.c src/frame.c

frame-test: $(FRAME_TEST)
	$(FRAME_TEST)

# The acceptance run (tools/board_e2e.py): a simulated recording of 62 s on the emulated
# board, a 2 s CTS stall, `carewatch gateway` into SQLite, every stored frame checked.
test: all $(HARNESS) frame-test
	$(PYTHON) tools/board_e2e.py --firmware $(ELF) --harness $(HARNESS) --out $(OUT)

run: $(ELF) $(HARNESS)
	$(PYTHON) -m carewatch simulate --scenario mixed --seed 1 --duration-s 600 --out-dir $(BUILD)/run
	$(HARNESS) --firmware $(ELF) --recording $(BUILD)/run/recording.csv --pty $(BUILD)/board.tty --realtime

# The fuse bytes come from the ELF's .fuse section (FUSES in src/main.c), so they cannot disagree.
fuses: $(ELF)
	@$(AVR_OBJCOPY) -j .fuse -O binary $< $(BUILD)/fuses.bin
	@set -- $$(od -An -tx1 $(BUILD)/fuses.bin); \
	echo "$(AVRDUDE) -p m128 -c $(PROGRAMMER) -P $(PORT) -U lfuse:w:0x$$1:m -U hfuse:w:0x$$2:m -U efuse:w:0x$$3:m"

flash: $(HEX) $(EEP)
	$(AVRDUDE) -p m128 -c $(PROGRAMMER) -P $(PORT) -U flash:w:$(HEX):i -U eeprom:w:$(EEP):i

clean:
	rm -rf $(BUILD)
