# Embedded groundwork: single-precision CasADi C on the host and on a
# Cortex-M4F (QEMU mps2-an386).  Run from the repo root as `make -C embedded toy`.
#
#   make -C embedded gen      generate toy C (float + double) and reference header
#   make -C embedded host     host objects (float + double) + nm -u check
#   make -C embedded arm      Cortex-M4F objects + nm/objdump checks
#   make -C embedded toy      build toy firmware, print sizes, run under QEMU
#                             (-icount shift=0): "N passed, 0 failed", instructions/call
#   make -C embedded clean
ROOT     := $(abspath ..)
PY       ?= $(ROOT)/.venv/bin/python
BUILD    := build
GEN      := $(BUILD)/gen
QEMU_DIR := qemu

CC       ?= gcc
ARM_PREFIX ?= arm-none-eabi-
ARMCC    := $(ARM_PREFIX)gcc
ARMNM    := $(ARM_PREFIX)nm
ARMSIZE  := $(ARM_PREFIX)size
ARMDUMP  := $(ARM_PREFIX)objdump

WARN     := -std=c99 -Wall -Wextra -Werror -pedantic -Wdouble-promotion -Wfloat-conversion
# Generated CasADi code: its entry points take iw/w/mem whether they use them or not.
# -fno-tree-loop-distribute-patterns: otherwise GCC turns casadi_clear/copy loops
# into memset/memcpy calls and the object needs libc, not just libm.
GENFLAGS := -Wno-unused-parameter -fno-tree-loop-distribute-patterns
HOSTFLAGS:= $(WARN) -O2 -fPIC
ARCH     := -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16
ARMFLAGS := $(WARN) $(ARCH) -O2 -g -ffunction-sections -fdata-sections
LDFLAGS  := $(ARCH) -nostartfiles -T $(QEMU_DIR)/mps2_an386.ld --specs=nano.specs \
            -Wl,--gc-sections -Wl,-Map=$(BUILD)/arm/toy.map
# nano.specs without nosys.specs: any stdio/malloc/syscall reference fails to link
LDLIBS   := -lm

GEN_SRC  := $(GEN)/toy_gen.c $(GEN)/toy_gen.h $(GEN)/toy_gen_dp.c $(GEN)/toy_gen_dp.h $(GEN)/toy_ref.h
FW_SRC   := startup.c semihost.c icount.c toy_main.c
FW_OBJ   := $(addprefix $(BUILD)/arm/,$(FW_SRC:.c=.o)) $(BUILD)/arm/toy_gen.o

.PHONY: all gen host arm toy size clean
all: toy

gen: $(GEN_SRC)
$(GEN_SRC) &: gen_toy.py $(ROOT)/derive/c_precision.py
	@mkdir -p $(GEN)
	$(PY) gen_toy.py $(GEN)

# ---- host ----------------------------------------------------------------
$(BUILD)/host/%.o: $(GEN)/%.c $(GEN_SRC)
	@mkdir -p $(@D)
	$(CC) $(HOSTFLAGS) $(GENFLAGS) -c $< -o $@

host: $(BUILD)/host/toy_gen.o $(BUILD)/host/toy_gen_dp.o
	$(PY) check_objects.py --nm nm $(BUILD)/host/toy_gen.o
	@echo "double reference object: nm -u $(BUILD)/host/toy_gen_dp.o:" `nm -u $(BUILD)/host/toy_gen_dp.o | awk '{print $$NF}'`

# ---- arm -----------------------------------------------------------------
$(BUILD)/arm/toy_gen.o: $(GEN)/toy_gen.c $(GEN_SRC)
	@mkdir -p $(@D)
	$(ARMCC) $(ARMFLAGS) $(GENFLAGS) -c $< -o $@

$(BUILD)/arm/%.o: $(QEMU_DIR)/%.c $(wildcard $(QEMU_DIR)/*.h) $(GEN_SRC)
	@mkdir -p $(@D)
	$(ARMCC) $(ARMFLAGS) -fno-tree-loop-distribute-patterns -I$(QEMU_DIR) -I$(GEN) -c $< -o $@

arm: $(BUILD)/arm/toy_gen.o
	$(PY) check_objects.py --nm $(ARMNM) --objdump $(ARMDUMP) $(BUILD)/arm/toy_gen.o

$(BUILD)/arm/toy.elf: $(FW_OBJ) $(QEMU_DIR)/mps2_an386.ld
	$(ARMCC) $(LDFLAGS) $(FW_OBJ) $(LDLIBS) -o $@
	@if $(ARMNM) $@ | grep -q ' __aeabi_d'; then \
	    echo "FAIL: $@ links double soft-float helpers:"; $(ARMNM) $@ | grep ' __aeabi_d'; exit 1; fi

size: $(BUILD)/arm/toy.elf
	$(ARMSIZE) $(BUILD)/arm/toy_gen.o $(BUILD)/arm/toy.elf

toy: host arm $(BUILD)/arm/toy.elf size
	@echo "== running $(BUILD)/arm/toy.elf under QEMU mps2-an386 (-icount shift=0)"
	sh $(QEMU_DIR)/run_qemu.sh -i -t 120 $(BUILD)/arm/toy.elf

clean:
	rm -rf $(BUILD)
