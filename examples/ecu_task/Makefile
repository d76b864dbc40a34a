# The 1 ms ECU task example, built against the generated controller and the generated CAN C.
#   make                 build $(BUILD)/ecu_task with $(CC) (override: make CC=clang) and the
#                        Cortex-M4F image $(BUILD)/ecu_task_m4f.elf with arm-none-eabi-gcc
#   make host            the host build only
#   make m4f             the Cortex-M4F image only (newlib-nano + rdimon: links as a complete image
#                        for the A2L and the image check; runs under a semihosting debugger)
#   make run             build and run the host demo
#   make check           run the host demo with --trace and compare it with its Python twin
#                        (twin.py) bit for bit: every tick's y, u, applied voltage, status and delay
#   make log             run the host demo with --log $(BUILD)/ecu_log.csv and check the log with
#                        codegen verify --log (the twin and the generated C, bit for bit)
#   make GEN=dir         use the controller C generated into another folder
#   make CAN=dir         use the CAN C generated into another folder (codegen can-c --out dir)
# The strict flags are always applied; CFLAGS adds to them. -ffp-contract=off and no
# -ffast-math are part of the controller's contract (see clutch_gpc.h).

CC ?= cc
CFLAGS ?= -O2
GEN ?= ../../generated_c
CAN ?= can
BUILD ?= build
PYTHON ?= python3
STRICT := -std=c99 -ffp-contract=off -Wall -Wextra -Wpedantic -Wconversion -Wdouble-promotion \
          -Wshadow -Wcast-qual -Wfloat-equal -Werror
# The one relaxation, for the cantools-generated file only: its unsigned encoders pass a float to
# its helper cantools_unsigned_from_double(double), which clang's -Wdouble-promotion reports (gcc's
# does not). The promotion is exact (every float is a double) and is what the twin models.
CAN_RELAX := -Wno-double-promotion

SRC := main.c ecu_task.c $(GEN)/clutch_gpc.c $(GEN)/clutch_gpc_tables.c
HDR := ecu_task.h $(GEN)/clutch_gpc.h $(GEN)/clutch_gpc_tables.h $(CAN)/dq250_can.h
CAN_SRC := $(CAN)/dq250_can.c
EXE := $(BUILD)/ecu_task
M4F := $(BUILD)/ecu_task_m4f.elf
ARM_CC ?= arm-none-eabi-gcc
M4F_FLAGS := -mcpu=cortex-m4 -mthumb -mfpu=fpv4-sp-d16 -mfloat-abi=hard --specs=nano.specs --specs=rdimon.specs -g

.PHONY: all host m4f run check log clean

all: $(EXE) $(M4F)

host: $(EXE)

m4f: $(M4F)

$(BUILD)/dq250_can.o: $(CAN_SRC) $(CAN)/dq250_can.h
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) $(STRICT) $(CAN_RELAX) -I$(CAN) -c -o $@ $(CAN_SRC)

$(BUILD)/dq250_can_m4f.o: $(CAN_SRC) $(CAN)/dq250_can.h
	@mkdir -p $(BUILD)
	$(ARM_CC) $(CFLAGS) $(STRICT) $(CAN_RELAX) $(M4F_FLAGS) -I$(CAN) -c -o $@ $(CAN_SRC)

$(EXE): $(SRC) $(HDR) $(BUILD)/dq250_can.o
	$(CC) $(CFLAGS) $(STRICT) -I. -I$(GEN) -I$(CAN) -o $@ $(SRC) $(BUILD)/dq250_can.o

$(M4F): $(SRC) $(HDR) $(BUILD)/dq250_can_m4f.o
	$(ARM_CC) $(CFLAGS) $(STRICT) $(M4F_FLAGS) -I. -I$(GEN) -I$(CAN) -o $@ $(SRC) $(BUILD)/dq250_can_m4f.o

run: $(EXE)
	$(abspath $(EXE))

check: $(EXE)
	$(PYTHON) twin.py --exe $(abspath $(EXE))

log: $(EXE)
	$(abspath $(EXE)) --log $(abspath $(BUILD))/ecu_log.csv
	cd ../.. && codegen verify --c-dir $(abspath $(GEN)) --log $(abspath $(BUILD))/ecu_log.csv \
	    --out $(abspath $(BUILD))/log_check --log-c

clean:
	rm -rf $(BUILD)
