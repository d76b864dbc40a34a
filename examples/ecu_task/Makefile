# The 1 ms ECU task example, built against the generated controller.
#   make                 build $(BUILD)/ecu_task with $(CC) (override: make CC=clang) and the
#                        Cortex-M4F image $(BUILD)/ecu_task_m4f.elf with arm-none-eabi-gcc
#   make host            the host build only
#   make m4f             the Cortex-M4F image only (newlib-nano + rdimon: links as a complete image
#                        for the A2L and the image check; runs under a semihosting debugger)
#   make run             build and run the host demo
#   make GEN=dir         use the C generated into another folder
# The strict flags are always applied; CFLAGS adds to them. -ffp-contract=off and no
# -ffast-math are part of the controller's contract (see clutch_gpc.h).

CC ?= cc
CFLAGS ?= -O2
GEN ?= ../../generated_c
BUILD ?= build
STRICT := -std=c99 -ffp-contract=off -Wall -Wextra -Wpedantic -Wconversion -Wdouble-promotion \
          -Wshadow -Wcast-qual -Wfloat-equal -Werror

SRC := main.c ecu_task.c actuator_stub.c $(GEN)/clutch_gpc.c $(GEN)/clutch_gpc_tables.c
HDR := ecu_task.h actuator.h $(GEN)/clutch_gpc.h $(GEN)/clutch_gpc_tables.h
EXE := $(BUILD)/ecu_task
M4F := $(BUILD)/ecu_task_m4f.elf
ARM_CC ?= arm-none-eabi-gcc
M4F_FLAGS := -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard --specs=nano.specs --specs=rdimon.specs -g

.PHONY: all host m4f run clean

all: $(EXE) $(M4F)

host: $(EXE)

m4f: $(M4F)

$(EXE): $(SRC) $(HDR)
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) $(STRICT) -I. -I$(GEN) -o $@ $(SRC)

$(M4F): $(SRC) $(HDR)
	@mkdir -p $(BUILD)
	$(ARM_CC) $(CFLAGS) $(STRICT) $(M4F_FLAGS) -I. -I$(GEN) -o $@ $(SRC)

run: $(EXE)
	$(abspath $(EXE))

clean:
	rm -rf $(BUILD)
