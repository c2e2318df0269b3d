# Build the FDI node (frames, node, authentication, the generated FDI) with a
# key file named at build time, into a directory outside the repository:
#
#   make -C firmware KEY=/path/to/key.hex [BUILD=/tmp/tvcfdi-firmware] [tty | m7 | all]
#
# KEY: 16..64 bytes as hex text (python3 -m sim_harness.verify.transports.auth new PATH);
# it becomes $(BUILD)/tvcfdi_key.h (-DTVCFDI_KEY_HEADER), never a repository file.
# tty: the host tty program (firmware/host); m7: the Cortex-M7 ELF for QEMU
# mps2-an500 (firmware/m7). The same flags as sim_harness.verify.transports.node_build.
ROOT := $(abspath $(dir $(lastword $(MAKEFILE_LIST)))..)
BUILD ?= /tmp/tvcfdi-firmware
FRAMES := $(ROOT)/generated/fly_safe_frames
FDI := $(ROOT)/generated/fly_safe
PYTHON ?= python3
ifeq ($(strip $(KEY)),)
$(error KEY=path/to/key-file is required (make one: python3 -m sim_harness.verify.transports.auth new PATH))
endif
ifneq ($(filter $(ROOT) $(ROOT)/%,$(abspath $(BUILD))),)
$(error BUILD=$(BUILD) is inside the repository; the key header must stay outside it)
endif

SRCS := $(FRAMES)/tvcfdi_frames.c $(FRAMES)/tvcfdi_node.c $(FRAMES)/tvcfdi_auth.c \
        $(FDI)/fdi_fly_safe.c $(FDI)/fdi_fly_safe_update.c
STRICT := -std=c99 -Wall -Wextra -Werror -pedantic -ffp-contract=off
KEYDEF := -DTVCFDI_KEY_HEADER=\"tvcfdi_key.h\" -I$(BUILD) -I$(FRAMES) -I$(FDI)
M7FLAGS := -O2 -g -mcpu=cortex-m7 -mfpu=fpv5-d16 -mfloat-abi=hard -mthumb -ffunction-sections -fdata-sections
M7LINK := -nostartfiles --specs=nano.specs -Wl,--gc-sections -T $(ROOT)/firmware/m7/link.ld

.PHONY: all tty m7
all: tty m7
tty: $(BUILD)/tty_node
m7: $(BUILD)/tvcfdi_m7.elf

$(BUILD)/tvcfdi_key.h: $(KEY)
	mkdir -p -m 700 $(BUILD)
	cd $(ROOT) && $(PYTHON) -m sim_harness.verify.transports.auth header $(abspath $(KEY)) $@

$(BUILD)/tty_node: $(BUILD)/tvcfdi_key.h $(SRCS) $(ROOT)/firmware/host/tty_node.c
	gcc $(STRICT) -O2 $(KEYDEF) -o $@ $(SRCS) $(ROOT)/firmware/host/tty_node.c -lm

$(BUILD)/tvcfdi_m7.elf: $(BUILD)/tvcfdi_key.h $(SRCS) $(wildcard $(ROOT)/firmware/m7/*.[ch])
	arm-none-eabi-gcc $(STRICT) $(M7FLAGS) $(KEYDEF) -I$(ROOT)/firmware/m7 $(M7LINK) -o $@ \
	    $(SRCS) $(ROOT)/firmware/m7/startup.c $(ROOT)/firmware/m7/uart.c $(ROOT)/firmware/m7/main.c -lm
