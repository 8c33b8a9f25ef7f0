# trackdeg — the two commands a fresh machine needs are `make demo` and `make test`.
PYTHON ?= python3
VENV   := .venv
BIN    := $(VENV)/bin
STAMP  := $(VENV)/.installed
# One BLAS thread: on a 2-core machine two OpenBLAS threads were measured 10–20x slower
# than one for the many small frequency-by-frequency solves of this model.
export OPENBLAS_NUM_THREADS := 1
export OMP_NUM_THREADS := 1
export MKL_NUM_THREADS := 1
# No telemetry, no network at run time.
export PREFECT_SERVER_ANALYTICS_ENABLED := false
export DO_NOT_TRACK := 1
export RERUN_ANALYTICS := 0

.PHONY: install test demo lint lock bench study clean

install: $(STAMP)

# the service and development extras, at the versions pinned in constraints.txt
$(STAMP): pyproject.toml constraints.txt
	@test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --quiet --upgrade pip
	$(BIN)/python -m pip install --quiet -c constraints.txt -e '.[service,dev]'
	@touch $(STAMP)

test: install
	$(BIN)/python -m pytest $(PYTEST_ARGS)

lint: install
	$(BIN)/ruff check .
	$(BIN)/mypy

# constraints.txt from the current venv (after a deliberate dependency change)
lock: install
	{ sed -n '1,3p' constraints.txt; $(BIN)/python -m pip freeze --exclude-editable | grep -v '^trackdeg'; } > constraints.txt.new
	mv constraints.txt.new constraints.txt

# the sample network into the default store (TRACKDEG_DB_URL, else ./trackdeg.db), so a plain
# `trackdeg hotspots` / `trackdeg worklist` afterwards reads it; recordings and report under out/
demo: install
	$(BIN)/python -m trackdeg.cli.demo
	$(BIN)/trackdeg report --html --out out

bench: install
	$(BIN)/python benchmarks/bench_solver.py
	$(BIN)/python benchmarks/bench_kernel.py

study: install
	$(BIN)/trackdeg study all --out study

clean:
	rm -rf $(VENV) .pytest_cache .ruff_cache .prefect
