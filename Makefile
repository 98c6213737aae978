PYTHON ?= python3
VENV := .venv
BIN := $(VENV)/bin
STAMP := $(VENV)/.installed

.PHONY: venv demo reports test lint bench recordings clean

# Rerun's usage analytics stay off in everything make runs (rerun-sdk skips them when CI is set).
export CI ?= 1

venv: $(STAMP)

# The first install takes a few minutes (casadi, pandas, pyarrow, rerun-sdk, matplotlib ...: the venv is about 1.7 GB):
# say so, and let pip show each package as it comes, so no step is silent.
$(STAMP): pyproject.toml
	@echo "== make: installing fieldkit and its dependencies into $(VENV) (first time only: about 3 minutes and"
	@echo "   ~1.7 GB: casadi, osqp, pandas, pyarrow, rosbags, mcap, rerun-sdk, matplotlib, dask; later runs skip this)"
	test -x $(BIN)/python || $(PYTHON) -m venv $(VENV)
	$(BIN)/python -m pip install --progress-bar off --upgrade pip
	scripts/heartbeat.sh "installing the packages with pip" \
	  $(BIN)/python -m pip install --progress-bar off -e '.[dev]'
	@echo "== make: compiling the demo's solvers once into the code cache (fieldkit compile: about 5 s on 2 cores)"
	$(BIN)/python -m fieldkit compile
	touch $(STAMP)
	@echo "== make: installed; the demo itself takes about 6-8 s on two cores"

DEMO := reports/demo
REPRODUCE := build/reproduce

# The day after a trial on the bundled recordings: inspect and import the logged paper run, re-identify the
# boat from the excitation run, replay the run with MPC and MPC-CBF (closure error), report and .rrd.
demo: venv
	@echo "== make: fieldkit demo (inspect, import, identify, replay with an 8-member ensemble and 8 calibration twins, report): about 6-8 s on two cores"
	$(BIN)/fieldkit demo --out $(DEMO)

# The committed reproduction of the paper (reports/reproduce): Markdown + figures + JSON (+ the HTML page),
# and reports/README.md saying which commit and command made it.
reports: venv
	rm -rf $(REPRODUCE)
	mkdir -p $(dir $(REPRODUCE))
	$(BIN)/fieldkit reproduce --out $(REPRODUCE)
	$(BIN)/fieldkit report $(REPRODUCE) --out reports/reproduce
	@{ echo "# Reproduction of the paper"; echo; \
	  echo "[reproduce/report.md](reproduce/report.md) (figures in [reproduce/figures](reproduce/figures), numbers in"; \
	  echo "[reproduce/report.json](reproduce/report.json), the same as one page in reproduce/report.html) is the"; \
	  echo "outcome of \`fieldkit reproduce\`: the paper's single run and sweep, side by side with its numbers."; echo; \
	  echo "- commit: $$(git rev-parse HEAD 2>/dev/null || echo unknown)$$(git diff --quiet HEAD -- fieldkit 2>/dev/null || echo ' (with uncommitted changes in fieldkit/)')"; \
	  echo "- command: \`make reports\` (\`fieldkit reproduce --out $(REPRODUCE)\` then \`fieldkit report $(REPRODUCE) --out reports/reproduce\`)"; \
	  echo "- made: $$(date -u +%Y-%m-%dT%H:%M:%SZ) on $$(uname -m), fieldkit $$($(BIN)/python -c 'import fieldkit; print(fieldkit.__version__)')"; \
	} > reports/README.md
	@echo "wrote reports/reproduce and reports/README.md"

# The README's pictures and numbers from the demo (reports/demo): reports/demo_report.json, the map, and the
# first screen of the page and the .rrd in the Rerun web viewer (headless Chromium; about 3 minutes on 2 cores).
.PHONY: readme-assets
readme-assets: demo
	$(BIN)/python scripts/readme_assets.py $(DEMO)

# The 25 slowest tests are listed at the end, so a suite that creeps towards CI's limit shows where.
test: venv
	$(BIN)/python -m pytest -q --durations=25

# Style the CI checks: ruff (pyflakes, isort, pyupgrade, bugbear) and mypy, configured in pyproject.toml.
lint: venv
	$(BIN)/ruff check fieldkit tests scripts
	$(BIN)/mypy

# Every scripts/bench_*.py in turn, then one table: each figure, its baseline measured in the same run, the ratio,
# the target (scripts/summary_table.py).
bench: venv
	$(BIN)/python scripts/summary_table.py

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
