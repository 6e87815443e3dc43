# rastray — two commands on a fresh machine:
#   make report   set everything up, run the standard suite, write the report
#   make test     set everything up, run the whole test suite
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.rastray-installed
# System packages: libLLVM >= 17 for Mitsuba's LLVM variants (Dr.Jit aborts with older ones),
# Chromium for the report's browser test, Mesa's EGL for pyvista off-screen rendering.
APT_PKGS := libllvm19 chromium libegl1 libgl1-mesa-dri
RUN_ID := $(shell date -u +%Y%m%d-%H%M%S)
export WARP_QUIET := 1

.PHONY: all setup system venv test test-fast report bench smoke doctor clean

all: test

system:
	@missing=""; for p in $(APT_PKGS); do dpkg -s $$p >/dev/null 2>&1 || missing="$$missing $$p"; done; \
	if [ -z "$$missing" ]; then exit 0; fi; \
	if [ "$$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then \
	  echo "make: installing system packages:$$missing"; \
	  (apt-get update -qq || true) && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $$missing >/dev/null \
	  || echo "make: WARNING: could not install$$missing; rastray degrades (scalar_rgb Mitsuba, no browser test); see 'rastray doctor'"; \
	else \
	  echo "make: WARNING: not root or no apt-get; missing system packages:$$missing. rastray falls back to Mitsuba's scalar_rgb variant (see 'rastray doctor')."; \
	fi

$(STAMP): pyproject.toml
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e ".[test]"
	@touch $(STAMP)

venv: $(STAMP)

setup: system venv

doctor: setup
	$(BIN)/rastray doctor

test: setup
	$(BIN)/python -m pytest -q -n 2 --dist loadfile tests

test-fast: setup
	$(BIN)/python -m pytest -q -x tests -m "not slow"

smoke: setup
	$(BIN)/rastray run --suite smoke --out runs/smoke-$(RUN_ID)
	ln -sfn smoke-$(RUN_ID) runs/smoke-latest

report: setup
	$(BIN)/rastray run --suite standard --out runs/standard-$(RUN_ID)
	ln -sfn standard-$(RUN_ID) runs/latest
	-$(BIN)/rastray stability --out runs/latest --size small
	$(BIN)/rastray gate runs/latest --thresholds harness/thresholds/default.toml --markdown runs/latest/gate.md --junit runs/latest/gate.xml || true
	$(BIN)/rastray report runs/latest
	@echo "report: $(CURDIR)/runs/latest/report/index.html"

bench: setup
	$(BIN)/python -m pytest -q tests/bench --benchmark-only -p no:xdist

clean:
	rm -rf runs .pytest_cache
