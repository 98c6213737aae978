PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: venv demo test bench recordings clean

venv: $(STAMP)

$(STAMP): pyproject.toml
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install -q --upgrade pip
	$(BIN)/python -m pip install -q -e '.[dev]'
	touch $(STAMP)

DEMO := reports/demo

# The main job on the bundled recordings: audit the logged paper run, import it,
# re-identify the boat from the excitation run, then run the paper's comparison
# (NMPC, stiff NMPC, NMPC + CBF tube, weighted CBF) with the identified model.
demo: venv
	mkdir -p $(DEMO)
	$(BIN)/fieldkit inspect recordings/paper_run
	$(BIN)/fieldkit import recordings/paper_run --out $(DEMO)/paper_run
	$(BIN)/fieldkit identify recordings/excitation_run.mcap --out $(DEMO)/identified.toml
	@for c in mpc mpc-stiff mpc-cbf mpc-cbf-weighted; do \
	  $(BIN)/fieldkit simulate --scenario paper --disturbance-scale 1.5 --seed 2024 --controller $$c \
	    --params $(DEMO)/identified.toml --out $(DEMO)/paper_$$c --format rosbag2-mcap || exit 1; \
	done

test: venv
	$(BIN)/python -m pytest -q

bench: venv
	@for s in scripts/bench_*.py; do echo "== $$s"; $(BIN)/python $$s || exit 1; done

recordings: venv
	$(BIN)/python scripts/make_recordings.py

clean:
	rm -rf $(VENV) .pytest_cache

# Mutation testing of the core definitions (metrics, alignment, frames, the CBF constraint, the interval
# covariance, salvage) against their fast tests; configuration in pyproject.toml [tool.mutmut], results and
# the equivalent survivors in docs/robustness.md. CPU heavy: run at low priority.
.PHONY: mutate
mutate: venv
	rm -rf mutants
	nice -n 19 $(BIN)/mutmut run
	$(BIN)/mutmut results
