# Two entry points for a fresh machine: `make demo` (main job) and `make test` (the test suite).
PY ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/pip install -q --upgrade pip wheel
	$(BIN)/pip install -q torch==2.13.0
	$(BIN)/pip install -q -e '.[test]'
	touch $(STAMP)

.PHONY: install demo test lint bench
# one floating-point profile on every CPU type, set before any Python starts (catgait_core/numerics.py
# says why; `import catgait_core` sets the same when they are unset)
export NPY_DISABLE_CPU_FEATURES ?= X86_V4 AVX512_ICL AVX512_SPR
export ATEN_CPU_CAPABILITY ?= avx2
export MKL_CBWR ?= AVX2
export OPENBLAS_CORETYPE ?= Haswell

install: $(STAMP)

demo: $(STAMP)
	$(BIN)/catgait demo

test: $(STAMP)
	bash scripts/ensure-system-deps.sh
	$(BIN)/ruff check .
	$(BIN)/mypy catgait_core workers service/jobs service/storage/reads
	$(BIN)/python -m pytest -q -ra

lint: $(STAMP)
	$(BIN)/ruff check .

bench: $(STAMP)
	$(BIN)/python benchmarks/rollout.py
