# g2p: the two commands a user types are `make ablations` and `make test`; every target
# creates or refreshes the virtual environment in .venv first when pyproject.toml or the
# installer (scripts/install.py) changed.
PY ?= $(shell command -v python3.11 || command -v python3)
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed-$(shell cat pyproject.toml scripts/install.py | cksum | cut -d' ' -f1)
SCALE ?= smoke
ARGS ?=
# test processes (pytest-xdist; a test file stays in one, so its module fixtures are built once)
TEST_JOBS ?= 2
# per-core figures: one BLAS / OpenMP thread
ONE_THREAD := OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 NUMBA_NUM_THREADS=1

.PHONY: venv test ablations bench report status resume clean slurm-up slurm-down

$(STAMP): pyproject.toml scripts/install.py
	@test -x $(BIN)/python || $(PY) -m venv $(VENV)
	$(BIN)/python scripts/install.py
	@rm -f $(VENV)/.installed-*
	@touch $@

venv: $(STAMP)

# the slurm-marked integration tests run against a real single-node cluster where one can be
# brought up here (root with apt-get; G2P_SLURM=0 opts out) and skip with the reason otherwise
test: venv
	@scripts/slurm-up --if-possible
	$(ONE_THREAD) $(BIN)/python -m pytest -n $(TEST_JOBS) --dist loadfile

slurm-up:
	scripts/slurm-up

slurm-down:
	scripts/slurm-down

# every experiment as one sweep of submitit jobs, then reports/; last line: ablations_wall_s: N
ablations: venv
	$(BIN)/python -m experiments scale=$(SCALE) $(ARGS)

bench: venv
	$(ONE_THREAD) $(BIN)/python -m benchmarks.run

report: venv
	$(BIN)/python -m analysis

# every experiment's stages from disk: complete, running, failed (why), incomplete, missing
status: venv
	$(BIN)/python -m g2p status

resume: venv
	$(BIN)/python -m g2p resume -- $(ARGS)

clean:
	rm -rf $(VENV) reports/*.json reports/*.html
