# firmware/Makefile: the PIC18F4431 application around the generated laws.
#
#   make -C firmware host   host library, host firmware and sanitizer fuzz driver in $(O)
#   make -C firmware pic    PIC18F4431 image with SDCC=/path/to/sdcc (PIC16 port), else skip
#   make -C firmware fuzz   run the fuzz driver (FUZZ_FRAMES frames, ASan + UBSan)
#
# Inputs: ROBOT (robot file), GEN (generated/<robot>/c with manifest.json; its parent holds
# contract.json), board.toml.

FW := $(abspath $(dir $(lastword $(MAKEFILE_LIST))))
ROOT := $(abspath $(FW)/..)
ROBOT ?= $(ROOT)/robots/paper.toml
NAME := $(basename $(notdir $(ROBOT)))
O ?= $(ROOT)/build/firmware
PYTHON ?= $(firstword $(wildcard $(ROOT)/.venv/bin/python) python3)
CC ?= cc
CLANG ?= clang
FUZZ_FRAMES ?= 1000000
FUZZ_SEED ?= 1

GEN ?= $(ROOT)/generated/$(NAME)/c
LAW_SRCS = $(wildcard $(GEN)/*.c)
LAW_LIBS :=
MANIFEST := $(GEN)/manifest.json
CONTRACT := $(GEN)/../contract.json
CFG := $(O)/gen

APP_SRCS := src/fw_app.c src/fw_proto.c src/fw_alink.c
AXIS_SRCS := src/fw_axis.c src/fw_alink.c
HOST_SRCS := $(APP_SRCS) src/fw_axis.c src/hal_host.c src/fw_host_api.c
PIC_SRCS := $(APP_SRCS) src/hal_pic18f4431.c src/fw_mul_pic18.c src/main_pic.c

WARN := -std=c99 -pedantic -Wall -Wextra -Wconversion -Wshadow -Wstrict-prototypes -Werror
INC := -I$(FW)/src -I$(CFG) -I$(GEN)
HOST_CFLAGS = $(WARN) -O2 -fPIC -DFW_HOST -DFW_PROTO_FULL=1 $(FW_LAW_DEFS) $(INC)
# the generated code is checked by its own tests; here it only has to compile
LAW_CFLAGS := -std=c99 -O2 -fPIC -I$(GEN)
SAN := -fsanitize=address,undefined -fno-sanitize-recover=all -fno-omit-frame-pointer -g -O1

.PHONY: host lib exe fuzz-bin pic fuzz fuzz-libfuzzer clean
.DELETE_ON_ERROR:

host: $(O)/libwmr_fw.so $(O)/wmr_fw_host $(O)/fuzz_link $(O)/fuzz_alink
lib: $(O)/libwmr_fw.so
exe: $(O)/wmr_fw_host
fuzz-bin: $(O)/fuzz_link

$(MANIFEST) $(CONTRACT):
	@echo "firmware: $@ missing: run 'make derive c' at the top (renders generated/$(NAME))"; exit 1

$(CFG)/fw_config.h: $(MANIFEST) $(CONTRACT) $(ROBOT) $(FW)/board.toml $(FW)/tools/gen_config.py $(wildcard $(FW)/tools/templates/*.jinja)
	$(PYTHON) $(FW)/tools/gen_config.py --robot $(ROBOT) --board $(FW)/board.toml --manifest $(MANIFEST) --out $(CFG)
$(CFG)/fw_formats.h $(CFG)/board.json: $(CFG)/fw_config.h

HOST_OBJS := $(patsubst src/%.c,$(O)/host/%.o,$(HOST_SRCS))
LAW_OBJS = $(patsubst %.c,$(O)/host/law/%.o,$(notdir $(LAW_SRCS)))
SAN_OBJS := $(patsubst src/%.c,$(O)/asan/%.o,$(HOST_SRCS))
SAN_LAW_OBJS = $(patsubst %.c,$(O)/asan/law/%.o,$(notdir $(LAW_SRCS)))
vpath %.c $(sort $(dir $(LAW_SRCS)))

$(O)/host/%.o: src/%.c $(CFG)/fw_config.h
	@mkdir -p $(@D)
	$(CC) $(HOST_CFLAGS) -MMD -MP -c $< -o $@
$(O)/host/law/%.o: %.c $(CFG)/fw_config.h
	@mkdir -p $(@D)
	$(CC) $(LAW_CFLAGS) -c $< -o $@
$(O)/asan/%.o: src/%.c $(CFG)/fw_config.h
	@mkdir -p $(@D)
	$(CC) $(HOST_CFLAGS) $(SAN) -MMD -MP -c $< -o $@
$(O)/asan/law/%.o: %.c $(CFG)/fw_config.h
	@mkdir -p $(@D)
	$(CC) $(LAW_CFLAGS) $(SAN) -c $< -o $@

$(O)/libwmr_fw.so: $(HOST_OBJS) $(LAW_OBJS)
	$(CC) -shared -o $@ $^ $(LAW_LIBS)
$(O)/wmr_fw_host: $(O)/host/main_host.o $(HOST_OBJS) $(LAW_OBJS)
	$(CC) -o $@ $^ $(LAW_LIBS)
$(O)/host/main_host.o: host/main_host.c $(CFG)/fw_config.h
	@mkdir -p $(@D)
	$(CC) $(HOST_CFLAGS) -MMD -MP -c $< -o $@
$(O)/fuzz_link: test/fuzz_link.c $(SAN_OBJS) $(SAN_LAW_OBJS)
	$(CC) $(HOST_CFLAGS) $(SAN) -o $@ $^ $(LAW_LIBS)

$(O)/fuzz_alink: test/fuzz_alink.c src/fw_alink.c src/fw_alink.h src/fw_port.h
	@mkdir -p $(@D)
	$(CC) $(WARN) -Wno-conversion -I$(FW)/src $(SAN) -o $@ test/fuzz_alink.c src/fw_alink.c

fuzz: $(O)/fuzz_link $(O)/fuzz_alink
	$(O)/fuzz_link --frames $(FUZZ_FRAMES) --seed $(FUZZ_SEED)
	$(O)/fuzz_alink --frames $(FUZZ_FRAMES) --seed $(FUZZ_SEED)

# coverage-guided variant (clang + libclang-rt-14-dev); the corpus is kept in $(O)/corpus
fuzz-libfuzzer: $(CFG)/fw_config.h
	@command -v $(CLANG) >/dev/null || { echo "firmware: fuzz-libfuzzer skipped: $(CLANG) not found (apt-get install clang libclang-rt-14-dev)"; exit 0; }
	@mkdir -p $(O)/corpus
	$(CLANG) $(HOST_CFLAGS) -Wno-error -fsanitize=fuzzer,address,undefined -g -O1 -DFUZZ_LIBFUZZER \
	    -o $(O)/fuzz_link_lf test/fuzz_link.c $(addprefix $(FW)/,$(HOST_SRCS)) $(LAW_SRCS) $(LAW_LIBS)
	$(O)/fuzz_link_lf -runs=$(or $(LF_RUNS),200000) -seed=$(FUZZ_SEED) $(O)/corpus
	@mkdir -p $(O)/corpus_alink
	$(CLANG) $(WARN) -Wno-error -I$(FW)/src -fsanitize=fuzzer,address,undefined -g -O1 -DFUZZ_LIBFUZZER \
	    -o $(O)/fuzz_alink_lf test/fuzz_alink.c src/fw_alink.c
	$(O)/fuzz_alink_lf -runs=$(or $(LF_RUNS),200000) -seed=$(FUZZ_SEED) $(O)/corpus_alink

# ---- PIC18F4431 (SDCC with the PIC16 port, see tools/pil-toolchain.sh) ----
# FW_LAWS: the motion laws linked in (lyapunov, computed_torque; odometry, torque_to_current
# and the current loop are always in). SET_MODE of a law left out is rejected (rx_bad_msg).
# The default image keeps both; ROM/RAM per configuration in README.md.
# PIC_MEASURE=1 links against a copy of the device script with the ROM raised to 128 KB:
# not a flashable image, only a map that tells by how much the code is over 16 KB.
SDCC ?=
PIC_DEVICE ?= 18f4431
FW_LAWS ?= lyapunov computed_torque
FW_LAW_DEFS = -DFW_LAW_LYAPUNOV=$(if $(filter lyapunov,$(FW_LAWS)),1,0) \
              -DFW_LAW_COMPUTED_TORQUE=$(if $(filter computed_torque,$(FW_LAWS)),1,0)
# The flags are the PIL harness's (tools/pil/harness/run.py: SDCC_FLAGS for everything, plus
# -I tools/pil -DWMR_MUL_HEADER="wmr_mul.h" for the generated laws), read from its source by
# tools/pil_flags.py, so the laws in this image are compiled as the objects that the harness
# checks bit for bit against gcc on gpsim.
PIL_SDCC_FLAGS := $(shell $(PYTHON) $(FW)/tools/pil_flags.py cflags)
PIL_LAW_FLAGS := $(shell $(PYTHON) $(FW)/tools/pil_flags.py law)
PIC_CFLAGS ?= -p$(PIC_DEVICE) $(PIL_SDCC_FLAGS) $(INC)
PIC_ROM_LIMIT ?= 16384
PIC_RAM_LIMIT ?= 768
PIC_LDFLAGS ?= -mpic16 -p$(PIC_DEVICE) --use-non-free -Wl,-m
PIC_EXTRA_OBJS ?=
PIC_LKR_DEV ?= /usr/share/gputils/lkr/$(PIC_DEVICE)_g.lkr
PIC_TAG := $(subst $(eval) ,+,$(strip $(sort $(FW_LAWS))))$(if $(filter 1,$(PIC_MEASURE)),-measure)
PIC_O = $(O)/pic$(if $(filter computed_torque+lyapunov,$(PIC_TAG)),,-$(PIC_TAG))
PIC_OBJS = $(patsubst src/%.c,$(PIC_O)/%.o,$(PIC_SRCS)) $(patsubst %.c,$(PIC_O)/law/%.o,$(notdir $(LAW_SRCS)))
comma := ,
PIC_LKR_FLAGS = $(if $(filter 1,$(PIC_MEASURE)),-Wl$(comma)-s$(comma)$(PIC_O)/$(PIC_DEVICE)_measure.lkr)

pic:
	@if [ -z "$(SDCC)" ]; then echo "firmware: pic skipped: set SDCC to an sdcc built with the PIC16 port (make pil-toolchain)"; \
	elif ! $(SDCC) -mpic16 -p$(PIC_DEVICE) --version >/dev/null 2>&1; then echo "firmware: pic skipped: $(SDCC) has no pic16 port"; \
	elif [ -z "$(PIL_SDCC_FLAGS)" ] || [ -z "$(PIL_LAW_FLAGS)" ]; then echo "firmware: pic: no flags from tools/pil_flags.py (tools/pil/harness/run.py)"; exit 1; \
	else $(MAKE) --no-print-directory $(PIC_O)/checks.ok; fi

# (no dependency files from sdcc: every header the objects may include, listed)
PIC_HDRS = $(CFG)/fw_config.h $(wildcard $(FW)/src/*.h) $(wildcard $(GEN)/*.h)
PIC_LAW_HDRS = $(CFG)/fw_config.h $(wildcard $(GEN)/*.h) $(wildcard $(ROOT)/tools/pil/*.h)
$(PIC_O)/%.o: src/%.c $(PIC_HDRS)
	@mkdir -p $(@D)
	$(SDCC) $(PIC_CFLAGS) $(FW_LAW_DEFS) -c $< -o $@
$(PIC_O)/law/%.o: %.c $(PIC_LAW_HDRS)
	@mkdir -p $(@D)
	$(SDCC) $(PIC_CFLAGS) $(PIL_LAW_FLAGS) -c $< -o $@
# main_pic.c twice: with its fallback stack (only for the analysis), then with the stack the
# analysis asks for (fw_stack.h: #pragma stack, the need rounded up to 8 B, top of bank 2).
# The first object goes next to $(PIC_O), not into it: only the image's objects are in there
# (the PIL harness relinks everything it finds under it).
PIC_STACK_ASM = $(filter-out $(PIC_O)/main_pic.asm,$(PIC_OBJS:.o=.asm)) $(PIC_O).stack/main_pic.asm
$(PIC_O).stack/main_pic.o: src/main_pic.c $(PIC_HDRS)
	@mkdir -p $(@D)
	$(SDCC) $(PIC_CFLAGS) $(FW_LAW_DEFS) -c $< -o $@
$(PIC_O)/fw_stack.h: $(PIC_O).stack/main_pic.o $(filter-out $(PIC_O)/main_pic.o,$(PIC_OBJS)) $(FW)/tools/pic_stack.py
	$(PYTHON) $(FW)/tools/pic_stack.py --sdcc $(SDCC) --device $(PIC_DEVICE) --emit-pragma $@ \
	    --stack-end 0x300 $(PIC_STACK_ASM) > $(PIC_O).stack/analysis.txt || { cat $(PIC_O).stack/analysis.txt; exit 1; }
	@head -1 $(PIC_O).stack/analysis.txt
$(PIC_O)/main_pic.o: src/main_pic.c $(PIC_O)/fw_stack.h $(PIC_HDRS)
	$(SDCC) $(PIC_CFLAGS) $(FW_LAW_DEFS) -DFW_STACK_GEN -I$(PIC_O) -c $< -o $@
$(PIC_O)/$(PIC_DEVICE)_measure.lkr: $(PIC_LKR_DEV)
	@mkdir -p $(@D)
	sed 's/^\(CODEPAGE *NAME=page *START=0x0 *END=\)0x[0-9A-Fa-f]*/\10x1FFFF/' $< > $@
$(PIC_O)/wmr_fw.hex: $(PIC_OBJS) $(if $(filter 1,$(PIC_MEASURE)),$(PIC_O)/$(PIC_DEVICE)_measure.lkr)
	$(SDCC) $(PIC_LDFLAGS) $(PIC_LKR_FLAGS) -o $@ $(PIC_OBJS) $(PIC_EXTRA_OBJS)
# after linking: software stack reserved >= worst case (main + both interrupts), no
# non-reentrant routine reachable from two of them (tools/pic_stack.py), ROM and RAM within
# the device (tools/pic_mapsize.py); each prints one line saying why when it fails
$(PIC_O)/checks.ok: $(PIC_O)/wmr_fw.hex $(FW)/tools/pic_stack.py $(FW)/tools/pic_mapsize.py
	$(PYTHON) $(FW)/tools/pic_stack.py --check --map $(PIC_O)/wmr_fw.map --sdcc $(SDCC) --device $(PIC_DEVICE) \
	    $(PIC_OBJS:.o=.asm)
	$(PYTHON) $(FW)/tools/pic_mapsize.py $(PIC_O)/wmr_fw.map --rom-limit $(PIC_ROM_LIMIT) --ram-limit $(PIC_RAM_LIMIT)
	@touch $@

clean:
	rm -rf $(O)

-include $(wildcard $(O)/host/*.d $(O)/asan/*.d)
