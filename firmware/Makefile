# firmware/Makefile: the motion and axis controllers around the generated laws.
#
#   make -C firmware host   host library, host firmware and sanitizer fuzz driver in $(O)
#   make -C firmware pic    the PIC images with SDCC=/path/to/sdcc (PIC16 port), else skip;
#                           exits non-zero when an image does not fit its part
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

.PHONY: host lib exe fuzz-bin pic pic-image fuzz fuzz-libfuzzer clean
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

$(O)/libwmr_fw.so: $(HOST_OBJS) $(O)/host/wmr_fw_new.o $(LAW_OBJS)
	$(CC) -shared -o $@ $^ $(LAW_LIBS)
$(O)/host/wmr_fw_new.o: host/wmr_fw_new.c $(CFG)/fw_config.h
	@mkdir -p $(@D)
	$(CC) $(HOST_CFLAGS) -MMD -MP -c $< -o $@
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

# ---- PIC images (SDCC with the PIC16 port, see tools/pil-toolchain.sh) ----
# motion    the motion controller on the PIC18F26K22 (PC link, odometry, laws, axis master)
# axis      the axis controller on the PIC18F4431 (one image for both wheels)
# axis4520  the same axis application on the PIC18F4520, the part gpsim models (stand-in)
# Each image links the generated laws it calls (the law's assembly stripped to the sections
# reachable from them, tools/pil/harness/asmstrip.py), then must pass tools/pic_stack.py
# --check (stack reserved >= worst case of main + both interrupts; no non-reentrant routine
# shared) and tools/pic_mapsize.py with ROM <= 75 % and RAM (incl. the stack) <= 85 % of
# the part; `make pic` exits non-zero when any image fails.
# FW_LAWS: the motion laws linked into the motion image (lyapunov, computed_torque; the
# odometry and torque_to_current are always in). SET_MODE of a law left out is rejected.
SDCC ?=
FW_LAWS ?= lyapunov computed_torque
FW_LAW_DEFS = -DFW_LAW_LYAPUNOV=$(if $(filter lyapunov,$(FW_LAWS)),1,0) \
              -DFW_LAW_COMPUTED_TORQUE=$(if $(filter computed_torque,$(FW_LAWS)),1,0)
# The flags are the PIL harness's (tools/pil/harness/run.py: SDCC_FLAGS for everything, plus
# -I tools/pil -DWMR_MUL_HEADER="wmr_mul.h" for the generated laws), read from its source by
# tools/pil_flags.py, so the laws in these images are compiled as the objects that the
# harness checks bit for bit against gcc on gpsim.
PIL_SDCC_FLAGS := $(shell $(PYTHON) $(FW)/tools/pil_flags.py cflags)
PIL_LAW_FLAGS := $(shell $(PYTHON) $(FW)/tools/pil_flags.py law)
PIC_IMAGES ?= motion axis axis4520

IMG_motion_DEVICE := 18f26k22
IMG_motion_SRCS := src/fw_app.c src/fw_proto.c src/fw_alink.c src/hal_pic18f26k22.c src/fw_mul_pic18.c
IMG_motion_MAIN := main_motion_pic
IMG_motion_LAWS = wmr_odometry wmr_torque_to_current $(addprefix wmr_,$(FW_LAWS))
IMG_motion_ROM := 65536
IMG_motion_RAM := 3896
IMG_motion_STACK_END := 0x400
IMG_axis_DEVICE := 18f4431
IMG_axis_SRCS := src/fw_axis.c src/fw_alink.c src/hal_axis_pic18f4431.c src/fw_mul_pic18.c
IMG_axis_MAIN := main_axis_pic
IMG_axis_LAWS := wmr_current_loop_1
IMG_axis_ROM := 16384
IMG_axis_RAM := 768
IMG_axis_STACK_END := 0x300
IMG_axis4520_DEVICE := 18f4520
IMG_axis4520_SRCS := src/fw_axis.c src/fw_alink.c src/hal_axis_pic18f4520.c src/fw_mul_pic18.c
IMG_axis4520_MAIN := main_axis_pic
IMG_axis4520_LAWS := wmr_current_loop_1
IMG_axis4520_ROM := 32768
IMG_axis4520_RAM := 1536
IMG_axis4520_STACK_END := 0x600

IMG ?= motion
PIC_DEVICE = $(IMG_$(IMG)_DEVICE)
PIC_CFLAGS ?= -p$(PIC_DEVICE) $(PIL_SDCC_FLAGS) $(INC)
PIC_ROM_LIMIT = $(shell echo $$(( $(IMG_$(IMG)_ROM) * 75 / 100 )))
PIC_RAM_LIMIT = $(shell echo $$(( $(IMG_$(IMG)_RAM) * 85 / 100 )))
PIC_LDFLAGS ?= -mpic16 -p$(PIC_DEVICE) --use-non-free -Wl,-m --use-crt=crt0i.o
LAW_TAG := $(or $(subst $(eval) ,+,$(strip $(sort $(FW_LAWS)))),none)
PIC_TAG := $(if $(filter computed_torque+lyapunov,$(LAW_TAG)),,-$(LAW_TAG))
PIC_O = $(O)/pic/$(IMG)$(if $(filter motion,$(IMG)),$(PIC_TAG))
PIC_MAIN = $(IMG_$(IMG)_MAIN)
PIC_OBJS = $(patsubst src/%.c,$(PIC_O)/%.o,$(IMG_$(IMG)_SRCS)) $(PIC_O)/$(PIC_MAIN).o $(PIC_O)/law.o

pic:
	@if [ -z "$(SDCC)" ]; then echo "firmware: PIC images skipped: set SDCC to an sdcc built with the PIC16 port (make pil-toolchain)"; \
	elif ! $(SDCC) -mpic16 -p18f4520 --version >/dev/null 2>&1; then echo "firmware: PIC images skipped: $(SDCC) has no pic16 port"; \
	elif [ -z "$(PIL_SDCC_FLAGS)" ] || [ -z "$(PIL_LAW_FLAGS)" ]; then echo "firmware: pic: no flags from tools/pil_flags.py (tools/pil/harness/run.py)"; exit 1; \
	else fail=0; for i in $(PIC_IMAGES); do $(MAKE) --no-print-directory pic-image IMG=$$i || fail=1; done; \
	  if [ $$fail = 1 ]; then echo "firmware: pic: an image does not fit or failed its checks (see above)" >&2; exit 1; fi; fi

pic-image: $(PIC_O)/checks.ok
	@cat $(PIC_O)/summary.txt

# (no dependency files from sdcc: every header the objects may include, listed)
PIC_HDRS = $(CFG)/fw_config.h $(wildcard $(FW)/src/*.h) $(wildcard $(GEN)/*.h)
PIC_LAW_HDRS = $(CFG)/fw_config.h $(wildcard $(GEN)/*.h) $(wildcard $(ROOT)/tools/pil/*.h)
$(PIC_O)/%.o: src/%.c $(PIC_HDRS)
	@mkdir -p $(@D)
	$(SDCC) $(PIC_CFLAGS) $(FW_LAW_DEFS) -c $< -o $@
# the laws: sdcc -S for this device, stripped to the sections the image calls, assembled
$(PIC_O)/law_full.asm: $(GEN)/wmr_control.c $(PIC_LAW_HDRS)
	@mkdir -p $(@D)
	cd $(@D) && $(SDCC) $(PIC_CFLAGS) $(PIL_LAW_FLAGS) -S $< -o law_full.asm
$(PIC_O)/law.asm: $(PIC_O)/law_full.asm $(ROOT)/tools/pil/harness/asmstrip.py
	cd $(ROOT) && $(PYTHON) -c "import sys; from tools.pil.harness import asmstrip; \
	    open(sys.argv[2], 'w').write(asmstrip.strip(open(sys.argv[1]).read(), sys.argv[3:]))" \
	    $< $@ $(IMG_$(IMG)_LAWS)
$(PIC_O)/law.o: $(PIC_O)/law.asm
	cd $(@D) && gpasm -w1 -D__STACK_MODEL_SMALL -o law.o -c law.asm
# main twice: with its fallback stack (only for the analysis), then with the stack the
# analysis asks for (fw_stack.h: #pragma stack, the need rounded up to 8 B, at the top of
# the image's stack bank). The first object goes next to $(PIC_O), not into it.
PIC_STACK_ASM = $(filter-out $(PIC_O)/$(PIC_MAIN).asm,$(PIC_OBJS:.o=.asm)) $(PIC_O).stack/$(PIC_MAIN).asm
$(PIC_O).stack/$(PIC_MAIN).o: src/$(PIC_MAIN).c $(PIC_HDRS)
	@mkdir -p $(@D)
	$(SDCC) $(PIC_CFLAGS) $(FW_LAW_DEFS) -c $< -o $@
$(PIC_O)/fw_stack.h: $(PIC_O).stack/$(PIC_MAIN).o $(filter-out $(PIC_O)/$(PIC_MAIN).o,$(PIC_OBJS)) $(FW)/tools/pic_stack.py
	$(PYTHON) $(FW)/tools/pic_stack.py --sdcc $(SDCC) --device $(PIC_DEVICE) --emit-pragma $@ \
	    --stack-end $(IMG_$(IMG)_STACK_END) $(PIC_STACK_ASM) > $(PIC_O).stack/analysis.txt || { cat $(PIC_O).stack/analysis.txt; exit 1; }
	@head -1 $(PIC_O).stack/analysis.txt
$(PIC_O)/$(PIC_MAIN).o: src/$(PIC_MAIN).c $(PIC_O)/fw_stack.h $(PIC_HDRS)
	$(SDCC) $(PIC_CFLAGS) $(FW_LAW_DEFS) -DFW_STACK_GEN -I$(PIC_O) -c $< -o $@
$(PIC_O)/wmr_fw.hex: $(PIC_OBJS)
	cd $(@D) && $(SDCC) $(PIC_LDFLAGS) -o wmr_fw.hex $(PIC_OBJS)
	@test -f $@ || { echo "firmware: pic: $(IMG) ($(PIC_DEVICE)) did not link" >&2; exit 1; }
# after linking: the stack and reentrancy check, then ROM and RAM against the margins
$(PIC_O)/checks.ok: $(PIC_O)/wmr_fw.hex $(FW)/tools/pic_stack.py $(FW)/tools/pic_mapsize.py
	$(PYTHON) $(FW)/tools/pic_stack.py --check --map $(PIC_O)/wmr_fw.map --sdcc $(SDCC) --device $(PIC_DEVICE) \
	    --json $(PIC_O)/stack.json $(PIC_OBJS:.o=.asm) > $(PIC_O)/stack.txt || { cat $(PIC_O)/stack.txt; exit 1; }
	$(PYTHON) $(FW)/tools/pic_mapsize.py $(PIC_O)/wmr_fw.map --rom-limit $(PIC_ROM_LIMIT) --ram-limit $(PIC_RAM_LIMIT) \
	    --json $(PIC_O)/size.json > $(PIC_O)/size.txt || { cat $(PIC_O)/size.txt; exit 1; }
	@{ echo "firmware: $(IMG) (PIC$(PIC_DEVICE)): $$(head -2 $(PIC_O)/size.txt | tr '\n' ';') $$(grep '^need' $(PIC_O)/stack.txt)"; } > $(PIC_O)/summary.txt
	@touch $@

clean:
	rm -rf $(O)

-include $(wildcard $(O)/host/*.d $(O)/asan/*.d)
