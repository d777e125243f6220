# Firmware of the generated controller (issues 4, 9): host closed loop,
# sanitizers/valgrind, symbol checks, Cortex-M4F build and QEMU run, for the
# firmware that `wipcas codegen --config $(SCENARIO) --out $(BUILD)/fw` writes.
# Run from the repo root as `make -C embedded all` (the paper scenario) or
# `make -C embedded all SCENARIO=vehicles/heavy_short_tuned.toml TAU_MAX=10`.
# Installs nothing; needs gcc, arm-none-eabi-gcc + newlib, qemu-system-arm
# (valgrind optional) and the venv.
#
#   make -C embedded all     host + arm + qemu; ends with "embedded: all checks passed"
#   make -C embedded host    host closed loops (float, double) vs wipcas.sim.discrete.simulate_discrete,
#                            firmware test under ASan/UBSan and valgrind, nm checks
#   make -C embedded arm     Cortex-M4F objects: nm/objdump checks, arm-none-eabi-size
#   make -C embedded qemu    firmware test ELFs (float, double) under QEMU -icount shift=0;
#                            check_instr.py: every instruction count > 0, float wip_step <= 20,000
#   make -C embedded hil     implementation = "qemu" (lock-step with the host plant) vs the host firmware
#   make -C embedded sensors wip_step_sensors (issue 16): host plain + ASan/UBSan, QEMU + instruction count
#   make -C embedded sensors-ekf  the same with the EKF (kind = "ekf") as the estimator
#   make -C embedded clean
ROOT     := $(abspath ..)
PY       ?= $(ROOT)/.venv/bin/python
SCENARIO ?= $(ROOT)/scenarios/paper.toml
TAU_MAX  ?= 50
BUILD    := build
GEN      := $(BUILD)/gen
# the output of `wipcas codegen` for SCENARIO: generated steps, wip_firmware.c/.h, wip_config_<name>
FW       := $(BUILD)/fw
FW_STAMP := $(FW)/manifest.json
QEMU_DIR := qemu

CC       ?= gcc
ARM_PREFIX ?= arm-none-eabi-
ARMCC    := $(ARM_PREFIX)gcc
ARMNM    := $(ARM_PREFIX)nm
ARMSIZE  := $(ARM_PREFIX)size
ARMDUMP  := $(ARM_PREFIX)objdump
VALGRIND ?= valgrind

WARN     := -std=c99 -Wall -Wextra -Werror -pedantic -Wdouble-promotion -Wfloat-conversion
GENFLAGS := -fno-tree-loop-distribute-patterns
INC      := -I$(FW) -Ihost -I$(QEMU_DIR) -I$(GEN)
HOSTFLAGS:= $(WARN) -O2 -g
SANFLAGS := -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer
ARCH     := -mcpu=cortex-m4 -mthumb -mfloat-abi=hard -mfpu=fpv4-sp-d16
ARMOPT   ?= -O2
ARMFLAGS := $(WARN) $(ARCH) $(ARMOPT) -g -ffunction-sections -fdata-sections
LDFLAGS  := $(ARCH) -nostartfiles -T $(QEMU_DIR)/mps2_an386.ld --specs=nano.specs -Wl,--gc-sections
LDLIBS   := -lm

# precision suffixes: f32 = float (WIP_SINGLE=1), f64 = double (WIP_SINGLE=0)
sfx_f32  :=_f32
sfx_f64  :=
single_f32 := 1
single_f64 := 0

GEN_H    := $(GEN)/wip_scenario.h $(GEN)/wip_qemu_ref.h $(GEN)/wip_scenario_config.c
PY_SRC   := $(wildcard $(ROOT)/wipcas/*.py $(ROOT)/wipcas/cgen/*.py $(ROOT)/wipcas/cgen/c/*) \
            $(wildcard $(ROOT)/generated/*.casadi)
FW_DEPS  := $(FW_STAMP) $(GEN_H) $(wildcard host/*.h $(QEMU_DIR)/*.h)

.PHONY: all gen host arm qemu hil sensors sensors-ekf size clean
all: host arm qemu hil sensors sensors-ekf
	@echo "embedded: all checks passed"

gen: $(FW_STAMP) $(GEN_H)
$(FW_STAMP): $(SCENARIO) $(PY_SRC)
	$(PY) -m wipcas codegen --config $(SCENARIO) --out $(FW) --tau-max $(TAU_MAX)
FW_SRCS  := wip_controller_step wip_controller_step_f32 wip_plant_step wip_plant_step_f32 \
            wip_reference wip_reference_f32 wip_firmware
$(foreach f,$(FW_SRCS),$(FW)/$(f).c): $(FW_STAMP) ;
$(GEN_H) &: gen_ref.py c_arrays.py $(SCENARIO) $(PY_SRC) $(FW_STAMP)
	@mkdir -p $(GEN)
	$(PY) gen_ref.py $(SCENARIO) $(GEN) --tau-max $(TAU_MAX)

# ---------------------------------------------------------------- host objects
# $(BUILD)/host/<variant>/<name>.o, variant in f32 f64 san_f32 san_f64
define host_variant
$(BUILD)/host/$(1)/%.o: $(FW)/%.c $(FW_DEPS)
	@mkdir -p $$(@D)
	$$(CC) $$(HOSTFLAGS) $(3) $$(GENFLAGS) -DWIP_SINGLE=$(single_$(2)) $$(INC) -c $$< -o $$@
$(BUILD)/host/$(1)/wip_scenario_config.o: $(GEN)/wip_scenario_config.c $(FW_DEPS)
	@mkdir -p $$(@D)
	$$(CC) $$(HOSTFLAGS) $(3) -DWIP_SINGLE=$(single_$(2)) $$(INC) -c $$< -o $$@
$(BUILD)/host/$(1)/%.o: host/%.c $(FW_DEPS)
	@mkdir -p $$(@D)
	$$(CC) $$(HOSTFLAGS) $(3) -DWIP_SINGLE=$(single_$(2)) $$(INC) -c $$< -o $$@
$(BUILD)/host/$(1)/%.o: $(QEMU_DIR)/%.c $(FW_DEPS)
	@mkdir -p $$(@D)
	$$(CC) $$(HOSTFLAGS) $(3) -DWIP_SINGLE=$(single_$(2)) $$(INC) -c $$< -o $$@
$(BUILD)/host/$(1)/wip_sim: $(addprefix $(BUILD)/host/$(1)/,wip_sim.o wip_firmware.o wip_scenario_config.o plant_double.o \
        wip_controller_step$(sfx_$(2)).o wip_reference$(sfx_$(2)).o wip_plant_step.o)
	$$(CC) $(3) $$^ -lm -o $$@
$(BUILD)/host/$(1)/wip_fwtest: $(addprefix $(BUILD)/host/$(1)/,wip_main.o qemu_reference.o semihost_host.o \
        wip_firmware.o wip_scenario_config.o plant_double.o wip_controller_step$(sfx_$(2)).o \
        wip_reference$(sfx_$(2)).o wip_plant_step.o)
	$$(CC) $(3) $$^ -lm -o $$@
endef
$(eval $(call host_variant,f32,f32,))
$(eval $(call host_variant,f64,f64,))
$(eval $(call host_variant,san_f32,f32,$(SANFLAGS)))
$(eval $(call host_variant,san_f64,f64,$(SANFLAGS)))

HOST_BINS := $(foreach v,f32 f64 san_f32 san_f64,$(BUILD)/host/$(v)/wip_sim $(BUILD)/host/$(v)/wip_fwtest)

host: $(HOST_BINS) $(BUILD)/host/f32/wip_plant_step_f32.o
	@echo "== nm -u: generated objects may only need libm"
	$(PY) check_objects.py --nm nm $(BUILD)/host/f32/wip_controller_step_f32.o \
	    $(BUILD)/host/f32/wip_plant_step_f32.o $(BUILD)/host/f32/wip_reference_f32.o
	$(PY) check_objects.py --nm nm --double $(BUILD)/host/f64/wip_controller_step.o \
	    $(BUILD)/host/f64/wip_plant_step.o $(BUILD)/host/f64/wip_reference.o
	$(PY) check_objects.py --nm nm --allow wip_controller_step_f32 wip_controller_init_f32 \
	    -- $(BUILD)/host/f32/wip_firmware.o
	@echo "== host closed loops (the scenario's t_end at 1/dt) vs wipcas.sim.discrete.simulate_discrete"
	cd $(BUILD)/host/f64 && ./wip_sim -o wip_sim.csv
	cd $(BUILD)/host/f32 && ./wip_sim -o wip_sim.csv
	cd $(BUILD)/host/san_f64 && ./wip_sim -o wip_sim.csv
	cd $(BUILD)/host/san_f32 && ./wip_sim -o wip_sim.csv
	$(PY) compare_host.py $(SCENARIO) $(BUILD)/host/f64/wip_sim.csv $(BUILD)/host/f32/wip_sim.csv --tau-max $(TAU_MAX)
	@echo "== firmware test on the host, plain and under ASan/UBSan"
	$(BUILD)/host/f64/wip_fwtest
	$(BUILD)/host/f32/wip_fwtest
	$(BUILD)/host/san_f64/wip_fwtest
	$(BUILD)/host/san_f32/wip_fwtest
	@if command -v $(VALGRIND) >/dev/null 2>&1; then \
	    echo "== valgrind"; \
	    for v in f32 f64; do \
	        $(VALGRIND) -q --error-exitcode=9 --leak-check=full $(BUILD)/host/$$v/wip_fwtest >/dev/null || exit 1; \
	        $(VALGRIND) -q --error-exitcode=9 --leak-check=full $(BUILD)/host/$$v/wip_sim -t 1 -o /dev/null >/dev/null || exit 1; \
	    done; echo "valgrind: clean (float, double)"; \
	else echo "valgrind not installed: skipped"; fi

# ---------------------------------------------------------------- arm
define arm_variant
$(BUILD)/arm/$(1)/%.o: $(FW)/%.c $(FW_DEPS)
	@mkdir -p $$(@D)
	$$(ARMCC) $$(ARMFLAGS) $$(GENFLAGS) -DWIP_SINGLE=$(single_$(1)) $$(INC) -c $$< -o $$@
$(BUILD)/arm/$(1)/wip_scenario_config.o: $(GEN)/wip_scenario_config.c $(FW_DEPS)
	@mkdir -p $$(@D)
	$$(ARMCC) $$(ARMFLAGS) -DWIP_SINGLE=$(single_$(1)) $$(INC) -c $$< -o $$@
$(BUILD)/arm/$(1)/%.o: host/%.c $(FW_DEPS)
	@mkdir -p $$(@D)
	$$(ARMCC) $$(ARMFLAGS) -DWIP_SINGLE=$(single_$(1)) $$(INC) -c $$< -o $$@
$(BUILD)/arm/$(1)/%.o: $(QEMU_DIR)/%.c $(FW_DEPS)
	@mkdir -p $$(@D)
	$$(ARMCC) $$(ARMFLAGS) -fno-tree-loop-distribute-patterns -DWIP_SINGLE=$(single_$(1)) $$(INC) -c $$< -o $$@
$(BUILD)/arm/$(1)/wip_fw.elf: $(addprefix $(BUILD)/arm/$(1)/,startup.o semihost.o icount.o wip_main.o \
        qemu_reference.o wip_firmware.o wip_scenario_config.o plant_double.o wip_controller_step$(sfx_$(1)).o \
        wip_reference$(sfx_$(1)).o wip_plant_step.o) $(QEMU_DIR)/mps2_an386.ld
	$$(ARMCC) $$(LDFLAGS) -Wl,-Map=$$(@D)/wip_fw.map $$(filter %.o,$$^) $$(LDLIBS) -o $$@
endef
$(eval $(call arm_variant,f32))
$(eval $(call arm_variant,f64))

ARM_OBJ_F32 := $(addprefix $(BUILD)/arm/f32/,wip_controller_step_f32.o wip_plant_step_f32.o wip_firmware.o)
ARM_OBJ_F64 := $(addprefix $(BUILD)/arm/f64/,wip_controller_step.o wip_plant_step.o wip_firmware.o)

arm: $(ARM_OBJ_F32) $(ARM_OBJ_F64) $(BUILD)/arm/f32/wip_reference_f32.o
	$(PY) check_objects.py --nm $(ARMNM) --objdump $(ARMDUMP) $(BUILD)/arm/f32/wip_controller_step_f32.o \
	    $(BUILD)/arm/f32/wip_plant_step_f32.o $(BUILD)/arm/f32/wip_reference_f32.o
	$(PY) check_objects.py --nm $(ARMNM) --objdump $(ARMDUMP) \
	    --allow wip_controller_step_f32 wip_controller_init_f32 -- $(BUILD)/arm/f32/wip_firmware.o
	$(PY) check_objects.py --nm $(ARMNM) --double --allow wip_controller_step wip_controller_init -- $(ARM_OBJ_F64)
	$(PY) arm_size.py --size $(ARMSIZE) $(ARM_OBJ_F32) --double $(ARM_OBJ_F64)

# Instruction budgets checked on the QEMU output (check_instr.py NAME:PRECISION:MAX; every
# INSTR line is also checked to be a plausible count > 0): 20,000 instructions per step at
# 1 kHz for the float build (issue 16).  The double build (soft-float) has no budget.
INSTR_BUDGET ?= 20000
QEMU_BUDGETS_f32 ?= wip_step:float:$(INSTR_BUDGET)
QEMU_BUDGETS_f64 ?=
# instructions per SysTick tick under -icount shift=0 on mps2-an386 (1 ns each, 25 MHz SysTick)
QEMU_IPT := 40
# run_qemu.sh's output into $(BUILD)/arm/<v>/qemu.log, shown, then checked
define qemu_run
	@echo "== $(BUILD)/arm/$(1)/wip_fw.elf ($(2)) under QEMU mps2-an386, -icount shift=0"
	@sh $(QEMU_DIR)/run_qemu.sh -i -t $(3) $(BUILD)/arm/$(1)/wip_fw.elf > $(BUILD)/arm/$(1)/qemu.log 2>&1; \
	    rc=$$?; cat $(BUILD)/arm/$(1)/qemu.log; \
	    if [ $$rc -ne 0 ]; then echo "run_qemu.sh: exit $$rc" >&2; exit $$rc; fi
	$(PY) check_instr.py $(BUILD)/arm/$(1)/qemu.log --ipt $(QEMU_IPT) $(foreach b,$(QEMU_BUDGETS_$(1)),--budget $(b))
endef

qemu: $(BUILD)/arm/f32/wip_fw.elf $(BUILD)/arm/f64/wip_fw.elf
	$(call qemu_run,f32,float,120)
	$(call qemu_run,f64,double soft-float,300)

# ---------------------------------------------------------------- sensors (issue 16)
# wip_step_sensors: the scenario's vehicle with the sensor suite of gen_sensors.py, its
# firmware (`wipcas codegen` of it) and 300 recorded samples of the Python model's sensor
# loop; qemu/wip_sensors_main.c on the host (plain, ASan/UBSan; float, double) and on QEMU
# (float, with the instruction count of wip_step_sensors, budget INSTR_BUDGET)
SENS      := $(BUILD)/sens
# the estimator of gen_sensors.py (complementary | ekf); `sensors-ekf` runs all of this
# again with the EKF into $(BUILD)/sens_ekf
SENS_EST  := complementary
SENS_REF  := $(SENS)/wip_sensors_ref.h
SENS_INC  := -I$(SENS)/fw -I$(SENS) -I$(QEMU_DIR) -Ihost
SENS_GEN  := $(SENS)/wip_sensors_config.c $(addprefix $(SENS)/fw/,wip_firmware.c wip_controller_step.c \
             wip_controller_step_f32.c wip_estimator.c wip_estimator_f32.c wip_motor.c wip_motor_f32.c)
SENS_GEN_F32 := $(SENS)/wip_sensors_config.c $(addprefix $(SENS)/fw/,wip_firmware.c \
             wip_controller_step_f32.c wip_estimator_f32.c wip_motor_f32.c)
$(SENS_REF) &: gen_sensors.py c_arrays.py $(SCENARIO) $(PY_SRC)
	$(PY) gen_sensors.py $(SCENARIO) $(SENS) --tau-max $(TAU_MAX) --estimator $(SENS_EST)
define sens_host
$(SENS)/host_$(1): $(SENS_REF) $(QEMU_DIR)/wip_sensors_main.c host/semihost_host.c
	$$(CC) $$(HOSTFLAGS) $(3) $$(GENFLAGS) -DWIP_SINGLE=$(2) $$(SENS_INC) $(QEMU_DIR)/wip_sensors_main.c \
	    host/semihost_host.c $$(SENS_GEN) -lm -o $$@
endef
$(eval $(call sens_host,f32,1,))
$(eval $(call sens_host,f64,0,))
$(eval $(call sens_host,san_f32,1,$(SANFLAGS)))
$(eval $(call sens_host,san_f64,0,$(SANFLAGS)))
$(SENS)/wip_sensors.elf: $(SENS_REF) $(QEMU_DIR)/wip_sensors_main.c $(QEMU_DIR)/mps2_an386.ld
	$(ARMCC) $(ARMFLAGS) $(GENFLAGS) -DWIP_SINGLE=1 $(SENS_INC) $(QEMU_DIR)/wip_sensors_main.c \
	    $(QEMU_DIR)/startup.c $(QEMU_DIR)/semihost.c $(QEMU_DIR)/icount.c $(SENS_GEN_F32) \
	    $(LDFLAGS) $(LDLIBS) -o $@

sensors: $(foreach v,f32 f64 san_f32 san_f64,$(SENS)/host_$(v)) $(SENS)/wip_sensors.elf
	@echo "== wip_step_sensors on the host, plain and under ASan/UBSan"
	for v in f32 f64 san_f32 san_f64; do $(SENS)/host_$$v || exit 1; done
	@echo "== $(SENS)/wip_sensors.elf (float) under QEMU mps2-an386, -icount shift=0"
	@sh $(QEMU_DIR)/run_qemu.sh -i -t 120 $(SENS)/wip_sensors.elf > $(SENS)/qemu.log 2>&1; \
	    rc=$$?; cat $(SENS)/qemu.log; \
	    if [ $$rc -ne 0 ]; then echo "run_qemu.sh: exit $$rc" >&2; exit $$rc; fi
	$(PY) check_instr.py $(SENS)/qemu.log --ipt $(QEMU_IPT) --budget wip_step_sensors:float:$(INSTR_BUDGET)
sensors-ekf:
	$(MAKE) sensors SENS=$(BUILD)/sens_ekf SENS_EST=ekf
# implementation = "qemu": the float32 firmware under QEMU in lock-step with the host plant
# (wipcas.cgen.hil builds its own ELF in the compile cache), against the host firmware
HIL_T_END ?= 0.5
hil:
	@echo "== hardware-in-the-loop rehearsal: implementation = \"qemu\", $(HIL_T_END) s"
	$(PY) hil_check.py $(SCENARIO) --tau-max $(TAU_MAX) --t-end $(HIL_T_END) --budget $(INSTR_BUDGET)

size: arm

clean:
	rm -rf $(BUILD)
