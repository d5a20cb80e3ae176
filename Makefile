# Entry points: `make demo`, `make test` (every test: serial, Slurm, MPI) and `make check` (the
# inner loop: lint and the fast tier). All set up everything from this repository.
SHELL := /bin/bash
VENV ?= .venv
BIN := $(VENV)/bin
export PETSC_DIR ?= /usr/lib/petscdir/petsc3.18/x86_64-linux-gnu-real
export SLEPC_DIR ?= /usr/lib/slepcdir/slepc3.18/x86_64-linux-gnu-real
export OMPI_ALLOW_RUN_AS_ROOT := 1
export OMPI_ALLOW_RUN_AS_ROOT_CONFIRM := 1
export OMPI_MCA_rmaps_base_oversubscribe := 1
export PREFECT_SERVER_ANALYTICS_ENABLED := false
# the ephemeral Prefect server of the flow tests may start slowly on a loaded 2-core machine
export PREFECT_SERVER_EPHEMERAL_STARTUP_TIMEOUT_SECONDS ?= 120
export NUMBA_CACHE_DIR ?= $(CURDIR)/.numba-cache
OUT ?= out/demo
MPIRUN := mpirun -n 2
# pytest-xdist workers of the serial tiers; test groups and their order: tests/conftest.py
WORKERS ?= 2
XDIST := -n $(WORKERS) --dist loadgroup --no-loadscope-reorder

.PHONY: setup demo test check test-serial test-fast test-mpi lint slurm-up bench bench-full clean

setup: $(VENV)/.installed

$(VENV)/.installed: pyproject.toml deploy/system-packages.sh
	bash deploy/system-packages.sh
	/usr/bin/python3 -m venv --system-site-packages $(VENV)
	$(BIN)/pip install -q --upgrade "pip<26"
	$(BIN)/pip install -q -e ".[dev]"
	$(BIN)/python -c "from petsc4py import PETSc; from slepc4py import SLEPc; import mpi4py, numpy; assert numpy.__version__.startswith('1.')"
	touch $@

demo: setup
	$(BIN)/catenary demo --out $(OUT)

test: setup lint slurm-up test-serial test-mpi

# lint and the tests not marked slow, mpi or cluster (pyproject.toml markers)
check: setup lint test-fast

# a single-node Slurm cluster for the Slurm tests (they skip when none is running)
slurm-up:
	bash deploy/slurm/start-cluster.sh || echo "slurm: could not start a cluster; its tests skip"

lint: setup
	$(BIN)/ruff check .
	$(BIN)/ruff format --check .

test-serial: setup
	$(BIN)/pytest -q $(XDIST) --durations=10 --timeout=1800

test-fast: setup
	$(BIN)/pytest -q $(XDIST) --durations=10 --timeout=300 -m "not slow and not mpi and not cluster"

test-mpi: setup
	$(MPIRUN) $(BIN)/python -m pytest -q -m mpi -p no:cacheprovider --timeout=1800

bench: setup  # the quick one; modes/simulate/scaling on the full case take minutes each
	$(BIN)/python -m benchmarks.static

bench-full: setup
	$(BIN)/python -m benchmarks.static
	$(BIN)/python -m benchmarks.modes --modes 1000 4000 12000 --ranks 1 2
	$(BIN)/python -m benchmarks.simulate --real
	$(BIN)/python -m benchmarks.scaling

clean:
	rm -rf $(VENV) .numba-cache out
