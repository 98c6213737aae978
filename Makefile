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

demo: venv
	$(BIN)/fieldkit simulate --scenario paper --controller baseline --seed 1 --out reports/demo_paper.mcap --format mcap

test: venv
	$(BIN)/python -m pytest -q

bench: venv
	@for s in scripts/bench_*.py; do echo "== $$s"; $(BIN)/python $$s || exit 1; done

recordings: venv
	$(BIN)/python scripts/make_recordings.py

clean:
	rm -rf $(VENV) .pytest_cache
