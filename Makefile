# Two commands on a fresh clone: `make demo` and `make test`.
PY      ?= python3
VENV    ?= .venv
BIN     := $(VENV)/bin
STAMP   := $(VENV)/.installed
OUT     ?= out
PYTEST_ARGS ?= -n 2   # the integration tests on two workers (CI has 2 cores); wall_clock tests run alone (tests/conftest.py)

.PHONY: setup demo test test-fast bench reproduce clean clean-cache

$(STAMP): pyproject.toml
	$(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip
	$(BIN)/pip install -q -e '.[test]'
	touch $(STAMP)

setup: $(STAMP)

demo: $(STAMP)
	$(BIN)/aftc sitl --mission helix --fault 1:0.55@40 --lockstep --out $(OUT)/demo
	@echo "Report: $(OUT)/demo/report.md (the paper's helix flown over MAVLink; figures beside it)"

reproduce: $(STAMP)
	$(BIN)/aftc reproduce --out docs

test: $(STAMP)  ## everything: tests/unit (one process: a cold cache compiles each kernel once), then tests/integration on two workers
	$(BIN)/python -m pytest -q tests/unit; u=$$?; [ $$u -eq 5 ] && u=0; \
	$(BIN)/python -m pytest -q $(PYTEST_ARGS) tests/integration; i=$$?; [ $$i -eq 5 ] && i=0; \
	[ $$u -eq 0 ] && [ $$i -eq 0 ]

test-fast: $(STAMP)  ## tests/unit only: no process, no socket (under a minute)
	$(BIN)/python -m pytest -q tests/unit; rc=$$?; if [ $$rc -eq 5 ]; then echo "no tests collected"; exit 0; fi; exit $$rc

bench: $(STAMP)  ## figures for docs/performance.md (about 10 minutes; run on a quiet machine)
	$(BIN)/python benchmarks/bench_offline.py
	$(BIN)/python benchmarks/bench_batch.py
	$(BIN)/python benchmarks/bench_tune.py
	$(BIN)/python benchmarks/bench_sitl.py
	$(BIN)/python benchmarks/bench_sitl_scaling.py
	$(BIN)/python benchmarks/bench_startup.py

clean-cache:  ## compiled kernels (firmware_py/core/jit.py keys them on a hash of their sources)
	rm -rf $${XDG_CACHE_HOME:-$$HOME/.cache}/aftc-sitl/numba
	find firmware_py sim_bridge gcs_scripts benchmarks -name "*.nbi" -delete -o -name "*.nbc" -delete

clean:
	rm -rf $(VENV) $(OUT) .pytest_cache
