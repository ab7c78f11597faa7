# wmr-toolchain: robot description -> verified model -> CasADi twins / fixed-point C -> simulation.
ROBOT ?= robots/paper.toml
NAME := $(basename $(notdir $(ROBOT)))
GEN := generated/$(NAME)
VENV := .venv
PY := $(VENV)/bin/python
STAMP := $(VENV)/.installed

.PHONY: demo venv derive crosscheck c firmware test bench pil-toolchain pil clean

demo: derive c ## set-up plus the main job: derive, C laws, the ball experiment (float and SIL), plots in out/
	@mkdir -p out
	$(PY) -m pyruntime sim --robot $(ROBOT) --scenario ball --json out/ball.json --plot out/ball.png --no-progress
	$(PY) -m pyruntime sim --robot $(ROBOT) --scenario ball --controller c --json out/ball-sil.json --plot out/ball-sil.png --no-progress
	$(PY) -m pyruntime sim --robot $(ROBOT) --scenario ball-caster-push --plot out/ball-caster-push.png --no-progress
	@echo "derivation report: $(GEN)/derivation.md"
	@echo "plots: out/ball.png (float), out/ball-sil.png (fixed-point C solid, float dashed), out/ball-caster-push.png"
	@echo "summaries: out/ball.json, out/ball-sil.json"

$(STAMP): pyproject.toml
	test -x $(PY) || python3 -m venv $(VENV)
	$(PY) -m pip install --quiet --upgrade pip
	$(PY) -m pip install --quiet -e .
	touch $(STAMP)

venv: $(STAMP)

derive: $(STAMP) ## SymPy derivation, checks, report and CasADi twins into generated/<robot>/
	$(PY) -m derive $(ROBOT) --out $(GEN)
	@if [ "$(NAME)" = paper ]; then $(PY) -m wmrio readme; fi

crosscheck: $(STAMP) ## a wheel-list robot's generated twins against an independent Kane's-method model (run make derive ROBOT=... first)
	$(PY) -m derive.crosscheck $(ROBOT) --gen $(GEN)

c: $(STAMP) ## only the fixed-point C laws into generated/<robot>/c/
	$(PY) -m derive.fixedpoint $(ROBOT) --out $(GEN)/c

FW_VARS = ROBOT=$(abspath $(ROBOT)) GEN=$(abspath $(GEN))/c O=$(abspath build/firmware) PYTHON=$(abspath $(PY))
firmware: c ## fixed-point C, host firmware + SIL library in build/firmware/; the PIC images (motion 18F26K22, axis 18F4431 + its 18F4520 stand-in) where sdcc-pic16 exists, failing if one does not fit
	$(MAKE) -C firmware host $(FW_VARS)
	$(MAKE) -C firmware pic $(FW_VARS) SDCC="$$(bash tools/pil-env.sh 2>/dev/null | sed -n 's/^SDCC=//p')"

test: $(STAMP) ## the whole suite, on every core (tests/conftest.py: HEAVY_MODULES stay on one worker each)
	$(PY) -m pytest -q -n auto --dist loadgroup

bench: $(STAMP) ## benchmarks; results in bench/results/*.json (make bench B="derive sil" for some)
	$(PY) -m bench $(B)

clean:
	rm -rf build out

pil: $(STAMP) ## generated laws on PIC18F4520 (gpsim) vs gcc, cycles, 18F4431 firmware size -> build/pil/report.json
	$(PY) -m tools.pil.harness $(ROBOT)

pil-toolchain: ## gputils, gpsim, Frama-C from Debian; SDCC with PIC16 port built into .toolchain/
	bash tools/pil-toolchain.sh
